import time

import numpy as np
import pytest
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.preprocess import PreprocessConfig
from datr_tools.skeleton.treelike import check_tree_like
from datr_tools.synth.generator import generate_tree

RNG = np.random.default_rng(3)
SQUARE = RNG.uniform(-1.0, 1.0, (40000, 2))


def _hedge(count: int = 400, length_m: float = 0.3) -> np.ndarray:
    """Short twigs every way in a 3 m long, 0.5 m deep, 1.5 m high box: thin parts, but no trunk
    to stand on."""
    starts = RNG.uniform([-1.5, -0.25, 0.0], [1.5, 0.25, 1.5], (count, 3))
    directions = RNG.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    along = RNG.uniform(0.0, length_m, (count, 150))
    return (starts[:, None, :] + along[..., None] * directions[:, None, :]).reshape(-1, 3)


@pytest.fixture(scope="module")
def tree_points():
    tree = generate_tree(4)
    points, faces = trimesh.sample.sample_surface(tree.mesh, 30000, seed=1)
    return np.asarray(points), np.asarray(tree.mesh.face_normals[faces])


def test_trees_pass_whole_or_one_sided_with_the_ground_or_in_a_camera_frame(tree_points):
    points, normals = tree_points
    check_tree_like(points)
    check_tree_like(points[normals[:, 0] > 0.05])  # the half facing one side
    camera_frame = points @ np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]).T + [0.1, 1.2, 1.8]  # y down
    check_tree_like(camera_frame)
    ground = np.column_stack([SQUARE, RNG.normal(0.0, 0.003, len(SQUARE))])
    check_tree_like(np.vstack([points, ground]), preprocess=PreprocessConfig(up_axis="+z"))


def test_a_whip_without_branches_is_a_tree():
    """A young tree's trunk alone, or a capture whose thin branches fell below a pixel: thin,
    standing in a vertical plane without filling it."""
    height = RNG.uniform(0.0, 1.8, 20000)
    angle = RNG.uniform(-np.pi / 2, np.pi / 2, 20000)  # the half a camera sees
    radius = 0.02 * (1 - 0.4 * height / 1.8)
    check_tree_like(np.column_stack([radius * np.sin(angle), -radius * np.cos(angle), height]))


def test_the_real_field_frame_passes(sample_data):
    from datr_tools.io.frames import read_zed_cloud

    check_tree_like(read_zed_cloud(sample_data / "field_tree" / "point" / "frame_00001.ply").points_m)


@pytest.mark.parametrize(
    ("points", "says"),
    [
        (RNG.uniform(0.0, 2.0, (30000, 3)), "scattered in 3-D"),
        (np.column_stack([SQUARE, np.zeros(len(SQUARE))]), "plane"),
        (np.column_stack([SQUARE[:, 0], np.zeros(len(SQUARE)), SQUARE[:, 1] + 1]), "plane"),
        (
            np.vstack([np.column_stack([SQUARE * 2, RNG.normal(0, 0.005, len(SQUARE))]), RNG.uniform(-2, 2, (300, 3))]),
            "no tree",
        ),
        (
            RNG.uniform(0.0, 2.0, (30000, 3)) * [1.0, 1.0, 0.2] + np.repeat([[0, 0, 0], [0, 0, 1]], 15000, axis=0),
            "trunk",
        ),
    ],
    ids=["random points", "flat plane", "vertical plane", "empty scene", "two layers of noise"],
)
def test_what_is_no_tree_is_refused(points, says):
    with pytest.raises(DatrInputError, match=says):
        check_tree_like(points, preprocess=PreprocessConfig(up_axis="+z"))  # as a scanner's file stands


def test_a_metric_cloud_must_be_tall_enough_and_a_capture_need_not_stand_on_one_trunk(tree_points):
    points, _ = tree_points
    with pytest.raises(DatrInputError, match=r"0\.1\d m tall"):
        check_tree_like(points * 0.05)
    check_tree_like(points * 0.05, metric=False)  # a reconstruction in its own unit
    beside = np.vstack([points, points + [1.5, 0.0, 0.0], points + [-1.5, 0.2, 0.0]])  # a row of three
    z_up = PreprocessConfig(up_axis="+z")
    with pytest.raises(DatrInputError, match="no trunk near its base"):
        check_tree_like(beside, preprocess=z_up)
    check_tree_like(beside, preprocess=z_up, single_tree=False)


def test_millions_of_random_points_are_refused_within_seconds():
    points = np.random.default_rng(0).uniform(0.0, 2.0, (2_000_000, 3))
    start = time.perf_counter()
    with pytest.raises(DatrInputError, match="no tree"):
        check_tree_like(points)
    assert time.perf_counter() - start < 5.0
