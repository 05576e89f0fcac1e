import numpy as np
import pytest
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.io.clouds import write_cloud
from datr_tools.synth.generator import generate_tree
from datr_tools.traits.extract import METHOD, ExtractionConfig, extract_traits, extract_traits_from_file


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
    assert np.median([b.crotch_angle_deg for b in counted]) == pytest.approx(np.median([b.crotch_angle_deg for b in truth.branches if b.counted]), abs=10)


def test_one_side_of_the_tree(tree):
    points, normals = _sample(tree, 40000, seed=2)
    camera = np.array([1.0, 0.3, 0.0])
    seen = normals @ (camera / np.linalg.norm(camera)) > 0.05  # the half of every branch facing the camera
    found = extract_traits(points[seen]).traits
    assert found.trunk_diameter_cm == pytest.approx(tree.traits.trunk_diameter_cm, abs=0.1)
    assert abs(found.branch_count - tree.traits.branch_count) <= 3


def test_units_and_frames_from_a_file(tree, tmp_path):
    points, _ = _sample(tree, 15000, seed=3)
    camera_frame = points @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T * 1000  # y down, millimetres
    np.save(tmp_path / "tree.npy", camera_frame)
    with pytest.raises(DatrInputError, match="tree.npy.*units"):
        extract_traits_from_file(tmp_path / "tree.npy")
    result = extract_traits_from_file(tmp_path / "tree.npy", units="mm")
    assert result.up_source.startswith("input axis -y")
    assert result.traits.trunk_diameter_cm == pytest.approx(tree.traits.trunk_diameter_cm, abs=0.1)
    write_cloud(tmp_path / "stub.ply", np.random.default_rng(0).uniform(0, 0.2, (300, 3)))
    with pytest.raises(DatrInputError, match="stub.ply"):
        extract_traits_from_file(tmp_path / "stub.ply")


def test_configuration_round_trip_and_dotted_changes():
    config = ExtractionConfig().with_values(**{"skeleton.level_width_cm": 3.0, "traits.min_branch_length_cm": 5.0})
    assert config.skeleton.level_width_cm == 3.0 and config.traits.min_branch_length_cm == 5.0
    assert ExtractionConfig.from_dict(config.to_dict()) == config
    assert ExtractionConfig.from_dict({}) == ExtractionConfig()
    with pytest.raises(DatrInputError, match="unknown extraction option"):
        ExtractionConfig().with_values(**{"skeleton.nope": 1})
    with pytest.raises(DatrInputError, match="bad extraction configuration"):
        ExtractionConfig.from_dict({"trunk": {"nope": 1}})
