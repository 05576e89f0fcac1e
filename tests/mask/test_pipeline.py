"""mask_capture end to end: stage order, outputs, the tree frame, configuration round trip."""

import json

import cv2
import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.evaluate.masks import read_tree_labels, score_mask, thin_structure_mask
from datr_tools.io.camera import transform_points
from datr_tools.io.frames import Capture, load_capture, load_synth_frame
from datr_tools.mask.outputs import colourise_depth, fill_depth_from_nearest
from datr_tools.mask.pipeline import STAGES, MaskConfig, mask_capture, save_masked_capture, with_final_mask
from datr_tools.sample_data import sample_path

from .orchard_scene import orchard_frame  # noqa: F401  (fixture)

RULES = MaskConfig(method="rules")


def test_the_rule_stages_in_order_with_counts_and_scores(orchard_frame):
    capture, labels = orchard_frame
    masked = mask_capture(capture, RULES, debug=True)
    names = ["distance", "sky", "ground", "target", "neighbours", "cleanup"]
    assert [stage.name for stage in masked.stages] == names
    counts = masked.pixel_counts
    assert list(counts) == ["input", *names]
    assert counts["input"] == capture.shape[0] * capture.shape[1]
    assert counts["distance"] > counts["sky"] > counts["ground"] > counts["neighbours"]
    # the rule-based stages are near perfect on this analytic frame (perfect depth, flat colours)
    final = score_mask(masked.mask, labels == 1)
    assert final.iou > 0.9 and final.thin_recall > 0.7
    assert score_mask(masked.stage_masks["sky"], labels == 1).iou < final.iou
    assert all(stage.debug is not None for stage in masked.stages)
    assert mask_capture(capture, RULES).stages[0].debug is None


def test_the_learned_segmenter_keeps_the_target_of_an_engine_frame(sample_data):
    tree_dir = sample_path("synth", "r2s_4_0002")
    capture = load_synth_frame(tree_dir, 0)
    masked = mask_capture(capture, debug=True)
    assert (
        [stage.name for stage in masked.stages]
        == list(STAGES)
        == ["distance", "sky", "ground", "target", "segment", "ownership"]
    )
    truth = read_tree_labels(tree_dir / "frames" / "labels_0000.png")
    learned, rules = score_mask(masked.mask, truth), score_mask(mask_capture(capture, RULES).mask, truth)
    assert learned.iou > 0.9 and learned.iou > rules.iou + 0.05
    probability = masked.stage("segment").debug["probability"]
    assert probability.shape == capture.shape and probability.min() >= 0 and probability.max() <= 1
    assert masked.confidence.score == 1.0 and masked.confidence.warnings() == ()


def test_a_mask_the_segmenter_reads_two_ways_is_flagged(sample_data):
    # neighbour branches cross this tree's crown at its depth: the mirrored frame reads them otherwise
    tree_dir = sample_path("synth", "r2s_4_0001")
    masked = mask_capture(load_synth_frame(tree_dir, 0))
    learned = score_mask(masked.mask, read_tree_labels(tree_dir / "frames" / "labels_0000.png"))
    assert 0.75 < learned.iou < 0.9
    assert masked.confidence.score < 1 and "mask_uncertain" in masked.confidence.warnings()[0]


def test_multimodal_outputs(orchard_frame):
    capture, _ = orchard_frame
    masked = mask_capture(capture)
    mask = masked.mask
    assert (masked.masked_rgb_white[~mask] == 255).all()
    assert (masked.masked_rgb_white[mask] == capture.rgb[mask]).all()
    assert (masked.masked_rgba[..., 3] == np.where(mask, 255, 0)).all()
    near, far = masked.depth_colour_range_m
    assert 1.8 < near < far < 2.3
    # jet: the nearest tree pixels are blue, the farthest red
    depth = np.where(mask, capture.depth_m, np.nan)
    nearest = np.unravel_index(np.nanargmin(depth), depth.shape)
    farthest = np.unravel_index(np.nanargmax(depth), depth.shape)
    assert masked.depth_colour_rgba[nearest][2] > masked.depth_colour_rgba[nearest][0]
    assert masked.depth_colour_rgba[farthest][0] > masked.depth_colour_rgba[farthest][2]
    assert (masked.depth_colour_rgba[..., 3][~mask] == 0).all()
    points = masked.points_camera_m
    assert len(points) == int((mask & np.isfinite(capture.depth_m)).sum())
    assert np.median(points[:, 2]) == pytest.approx(2.0, abs=0.05)


def test_tree_frame_is_ground_aligned_with_the_trunk_base_at_the_origin(orchard_frame):
    capture, _labels = orchard_frame
    masked = mask_capture(capture)
    tree = masked.points_tree_m
    assert tree[:, 2].min() > -0.02 and tree[:, 2].max() > 1.5  # z up, base on the ground
    base_pixels = masked.point_pixels[:, 0] > masked.point_pixels[:, 0].max() - 5
    assert np.abs(np.median(tree[base_pixels, 0])) < 0.03  # the trunk stands at x = 0
    # the trunk's axis (its 3 cm radius behind the visible front) is at y = 0
    assert np.median(tree[base_pixels, 1]) == pytest.approx(-0.03, abs=0.02)
    rotation = masked.camera_to_tree[:3, :3]
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(transform_points(masked.camera_to_tree, masked.points_camera_m), tree)
    assert masked.tree_frame_info["up_source"] == "ground plane"


def test_synthetic_frame_tree_frame_matches_the_world(sample_data):
    tree_dir = sample_path("synth", "r2s_4_0002")
    capture = load_synth_frame(tree_dir, 0)
    masked = mask_capture(capture)
    truth = read_tree_labels(tree_dir / "frames" / "labels_0000.png")
    score = score_mask(masked.mask, truth)
    assert score.iou > 0.8 and score.thin_recall > 0.7
    # world frame of datr synth = the tree frame: compare the estimated one with the pose
    world = transform_points(capture.camera.pose, masked.points_camera_m)
    estimated = masked.points_tree_m
    assert np.abs(np.median(world[:, 2] - estimated[:, 2])) < 0.05
    assert np.abs(np.median(world[:, 0] - estimated[:, 0])) < 0.05


def test_masking_a_frame_twice_gives_the_same_outputs(sample_data):
    capture = load_synth_frame(sample_path("synth", "r2s_4_0002"), 0)
    one, two = mask_capture(capture), mask_capture(capture)
    for stage_one, stage_two in zip(one.stages, two.stages, strict=True):
        assert np.array_equal(stage_one.mask, stage_two.mask), stage_one.name
    for name in ("masked_rgb_white", "masked_rgba", "depth_colour_rgba", "points_camera_m", "camera_to_tree"):
        assert np.array_equal(getattr(one, name), getattr(two, name)), name


def test_a_final_mask_given_afterwards_is_one_more_step_and_its_cloud(orchard_frame):
    capture, _ = orchard_frame
    masked = mask_capture(capture)
    same = with_final_mask(masked, masked.mask, name="read back", info={"source": "mask.png"})
    assert [stage.name for stage in same.stages] == [*STAGES, "read back"]
    assert same.stage("read back").info == {"source": "mask.png"}
    for name in ("points_camera_m", "camera_to_tree", "masked_rgba", "depth_colour_rgba"):
        assert np.array_equal(getattr(same, name), getattr(masked, name)), name
    top_cut = masked.mask.copy()
    top_cut[: capture.shape[0] // 2] = False
    cut = with_final_mask(masked, top_cut)
    assert np.array_equal(cut.mask, top_cut) and cut.target == masked.target
    assert len(cut.points_camera_m) == int((top_cut & np.isfinite(capture.depth_m)).sum())
    with pytest.raises(DatrInputError, match="a mask of"):
        with_final_mask(masked, top_cut[1:])


def test_datr_release_frame_honours_its_alpha_mask(sample_data):
    capture = load_capture(
        sample_path("field_tree", "color", "frame_00001.png"),
        cloud=sample_path("field_tree", "point", "frame_00001.ply"),
    )
    masked = mask_capture(capture)
    assert masked.initial_mask.sum() == capture.prior_mask.sum()
    assert not (masked.mask & ~capture.prior_mask).any()
    assert score_mask(masked.mask, capture.prior_mask).recall > 0.9
    assert masked.tree_frame_info["up_source"] != "ground plane"  # the released cloud has no ground
    assert masked.points_tree_m[:, 2].max() > 1.5  # the tree stands up in the tree frame


def test_save_outputs_and_report(tmp_path, orchard_frame):
    capture, _ = orchard_frame
    masked = mask_capture(capture)
    paths = save_masked_capture(masked, tmp_path / "out", debug_images=True)
    mask_png = cv2.imread(str(paths["mask"]), cv2.IMREAD_UNCHANGED)
    assert mask_png.dtype == np.uint8 and set(np.unique(mask_png)) == {0, 255}
    assert ((mask_png == 255) == masked.mask).all()
    rgba = cv2.imread(str(paths["masked_rgba"]), cv2.IMREAD_UNCHANGED)
    assert rgba.shape[2] == 4 and (rgba[..., 3] == masked.masked_rgba[..., 3]).all()
    report = json.loads(paths["report"].read_text())
    assert report["pixel_counts"] == masked.pixel_counts
    assert MaskConfig.from_dict(report["config"]) == MaskConfig()
    assert report["depth_colour_map"]["name"] == "jet"
    assert (tmp_path / "out" / "stages" / f"{len(STAGES)}_{STAGES[-1]}.png").is_file()
    from datr_tools.io.clouds import read_cloud

    cloud = read_cloud(paths["cloud_tree"])
    assert cloud.units == "m" and len(cloud.points_m) == len(masked.points_camera_m)
    np.testing.assert_allclose(cloud.points_m, masked.points_tree_m, atol=1e-9)


def test_config_round_trip_and_overrides(tmp_path):
    config = MaskConfig().with_values({"distance.max_depth_m": 3.0, "sky.estimator": "colour"})
    assert MaskConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    assert MaskConfig.from_dict({"cleanup": {"max_gap_m": 0.1}}).cleanup.max_gap_m == 0.1
    with pytest.raises(DatrInputError, match=r"MaskConfig: unknown key 'sky\.colour_tol'"):
        MaskConfig.from_dict({"sky": {"colour_tol": 1}})
    with pytest.raises(DatrInputError, match=r"MaskConfig: unknown key 'skyy'"):
        MaskConfig.from_dict({"skyy": {}})
    assert MaskConfig.from_dict({"ground": {"min_height_m": 0}}).ground.min_height_m == 0.0  # ints pass as floats
    for bad, key in (
        ({"method": "magic"}, "method"),
        ({"segment": {"threshold": "x"}}, "segment.threshold"),
        ({"use_prior_mask": 1}, "use_prior_mask"),
        ({"depth_colour_range_m": [1, "a"]}, "depth_colour_range_m"),
    ):
        with pytest.raises(DatrInputError, match=f"MaskConfig '{key}' must be"):
            MaskConfig.from_dict(bad)


def test_disabled_stages_pass_the_mask(orchard_frame):
    capture, _ = orchard_frame
    # the target stage removes nothing: it has no switch
    config = MaskConfig().with_values({f"{stage}.enabled": False for stage in STAGES if stage != "target"})
    masked = mask_capture(capture, config)
    assert masked.mask.all()


def test_depth_fill_and_colour_range():
    depth = np.full((5, 5), np.nan, np.float32)
    depth[0, 0], depth[4, 4] = 1.0, 3.0
    mask = np.ones((5, 5), bool)
    filled = fill_depth_from_nearest(depth, mask)
    assert filled[1, 0] == 1.0 and filled[3, 4] == 3.0 and np.isfinite(filled).all()
    rgba, depth_range = colourise_depth(depth, mask, depth_range_m=(1.0, 3.0))
    assert depth_range == (1.0, 3.0)
    assert tuple(rgba[0, 0, :3]) == (0, 0, 128) and tuple(rgba[4, 4, :3]) == (128, 0, 0)


def test_capture_without_tree_depth_is_refused():
    from datr_tools.io.camera import zed_x_mini_4mm

    camera = zed_x_mini_4mm(resolution_scale=0.1)
    capture = Capture(rgb=np.zeros((*camera.shape, 3), np.uint8), depth_m=np.full(camera.shape, np.nan), camera=camera)
    with pytest.raises(DatrInputError, match="central image columns"):
        mask_capture(capture)


def test_thin_structure_widths():
    mask = np.zeros((60, 60), bool)
    mask[10, 5:55] = True  # 1 px
    mask[20:23, 5:55] = True  # 3 px
    mask[30:34, 5:55] = True  # 4 px
    mask[40:50, 5:55] = True  # 10 px
    thin = thin_structure_mask(mask)
    assert thin[10, 5:55].all() and thin[20:23, 10:50].all()
    assert not thin[30:34, 10:50].any() and not thin[40:50, 10:50].any()
