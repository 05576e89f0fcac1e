"""Tree finding along a pass: every tree once, at its position; trees the pass cut reported."""

import shutil

import numpy as np
import pytest

from datr_tools.row.find import CUT_AT_START, FOUND, TreeFindingConfig, detect_trunks, find_trees, write_tree_capture
from datr_tools.row.passes import open_row_pass


@pytest.fixture(scope="module")
def found(tiny_row):
    folder, row = tiny_row
    row_pass = open_row_pass(folder / "pass")
    return row_pass, find_trees(row_pass, trajectory_frames=4), row


def test_every_tree_is_found_once_within_ten_centimetres(found):
    _, trees, row = found
    truth = [tree["position_m"] for tree in row["trees"]]
    assert [tree.status for tree in trees] == [FOUND] * len(truth)
    assert [tree.tree_id for tree in trees] == [f"row_a_t{k:03d}" for k in range(len(truth))]
    errors = np.abs(np.array([tree.position_m for tree in trees]) - truth)
    assert errors.max() < 0.10, errors
    assert all(0 <= tree.position_sd_m < 0.05 for tree in trees)


def test_the_capture_view_shows_the_trunk_nearest_the_middle_and_trajectory_frames_surround_it(found):
    row_pass, trees, _ = found
    for tree in trees:
        assert tree.centre_offset <= 0.15
        assert len(tree.trajectory_frames) == 4 and tree.capture_frame not in tree.trajectory_frames
        assert list(tree.trajectory_frames) == sorted(tree.trajectory_frames)
        assert set(tree.trajectory_frames) <= set(row_pass.frames)


def test_a_tree_the_pass_starts_too_late_for_is_reported_cut(tiny_row, tmp_path):
    folder, row = tiny_row
    whole = open_row_pass(folder / "pass")
    late = tmp_path / "late"
    shutil.copytree(folder / "pass", late)
    for frame in whole.frames[:3]:  # the pass now starts 29 cm past the first trunk
        for path in (late / "frames").glob(f"*_{frame:04d}.*"):
            path.unlink()
    late_pass = open_row_pass(late)
    shift = late_pass.camera_centres_m()[0, 0] - whole.camera_centres_m()[0, 0]
    trees = find_trees(late_pass, config=TreeFindingConfig(min_detections=2))
    assert trees[0].status == CUT_AT_START
    assert abs(trees[0].position_m - (row["trees"][0]["position_m"] - shift)) < 0.10
    assert [tree.status for tree in trees[1:]] == [FOUND] * (len(row["trees"]) - 1)


def test_nothing_wider_than_the_widest_trunk_is_a_trunk(found):
    row_pass, trees, _ = found
    index = row_pass.frames.index(trees[1].capture_frame)
    depth, camera = row_pass.depth_m(index), row_pass.cameras[index]
    assert len(detect_trunks(depth, camera)) >= 1
    assert detect_trunks(depth, camera, config=TreeFindingConfig(max_trunk_width_m=0.005)) == []


def test_a_tree_capture_is_a_synth_tree_folder_that_datr_run_reads(found, tmp_path):
    from datr_tools.recon.capture import capture_sources

    row_pass, trees, _ = found
    folder = write_tree_capture(row_pass, trees[1], tmp_path / trees[1].tree_id)
    ((tree_id, _, _, trajectory),) = capture_sources(folder)
    assert tree_id == trees[1].tree_id and len(trajectory) == 4
    assert (folder / "frames" / "rgb_0000.png").read_bytes() == row_pass.frame_path(
        trees[1].capture_frame, "rgb"
    ).read_bytes()
