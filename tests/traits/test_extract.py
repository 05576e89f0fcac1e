import numpy as np
import pytest
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.io.clouds import write_cloud
from datr_tools.synth.generator import generate_tree
from datr_tools.traits.extract import METHOD, ExtractionConfig, extract_traits, extract_traits_from_file
from datr_tools.traits.hidden import HiddenBranchConfig


@pytest.fixture(scope="module")
def tree():
    return generate_tree(3)


def _sample(tree, n=20000, seed=1):
    points, faces = trimesh.sample.sample_surface(tree.mesh, n, seed=seed)
    return np.asarray(points), np.asarray(tree.mesh.face_normals[faces])


def test_complete_cloud_gives_the_ground_truth(tree):
    points, _ = _sample(tree)
    before = points.copy()
    result = extract_traits(points, debug=True)
    truth, found = tree.traits, result.traits
    np.testing.assert_array_equal(points, before)
    assert found.method == METHOD
    assert found.trunk_diameter_cm == pytest.approx(truth.trunk_diameter_cm, abs=0.05)
    assert abs(found.branch_count - truth.branch_count) <= 1
    assert found.tree_height_m == pytest.approx(truth.tree_height_m, abs=0.02)
    assert result.trunk.height_m == pytest.approx(0.3, abs=0.011)
    assert result.debug["point_nodes"].shape == (len(result.points_m),)
    counted = [b for b in found.branches if b.counted]
    assert all(b.order == 1 and b.length_cm >= 10 for b in counted)
    assert np.median([b.crotch_angle_deg for b in counted]) == pytest.approx(
        np.median([b.crotch_angle_deg for b in truth.branches if b.counted]), abs=10
    )


def test_one_side_of_the_tree(tree):
    points, normals = _sample(tree, 40000, seed=2)
    camera = np.array([1.0, 0.3, 0.0])
    seen = normals @ (camera / np.linalg.norm(camera)) > 0.05  # the half of every branch facing the camera
    # nothing here is hidden behind the trunk (no surface occludes another), so the count is read as
    # measured; the default would add the share a real one-sided view hides (traits.hidden)
    measured_only = ExtractionConfig(hidden=HiddenBranchConfig(estimate=False))
    found = extract_traits(points[seen], config=measured_only).traits
    assert found.trunk_diameter_cm == pytest.approx(tree.traits.trunk_diameter_cm, abs=0.1)
    assert abs(found.branch_count - tree.traits.branch_count) <= 3
    assert extract_traits(points[seen]).traits.whole.branch_count_seen == found.branch_count


def test_units_and_frames_from_a_file(tree, tmp_path):
    points, _ = _sample(tree, 15000, seed=3)
    camera_frame = points @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T * 1000  # y down, millimetres
    np.save(tmp_path / "tree.npy", camera_frame)
    with pytest.raises(DatrInputError, match=r"tree.npy.*units"):
        extract_traits_from_file(tmp_path / "tree.npy")
    result = extract_traits_from_file(tmp_path / "tree.npy", units="mm")
    assert result.up_source.startswith("input axis -y")
    assert result.traits.trunk_diameter_cm == pytest.approx(tree.traits.trunk_diameter_cm, abs=0.1)
    write_cloud(tmp_path / "stub.ply", np.random.default_rng(0).uniform(0, 0.2, (300, 3)))
    with pytest.raises(DatrInputError, match=r"stub.ply"):
        extract_traits_from_file(tmp_path / "stub.ply")


def test_configuration_round_trip_and_dotted_changes():
    config = ExtractionConfig().with_values({"skeleton.level_width_cm": 3.0, "traits.min_branch_length_cm": 5.0})
    assert config.skeleton.level_width_cm == 3.0 and config.traits.min_branch_length_cm == 5.0
    assert ExtractionConfig.from_dict(config.to_dict()) == config
    assert ExtractionConfig.from_dict({}) == ExtractionConfig()
    with pytest.raises(DatrInputError, match=r"ExtractionConfig: unknown key 'skeleton\.nope'"):
        ExtractionConfig().with_values({"skeleton.nope": 1})
    with pytest.raises(DatrInputError, match=r"ExtractionConfig: unknown key 'trunk\.nope'"):
        ExtractionConfig.from_dict({"trunk": {"nope": 1}})


def test_strays_below_the_foot_do_not_move_the_base(tree):
    points, _ = _sample(tree, 20000, seed=4)
    # a patch of wrong depth 15 cm below and 10 cm behind the base, as a failed stereo match leaves it
    stray = np.random.default_rng(5).uniform(-0.02, 0.02, (400, 3)) * [1, 1, 0.5] + [0.03, 0.10, -0.15]
    clean = extract_traits(points)
    with_stray = extract_traits(np.concatenate([points, stray]))
    assert with_stray.counts["foot"] < with_stray.counts["ground"]
    assert with_stray.traits.trunk_diameter_cm == pytest.approx(clean.traits.trunk_diameter_cm, abs=0.02)
    assert with_stray.traits.tree_height_m == pytest.approx(clean.traits.tree_height_m, abs=0.01)


def test_a_tree_stored_upside_down_is_turned_over_or_a_declared_axis_refused(tree):
    points, _ = _sample(tree, 20000, seed=6)
    upright = extract_traits(points).traits
    flipped = points * [1, -1, -1]  # turned 180 degrees about x: the trunk at the top, z still "up"
    found = extract_traits(flipped)
    assert "opposite" in found.up_source
    assert found.traits.trunk_diameter_cm == pytest.approx(upright.trunk_diameter_cm, abs=0.2)
    assert found.traits.tree_height_m == pytest.approx(upright.tree_height_m, abs=0.03)
    from datr_tools.skeleton.preprocess import PreprocessConfig

    with pytest.raises(DatrInputError, match="stands the tree on its head"):
        extract_traits(flipped, config=ExtractionConfig(preprocess=PreprocessConfig(up_axis="+z")))


def test_measured_traits_carry_their_quality(tree):
    points, _ = _sample(tree, 20000, seed=7)
    traits = extract_traits(points).traits
    quality = traits.quality
    assert quality.height_truncated is None  # no camera frame: unknown, not false
    assert quality.trunk_estimator == "circle" and 0 <= quality.trunk_uncertainty_cm < 0.1
    row = traits.summary()
    assert row["height_truncated"] == "unknown" and row["trunk_estimator"] == "circle"
    record = traits.to_dict()
    assert record["status"] == str(quality.status) and record["trunk"]["profile"][0]["height_cm"] == 10
    assert tree.traits.quality is None and "status" not in tree.traits.to_dict()  # ground truth


def test_the_real_field_frame_agrees_with_itself_however_it_is_read(sample_data):
    """datr traits on the raw cloud: its own mask (release layout), the cloud alone turned upside down."""
    from datr_tools.io.images import read_rgb
    from datr_tools.io.zed_cloud import read_zed_cloud
    from datr_tools.traits.view import view_from_cloud

    points = read_zed_cloud(sample_data / "field_tree" / "point" / "frame_00001.ply").points_m
    _, alpha = read_rgb(sample_data / "field_tree" / "color" / "frame_00001.png")
    with_mask = extract_traits(points, view=view_from_cloud(points, mask=alpha))
    flipped = points * [1, -1, -1]
    alone = extract_traits(flipped, view=view_from_cloud(flipped))
    assert with_mask.trunk.estimator == "silhouette" and with_mask.traits.quality.height_truncated is True
    assert alone.traits.quality.height_truncated is None
    assert abs(with_mask.traits.trunk_diameter_cm - alone.traits.trunk_diameter_cm) < 0.3
    assert with_mask.traits.tree_height_m == pytest.approx(alone.traits.tree_height_m, abs=0.03)


def _inflated_trunk(points: np.ndarray, outward_m: float) -> np.ndarray:
    """A completion's guess of the trunk: the trunk's points from 5 to 60 cm moved ``outward_m``
    away from their slice's centre."""
    near_trunk = (points[:, 2] > 0.05) & (points[:, 2] < 0.6) & (np.hypot(points[:, 0], points[:, 1]) < 0.1)
    trunk = points[near_trunk]
    moved = []
    for low in np.arange(0.05, 0.6, 0.02):
        slice_ = trunk[(trunk[:, 2] >= low) & (trunk[:, 2] < low + 0.02)]
        if len(slice_):
            centre = np.median(slice_[:, :2], axis=0)
            radial = slice_[:, :2] - centre
            radial /= np.linalg.norm(radial, axis=1, keepdims=True)
            moved.append(np.column_stack([slice_[:, :2] + outward_m * radial, slice_[:, 2]]))
    return np.vstack(moved)


def test_the_trunk_is_measured_on_the_measured_points_alone(tree):
    points, _ = _sample(tree, 30000, seed=8)
    guessed = _inflated_trunk(points, 0.015)
    both = np.vstack([points, guessed])
    measured = np.arange(len(both)) < len(points)
    alone = extract_traits(points).traits.trunk_diameter_cm
    mixed = extract_traits(both).traits
    flagged = extract_traits(both, measured=measured)
    assert abs(mixed.trunk_diameter_cm - alone) > 0.5  # the guess does move a trunk measured on every point
    assert flagged.traits.trunk_diameter_cm == pytest.approx(alone, abs=0.02)
    assert flagged.traits.branch_count == mixed.branch_count  # the skeleton and branches use every point
    every = extract_traits(points, measured=np.ones(len(points), bool)).traits
    assert (every.trunk_diameter_cm, every.branch_count) == (alone, extract_traits(points).traits.branch_count)
    with pytest.raises(DatrInputError, match="one flag per point"):
        extract_traits(both, measured=measured[:-1])
    with pytest.raises(DatrInputError, match="measured flags no point"):
        extract_traits(both, measured=np.zeros(len(both), bool))
