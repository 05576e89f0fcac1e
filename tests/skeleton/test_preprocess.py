import numpy as np
import pytest
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.preprocess import PreprocessConfig, preprocess_cloud, rotation_to_z
from datr_tools.synth.generator import generate_tree


@pytest.fixture(scope="module")
def tree_points():
    tree = generate_tree(4)
    return np.asarray(trimesh.sample.sample_surface(tree.mesh, 12000, seed=2)[0]), tree.traits.tree_height_m


def _camera_frame(points):
    """Tree frame -> a camera 1.5 m away looking at the tree (OpenCV axes: y down), camera 1.2 m high."""
    rotation = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # z up -> -y
    return points @ rotation.T + [0.1, 1.2, 1.5]


def test_rotation_to_z():
    for up in ([0, 0, 1], [0, 0, -1], [0, -1, 0], [1, 2, 3]):
        up = np.asarray(up, float) / np.linalg.norm(up)
        rotation = rotation_to_z(up)
        np.testing.assert_allclose(rotation @ up, [0, 0, 1], atol=1e-12)
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)


def test_z_up_input_keeps_its_axis_and_base_goes_to_the_origin(tree_points):
    points, height = tree_points
    result = preprocess_cloud(points + [1.0, 2.0, 3.0])
    assert result.up_source.startswith("input axis +z")
    assert result.points_m[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    assert result.points_m[:, 2].max() == pytest.approx(height, abs=0.01)
    np.testing.assert_allclose(result.transform[:3, :3], np.eye(3), atol=1e-12)
    base = result.points_m[result.points_m[:, 2] < 0.02]
    assert np.abs(base[:, :2].mean(axis=0)).max() < 0.005


def test_camera_frame_cloud_is_turned_upright(tree_points):
    points, height = tree_points
    camera = _camera_frame(points)
    result = preprocess_cloud(camera)
    assert result.up_source.startswith("input axis -y")
    assert result.points_m[:, 2].max() == pytest.approx(height, abs=0.01)
    # the transform maps the input onto the output, and the input is untouched
    mapped = result.to_tree_frame(camera)
    assert mapped[:, 2].min() == pytest.approx(0.0, abs=0.005)
    np.testing.assert_allclose(np.sort(mapped[:, 2])[-1], result.points_m[:, 2].max(), atol=0.005)
    assert result.counts["input"] == len(camera) and result.counts["voxel"] <= len(camera)
    assert not result.points_m.flags.writeable


def test_tilted_cloud_uses_the_principal_axis_with_the_thick_end_down(tree_points):
    points, height = tree_points
    angle = np.radians(135)  # upside down and tilted: no input axis near the tree's
    tilt = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    result = preprocess_cloud(points @ tilt.T)
    assert result.up_source.startswith("principal axis")
    assert result.points_m[:, 2].max() == pytest.approx(height, rel=0.03)
    trunk = result.points_m[(result.points_m[:, 2] > 0.2) & (result.points_m[:, 2] < 0.4)]
    assert np.ptp(trunk[:, 0]) < 0.1  # the bare trunk is at the bottom, not the crown


def test_ground_plane_is_found_and_removed(tree_points):
    points, height = tree_points
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 80), np.linspace(-1, 1, 80), [0.0]), axis=-1).reshape(-1, 3)
    camera = _camera_frame(np.concatenate([points, grid]))
    result = preprocess_cloud(camera)
    assert result.up_source == "ground plane (RANSAC)"
    assert result.ground_plane is not None
    assert result.points_m[:, 2].max() == pytest.approx(height, abs=0.03)
    assert np.ptp(result.points_m[result.points_m[:, 2] < 0.05, 0]) < 0.15  # the ground is gone
    with pytest.raises(DatrInputError, match="no ground plane"):
        preprocess_cloud(points, config=PreprocessConfig(up_axis="ground"))


def test_declared_axis_and_far_clutter(tree_points):
    points, _height = tree_points
    clutter = np.random.default_rng(0).normal([2.0, 2.0, 1.0], 0.02, (200, 3))
    result = preprocess_cloud(np.concatenate([points, clutter]), config=PreprocessConfig(up_axis="+z"))
    assert result.up_source == "declared +z"
    assert np.abs(result.points_m[:, :2]).max() < 1.5  # the cluster 2.8 m away was dropped
    with pytest.raises(DatrInputError, match="up_axis"):
        PreprocessConfig(up_axis="up")


def test_strays_behind_the_tree_along_the_rays_are_found():
    from datr_tools.geometry.trunk_axis import strays_behind
    from datr_tools.io.camera import Camera

    camera = Camera(fx=1262.0, fy=1262.0, cx=600.0, cy=960.0, width=1200, height=1920)
    rng = np.random.default_rng(0)
    trunk = np.stack([rng.uniform(-0.03, 0.03, 20000), rng.uniform(-0.5, 0.5, 20000), np.full(20000, 1.4)], axis=1)
    patch = trunk[(trunk[:, 1] > 0.40) & (trunk[:, 0] > 0)][:300] * (1 + 0.25 / 1.4)  # pushed 25 cm back along the rays
    twig = np.stack(
        [np.full(300, 0.2), np.linspace(-0.1, 0.1, 300), np.full(300, 1.41)], axis=1
    )  # apart, at the tree's depth
    points = np.concatenate([trunk, patch, twig])
    stray = strays_behind(points, camera)
    assert stray[len(trunk) : len(trunk) + len(patch)].all()
    assert not stray[: len(trunk)].any() and not stray[len(trunk) + len(patch) :].any()


def test_the_foot_is_the_main_structures_and_a_declared_axis_is_turned_onto_the_trunk(tree_points):
    points, height = tree_points
    tilt = np.radians(8)
    lean = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    camera = _camera_frame(points @ lean.T)  # a camera pitched by 8 degrees: -y is not the trunk's axis
    declared = preprocess_cloud(camera, config=PreprocessConfig(up_axis="-y"))
    found = preprocess_cloud(camera)
    assert "refined to the trunk axis" in declared.up_source and "refined to the trunk axis" in found.up_source
    np.testing.assert_allclose(declared.transform[:3, :3], found.transform[:3, :3], atol=1e-6)
    assert declared.points_m[:, 2].max() == pytest.approx(height, abs=0.03)


def test_slab_centres_kept_to_a_guide_do_not_follow_a_branch_past_a_hidden_trunk():
    from datr_tools.geometry.trunk_axis import slab_centres

    rng = np.random.default_rng(0)
    angle, z = rng.uniform(-np.pi / 2, np.pi / 2, 30000), rng.uniform(0.0, 0.6, 30000)
    trunk = np.column_stack([0.025 * np.sin(angle), -0.025 * np.cos(angle), z])
    trunk = trunk[(z < 0.24) | (z > 0.32)]  # a branch in front hides the trunk there
    s = rng.uniform(0.0, 0.5, 20000)  # a branch leaving at 24 cm, 30 degrees from the trunk, densely seen
    branch = np.column_stack([0.5 * s, np.zeros_like(s), 0.24 + 0.87 * s]) + rng.normal(0, 0.008, (len(s), 3))
    points = np.vstack([trunk, branch])
    up, kwargs = np.array([0.0, 0.0, 1.0]), {"start_m": 0.0, "length_m": 0.6, "step_m": 0.02, "reach_m": 0.06}
    _, followed = slab_centres(points, up, centre=np.zeros(3), **kwargs)
    _, kept = slab_centres(points, up, centre=np.zeros(3), guide=lambda height: np.zeros(3), leash_m=0.05, **kwargs)
    assert np.linalg.norm(followed[-1]) > 0.1  # led away along the branch
    assert np.linalg.norm(kept, axis=1).max() < 0.05  # kept to the trunk
