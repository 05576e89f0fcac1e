import dataclasses

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.evaluate.metrics import nearest_distances
from datr_tools.io.camera import transform_points
from datr_tools.io.clouds import read_cloud
from datr_tools.mask.pipeline import mask_capture
from datr_tools.recon import capture_sources, open_tree_captures, reconstruct
from datr_tools.recon.zed_planar import (
    BEHIND,
    REJECTED,
    SAME_SURFACE,
    UNJUDGED,
    ZedPlanarConfig,
    classify_against_view,
    connected_to_tree,
    evenly_spaced,
    supported_voxel_means,
)


@pytest.fixture(scope="module")
def tree_and_mask(tiny_synth_trees):
    (tree,) = open_tree_captures(tiny_synth_trees[0])
    return tree, mask_capture(tree.view)


def test_synth_tree_folder_opens_with_its_trajectory(tiny_synth_trees):
    (tree,) = open_tree_captures(tiny_synth_trees[0])
    assert tree.tree_id == tiny_synth_trees[0].name
    assert [f.rgb.name for f in tree.trajectory] == ["rgb_0001.png", "rgb_0002.png", "rgb_0003.png"]
    assert all(f.camera is not None and f.depth is not None for f in tree.trajectory)
    assert tree.view.camera.shape == tree.view.rgb.shape[:2]


def test_datr_release_frame_opens_as_one_tree_without_trajectory(sample_data):
    ((tree_id, _, view, trajectory),) = capture_sources(sample_data / "field_tree")
    assert tree_id == "field_tree" and trajectory == ()
    assert view.cloud is not None and view.cloud.name == "frame_00001.ply"


def test_not_a_capture_is_a_clear_error(tmp_path):
    with pytest.raises(DatrInputError, match="not a capture"):
        capture_sources(tmp_path)
    with pytest.raises(DatrInputError, match="not found"):
        capture_sources(tmp_path / "missing")


def test_zed_single_is_the_masked_partial_cloud(tree_and_mask):
    tree, masked = tree_and_mask
    result = reconstruct(tree, masked, method="zed-single")
    np.testing.assert_array_equal(result.points_m, masked.points_camera_m)
    assert result.metric and not result.has_mesh


def test_zed_planar_fuses_the_trajectory_onto_the_tree(tree_and_mask, tiny_synth_trees):
    tree, masked = tree_and_mask
    result = reconstruct(tree, masked, method="zed-planar", debug=True)
    frames = result.debug["frames"]
    assert len(frames) == 3 and all(f["same_surface"] > 0 for f in frames)
    # most tree pixels of the capture view were seen again and averaged
    observations = result.debug["observations_per_pixel"][masked.mask & np.isfinite(masked.capture.depth_m)]
    assert np.median(observations) >= 3
    ground_truth = read_cloud(tiny_synth_trees[0] / "tree.ply", units="m", mesh_points=50_000).points_m
    fused = nearest_distances(transform_points(tree.camera.pose, result.points_m), ground_truth)
    single = nearest_distances(transform_points(tree.camera.pose, masked.points_camera_m), ground_truth)
    # the frames land on the tree through their poses, and averaging depth lowers the stereo noise
    assert np.median(fused) < np.median(single)


def test_classify_against_view_by_hand(tree_and_mask):
    _, masked = tree_and_mask
    seen = masked.points_camera_m[::50]
    config = ZedPlanarConfig()
    kind, _rows, _cols = classify_against_view(seen, masked, config)
    assert np.mean(kind == SAME_SURFACE) > 0.95  # the view's own points re-observe its surface
    np.testing.assert_array_equal(kind[[0]], classify_against_view(seen[[0]], masked, config)[0])
    behind = seen * (1 + 0.06 / seen[:, 2:3])  # 6 cm farther along the same rays
    assert np.mean(classify_against_view(behind, masked, config)[0] == BEHIND) > 0.9
    in_front = seen * (1 - 0.2 / seen[:, 2:3])  # 20 cm nearer: space the view saw empty
    # (a few pass where a nearer branch covers a neighbouring pixel, and the stereo model's strays,
    # pushed 10-35 cm back, land on the tree again: the test is conservative)
    assert np.mean(classify_against_view(in_front, masked, config)[0] == REJECTED) > 0.85
    far_behind = seen * (1 + 1.0 / seen[:, 2:3])  # the next row: projects into the mask, far from the tree
    assert np.mean(classify_against_view(far_behind, masked, config)[0] == REJECTED) > 0.9


def test_points_the_view_cannot_judge(tree_and_mask):
    _, masked = tree_and_mask
    config = ZedPlanarConfig()
    tree_to_camera = np.linalg.inv(masked.camera_to_tree)
    # the trunk axis above the top of the image (the crown the capture view cut off)
    axis = transform_points(tree_to_camera, np.array([[0.0, 0.0, h] for h in np.arange(0.5, 20.0, 0.05)]))
    rows = masked.camera.project(axis, world=False)[0][:, 1]
    above_image = axis[np.argmax(rows < -5)]
    assert rows.min() < -5
    assert classify_against_view(above_image[None], masked, config)[0][0] == UNJUDGED
    beside_the_row = above_image + transform_points(tree_to_camera, np.array([[2.0, 0, 0]]))[0] - tree_to_camera[:3, 3]
    assert classify_against_view(beside_the_row[None], masked, config)[0][0] == REJECTED  # the next tree's
    assert classify_against_view(-above_image[None], masked, config)[0][0] == REJECTED  # behind the camera


def test_connected_to_tree_follows_chains_of_close_points():
    tree = np.zeros((1, 3))
    chain = np.array([[0.03, 0, 0], [0.06, 0, 0], [0.09, 0, 0]])  # 3 cm apart, from the tree outwards
    island = np.array([[0.5, 0, 0], [0.52, 0, 0]])  # close to each other, 41 cm from the chain
    kept = connected_to_tree(np.concatenate([chain, island]), tree, max_link_m=0.04)
    np.testing.assert_array_equal(kept, [True, True, True, False, False])
    assert not connected_to_tree(chain, tree, max_link_m=0.02).any()
    assert not connected_to_tree(chain, tree, max_link_m=0.0).any()
    assert connected_to_tree(np.zeros((0, 3)), tree, max_link_m=0.04).shape == (0,)


def test_zed_planar_needs_a_trajectory(tree_and_mask):
    tree, masked = tree_and_mask
    with pytest.raises(DatrInputError, match="trajectory"):
        reconstruct(dataclasses.replace(tree, trajectory=()), masked, method="zed-planar")
    with pytest.raises(DatrInputError):
        ZedPlanarConfig(max_frames=0)


def test_evenly_spaced_keeps_both_ends():
    assert evenly_spaced(tuple(range(10)), 4) == (0, 3, 6, 9)
    assert evenly_spaced((1, 2), 5) == (1, 2)


def test_supported_voxel_means_keep_what_several_frames_saw():
    seen_by_three = np.array([[0.001, 0.002, 0.003]])
    frames = [seen_by_three + 0.001 * k for k in range(3)] + [np.array([[0.5, 0.5, 0.5]])]  # the last: one frame only
    means = supported_voxel_means(frames, voxel_m=0.01, min_frames=3)
    np.testing.assert_allclose(means, [[0.002, 0.003, 0.004]])
    # one frame putting three points in a voxel is still one frame
    assert len(supported_voxel_means([np.repeat(seen_by_three, 3, axis=0)], voxel_m=0.01, min_frames=2)) == 0
    assert supported_voxel_means([np.zeros((0, 3))], voxel_m=0.01, min_frames=1).shape == (0, 3)
