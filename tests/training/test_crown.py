"""Training the crown prior: the library's field weights are fitted to what tells the crown."""

import dataclasses

import numpy as np

from datr_tools.crown.nearest import CrownLibrary
from datr_tools.crown.tokens import CONDITION_FIELDS, LEADER_FIELDS, CrownTokens
from datr_tools.training.crown import CrownExample, fit_field_weights


def _seen_and_crown(cut_tree, rng):
    """A seen tree whose exit height sets its leader's rise and whose camera stands anywhere."""
    _, _, _, seen, crown = cut_tree
    dz, camera_dy = rng.uniform(0.0, 0.5), rng.uniform(-0.5, 0.5)
    moved = dataclasses.replace(
        seen, exit_m=seen.exit_m + np.array([0.0, 0.0, dz]), camera_m=seen.camera_m + np.array([0.0, camera_dy, 0.0])
    )
    leader = crown.leader.copy()
    leader[LEADER_FIELDS.index("height_m")] = 1.0 + 2.0 * dz
    return moved, CrownTokens(leader=leader, primaries=crown.primaries.copy())


def test_the_fit_weighs_down_a_field_that_tells_nothing_of_the_crown(cut_tree):
    rng = np.random.default_rng(0)
    library = CrownLibrary.from_pairs([_seen_and_crown(cut_tree, rng) for _ in range(80)])
    views = []
    for seed in range(30):
        seen, crown = _seen_and_crown(cut_tree, rng)
        count = len(seen.primaries) + crown.added_count(min_length_m=0.1)
        views.append((seen, CrownExample(seed, seen, crown, 3.0, count, len(seen.primaries))))
    fit = fit_field_weights(library, views, samples=4, sweeps=2)
    camera = CONDITION_FIELDS.index("camera_y_m")
    assert fit.field_weights[camera] < fit.field_weights[CONDITION_FIELDS.index("exit_z_m")]
    assert fit.leader_top_mae_m[1] < 0.5 * fit.leader_top_mae_m[0]
    assert fit.views == 30 and set(fit.to_dict()["field_weights"]) == set(CONDITION_FIELDS)


def test_crown_train_fits_the_weights_when_asked_and_logs_what_they_gave(tmp_path):
    import json

    from datr_tools.training.crown import CrownTrainConfig, train_crown

    config = CrownTrainConfig(trees=8, weight_trees=6, weight_samples=3, weight_sweeps=1)
    train_crown(config, tmp_path, command="test")
    head = json.loads((tmp_path / "train_log.jsonl").read_text().splitlines()[0])
    logged = np.array([head["weight_fit"]["field_weights"][name] for name in CONDITION_FIELDS], dtype=np.float32)
    assert np.array_equal(CrownLibrary.load(tmp_path).field_weights, logged)
    assert head["weight_fit"]["views"] > 0


def test_crown_train_weighs_alike_by_default(tmp_path):
    import json

    from datr_tools.training.crown import CrownTrainConfig, train_crown

    train_crown(CrownTrainConfig(trees=4), tmp_path)
    assert np.all(CrownLibrary.load(tmp_path).field_weights == 1)
    assert "weight_fit" not in json.loads((tmp_path / "train_log.jsonl").read_text().splitlines()[0])
