import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.mask.ownership import (
    FEATURES,
    OwnershipConfig,
    OwnershipModel,
    foreign_pieces,
    load_ownership_model,
    mask_pieces,
    piece_features,
)

CAMERA = Camera(fx=150.0, fy=150.0, cx=75.0, cy=100.0, width=150, height=200)
TREE_DEPTH_M = 1.5  # 100 px per metre there
ANCHOR = (190, 73)


def _crossed_trunk():
    """A trunk (columns 70-76, 1.5 m away) crossed in front by another tree's branch (rows 100-101,
    1.1 m away) from one side of the frame to the other; a few trunk pixels without depth."""
    depth = np.full((200, 150), np.nan, np.float32)
    mask = np.zeros((200, 150), bool)
    depth[40:191, 70:77], mask[40:191, 70:77] = TREE_DEPTH_M, True
    depth[100:102, :], mask[100:102, :] = 1.1, True
    depth[150:152, 72:74] = np.nan
    return mask, depth


def _model_file(tmp_path, front_weight: float) -> str:
    """A one-member model whose logit is ``front_weight`` x front_share - 5."""
    import torch

    first = np.zeros((1, len(FEATURES), 1))
    first[0, FEATURES.index("front_share"), 0] = 1.0
    layers = (
        (first, np.zeros((1, 1))),
        (np.ones((1, 1, 1)), np.zeros((1, 1))),
        (np.full((1, 1, 1), front_weight), np.full((1, 1), -5.0)),
    )
    model = OwnershipModel(np.zeros(len(FEATURES)), np.ones(len(FEATURES)), layers)
    path = tmp_path / f"model_{front_weight:g}.pt"  # models are cached by file
    torch.save(model.state_dict(), path)
    return str(path)


def test_a_branch_crossing_in_front_is_a_piece_of_its_own():
    mask, depth = _crossed_trunk()
    before = mask.copy()
    pieces = mask_pieces(mask, depth, CAMERA, ANCHOR, 100.0, voxel_m=0.015)
    np.testing.assert_array_equal(mask, before)
    trunk, branch = pieces.owner[180, 73], pieces.owner[100, 10]
    assert pieces.target == trunk != branch and pieces.owner[60, 73] == trunk  # the gap behind the branch is bridged
    assert pieces.owner[150, 72] == trunk  # a pixel without depth: its nearest pixel's piece
    assert (pieces.owner[~mask] == -1).all()
    ids, features = piece_features(pieces, np.full(mask.shape, 0.9), ANCHOR, TREE_DEPTH_M, 100.0)
    assert list(ids) == [branch] and features.shape == (1, len(FEATURES))
    row = dict(zip(FEATURES, features[0], strict=True))
    assert row["front_share"] == 1.0 and row["behind_share"] == 0.0
    assert row["contact_dz_m"] == pytest.approx(-0.4, abs=1e-6)
    assert row["at_frame_edge"] == 1.0 and row["height_median_m"] == pytest.approx(0.895, abs=0.01)
    assert row["sideways_median_m"] == pytest.approx(0.37, abs=0.02) and row["length_m"] > 1.0


def test_the_model_decides_and_the_shipped_one_loads(tmp_path):
    mask, depth = _crossed_trunk()
    probability = np.full(mask.shape, 0.9)
    drops = OwnershipConfig(weights=_model_file(tmp_path, 10.0))
    foreign, info = foreign_pieces(mask, depth, CAMERA, probability, ANCHOR, TREE_DEPTH_M, config=drops)
    assert foreign[100, 10] and not foreign[180, 73] and info["dropped"][0]["pixels"] == 300
    keeps = OwnershipConfig(weights=_model_file(tmp_path, 1.0))
    assert not foreign_pieces(mask, depth, CAMERA, probability, ANCHOR, TREE_DEPTH_M, config=keeps)[0].any()
    shipped = load_ownership_model()
    assert shipped.mean.shape == (len(FEATURES),) and np.all(shipped.scale > 0)
    chance = shipped.foreign_probability(np.tile(shipped.mean, (3, 1)))
    assert chance.shape == (3,) and np.all((chance > 0) & (chance < 1))


def test_a_bad_model_file_is_named(tmp_path):
    import torch

    path = tmp_path / "broken.pt"
    torch.save(
        {"mean": torch.zeros(3), "scale": torch.ones(3), "w0": torch.zeros(1, 3, 1), "b0": torch.zeros(1, 1)}, path
    )
    with pytest.raises(DatrInputError, match=r"broken\.pt.*features of this version"):
        load_ownership_model(str(path))
    (tmp_path / "text.pt").write_text("not a model")
    with pytest.raises(DatrInputError, match=r"text\.pt"):
        load_ownership_model(str(tmp_path / "text.pt"))
    with pytest.raises(DatrInputError, match="drop_probability"):
        OwnershipConfig(drop_probability=0.0)


def test_nothing_to_look_at():
    mask = np.zeros((200, 150), bool)
    pieces = mask_pieces(mask, np.full(mask.shape, np.nan), CAMERA, ANCHOR, 100.0, voxel_m=0.015)
    assert pieces.target == -1 and pieces.count == 0
    foreign, info = foreign_pieces(
        mask, np.full(mask.shape, np.nan), CAMERA, np.zeros(mask.shape), ANCHOR, TREE_DEPTH_M
    )
    assert not foreign.any() and info["looked_at"] == 0
