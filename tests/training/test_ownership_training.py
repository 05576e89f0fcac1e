import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.mask.ownership import FEATURES, OwnershipConfig, load_ownership_model
from datr_tools.training.ownership import OwnershipTrainingConfig, cached_frames, fit_model, frame_pieces, main


def test_the_ensemble_learns_a_separable_rule_and_round_trips(tmp_path):
    import torch

    rng = np.random.default_rng(0)
    features = rng.normal(size=(400, len(FEATURES)))
    foreign = features[:, FEATURES.index("front_share")] > 0.3
    config = OwnershipTrainingConfig(members=2, epochs=200)
    model = fit_model(features, foreign, np.ones(len(foreign)), config=config)
    assert ((model.foreign_probability(features) >= 0.5) == foreign).mean() > 0.95
    torch.save(model.state_dict(), tmp_path / "m.pt")
    loaded = load_ownership_model(str(tmp_path / "m.pt"))
    np.testing.assert_allclose(loaded.foreign_probability(features), model.foreign_probability(features), atol=1e-5)


def test_frames_are_masked_once_and_cut_into_pieces(tiny_synth_trees, tmp_path):
    folder = tiny_synth_trees[0].parent
    paths = cached_frames(folder, tmp_path)
    assert len(paths) == 8 and all(path.is_file() for path in paths)
    stamps = [path.stat().st_mtime_ns for path in paths]
    assert cached_frames(folder, tmp_path) == paths and [p.stat().st_mtime_ns for p in paths] == stamps
    with np.load(paths[0]) as data:
        assert data["mask"].shape == data["truth"].shape == data["depth"].shape and data["anchor"].shape == (2,)
    features, share, pixels = frame_pieces(paths[0], OwnershipConfig())
    assert features.shape == (len(share), len(FEATURES)) and np.all((share >= 0) & (share <= 1)) and np.all(pixels > 0)


def test_too_few_pieces_to_fit_is_said(tiny_synth_trees, tmp_path, monkeypatch):
    import datr_tools.training.ownership as training

    monkeypatch.setattr(
        training, "frame_pieces", lambda path, config: (np.zeros((0, len(FEATURES))), np.zeros(0), np.zeros(0))
    )
    with pytest.raises(DatrInputError, match="too few pieces"):
        main(
            [
                "--synth-dir",
                str(tiny_synth_trees[0].parent),
                "--cache",
                str(tmp_path / "c"),
                "--out",
                str(tmp_path / "m.pt"),
            ]
        )
