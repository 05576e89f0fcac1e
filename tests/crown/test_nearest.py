"""The nearest-neighbour crown prior: its library round-trips and picks the pairs that saw most alike."""

import dataclasses

import numpy as np
import pytest

from datr_tools.crown.nearest import LIBRARY_FILE, CrownLibrary
from datr_tools.crown.tokens import CONDITION_FIELDS, CrownTokens
from datr_tools.errors import DatrInputError


def _pairs(cut_tree, n=5):
    """n pairs whose seen exits lie 10 cm apart, each crown's leader as tall as its index."""
    _, _, _, seen, crown = cut_tree
    pairs = []
    for k in range(n):
        moved = dataclasses.replace(seen, exit_m=seen.exit_m + np.array([0.0, 0.0, 0.1 * k]))
        leader = crown.leader.copy()
        leader[0] = float(k)
        pairs.append((moved, CrownTokens(leader=leader, primaries=crown.primaries[: k + 1].copy())))
    return pairs


def test_a_library_comes_back_from_its_file(cut_tree, tmp_path):
    library = CrownLibrary.from_pairs(_pairs(cut_tree))
    assert library.save(tmp_path) == tmp_path / LIBRARY_FILE
    back = CrownLibrary.load(tmp_path)
    for name in ("conditions", "leaders", "primaries", "offsets"):
        assert np.array_equal(getattr(back, name), getattr(library, name))
    crown = back.crown(2)
    assert crown.leader[0] == 2.0 and len(crown.primaries) == 3


def test_the_nearest_crowns_are_those_of_the_pairs_that_saw_most_alike(cut_tree):
    pairs = _pairs(cut_tree)
    library = CrownLibrary.from_pairs(pairs)
    crowns = library.nearest(pairs[3][0], samples=3)
    assert crowns[0].leader[0] == 3.0  # its own pair first
    assert sorted(c.leader[0] for c in crowns[1:]) == [2.0, 4.0]


def test_a_file_that_is_not_a_library_is_refused(tmp_path):
    with pytest.raises(DatrInputError, match="not a crown library"):
        CrownLibrary.load(tmp_path)
    np.savez(tmp_path / LIBRARY_FILE, conditions=np.zeros((2, 3)))
    with pytest.raises(DatrInputError, match="not a crown library"):
        CrownLibrary.load(tmp_path)


def test_the_shipped_library_was_built_with_todays_seen_noise():
    """The shipped prior's pairs were spoiled with the noise ``SeenNoiseConfig`` documents as
    measured: a changed measurement that was not followed by a rebuilt library fails here."""
    import json

    from datr_tools.crown.infer import shipped_crown_model
    from datr_tools.training.crown import SeenNoiseConfig

    saved = json.loads((shipped_crown_model() / "config.json").read_text())["training"]["noise"]
    assert saved == dataclasses.asdict(SeenNoiseConfig())


def test_field_weights_come_back_from_the_file_and_a_library_without_them_weighs_alike(cut_tree, tmp_path):
    library = CrownLibrary.from_pairs(_pairs(cut_tree))
    assert np.array_equal(library.field_weights, np.ones(len(CONDITION_FIELDS)))
    weights = np.arange(len(CONDITION_FIELDS), dtype=np.float32)
    library.with_field_weights(weights).save(tmp_path)
    assert np.array_equal(CrownLibrary.load(tmp_path).field_weights, weights)
    arrays = {name: getattr(library, name) for name in ("conditions", "leaders", "primaries", "offsets")}
    np.savez(tmp_path / LIBRARY_FILE, **arrays)  # as saved before field weights
    assert np.array_equal(CrownLibrary.load(tmp_path).field_weights, np.ones(len(CONDITION_FIELDS)))


def test_a_field_weighed_zero_does_not_choose_the_crowns(cut_tree):
    pairs = _pairs(cut_tree)
    moved = np.array([0.0, 5.0, 0.0])
    pairs[0] = (dataclasses.replace(pairs[0][0], camera_m=pairs[0][0].camera_m + moved), pairs[0][1])
    asked = dataclasses.replace(pairs[1][0], camera_m=pairs[1][0].camera_m + moved)
    library = CrownLibrary.from_pairs(pairs)
    assert library.nearest(asked, samples=1)[0].leader[0] == 0.0  # the camera's pair, 10 cm lower
    weights = np.ones(len(CONDITION_FIELDS))
    weights[CONDITION_FIELDS.index("camera_y_m")] = 0.0
    assert library.with_field_weights(weights).nearest(asked, samples=1)[0].leader[0] == 1.0


@pytest.mark.parametrize("weights", [np.zeros(len(CONDITION_FIELDS)), -np.ones(len(CONDITION_FIELDS)), np.ones(3)])
def test_field_weights_that_weigh_nothing_or_do_not_fit_are_refused(cut_tree, weights):
    library = CrownLibrary.from_pairs(_pairs(cut_tree))
    with pytest.raises(DatrInputError, match="field weights"):
        library.with_field_weights(weights)
