"""The crown denoiser: tokens in and out, checkpoints, sampling (an untrained tiny model)."""

import numpy as np
import pytest
import torch

from datr_tools.crown.model import (
    CrownDenoiser,
    CrownModelConfig,
    decode_crown,
    encode_condition,
    encode_crown,
    load_crown_model,
    sample_crowns,
    save_crown_model,
)
from datr_tools.crown.tokens import CONDITION_FIELDS
from datr_tools.errors import DatrInputError

TINY = CrownModelConfig(max_primaries=8, seen_slots=4, width=16, blocks=1, sampling_steps=3)


@pytest.fixture
def tiny_model(cut_tree):
    from datr_tools.training.crown import standardisation

    _, _, _, features, tokens = cut_tree
    torch.manual_seed(0)
    model = CrownDenoiser(TINY)
    model.set_standardisation(standardisation([(features, tokens), (features, tokens)]))
    return model.eval()


def test_a_crown_comes_back_from_its_state(tiny_model, cut_tree):
    _, _, _, features, tokens = cut_tree
    state = encode_crown(tiny_model, tokens)
    assert state.shape == (TINY.state_size,) and state.dtype == np.float32
    back = decode_crown(tiny_model, state)
    kept = min(len(tokens.primaries), TINY.max_primaries)
    assert np.allclose(back.leader, tokens.leader, atol=1e-5)
    assert np.allclose(back.primaries, tokens.primaries[:kept], atol=1e-5)
    condition, seen = encode_condition(tiny_model, features)
    assert condition.shape == (len(CONDITION_FIELDS),)
    assert seen.shape == (TINY.seen_size,)
    assert seen.reshape(TINY.seen_slots, -1)[:, 0].sum() == min(TINY.seen_slots, len(features.primaries))


def test_sampling_gives_k_different_crowns_and_is_repeatable(tiny_model, cut_tree):
    features = cut_tree[3]
    first = sample_crowns(tiny_model, features, samples=3, seed=4)
    again = sample_crowns(tiny_model, features, samples=3, seed=4)
    assert len(first) == 3
    assert np.array_equal(first[0].leader, again[0].leader)
    assert not np.array_equal(first[0].leader, first[1].leader)
    assert torch.get_num_threads() >= 1


def test_a_checkpoint_loads_back_with_weights_only(tiny_model, tmp_path, cut_tree):
    save_crown_model(tiny_model, tmp_path / "m", training={"note": "test"})
    loaded = load_crown_model(tmp_path / "m")
    assert loaded.config == TINY
    features = cut_tree[3]
    assert np.array_equal(
        sample_crowns(loaded, features, samples=2, seed=1)[0].leader,
        sample_crowns(tiny_model, features, samples=2, seed=1)[0].leader,
    )


def test_a_folder_without_weights_is_refused(tmp_path):
    with pytest.raises(DatrInputError, match="not a crown model folder"):
        load_crown_model(tmp_path)
