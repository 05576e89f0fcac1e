"""The learned refinement stage: inputs, bundled weights, pass-through, training round trip."""

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.evaluate.masks import read_tree_labels, score_mask
from datr_tools.io.frames import load_synth_frame
from datr_tools.mask.pipeline import MaskConfig, mask_capture
from datr_tools.mask.refine import (
    BLOCK_CHANNELS,
    CONTEXT_CHANNELS,
    build_refine_net,
    load_refine_net,
    pixel_context,
    refine_candidates,
    refine_inputs,
)
from datr_tools.sample_data import sample_path
from datr_tools.training.mask_refiner import fit_refiner, training_frame

from .orchard_scene import orchard_frame  # noqa: F401  (fixture)


def test_inputs_are_metric_and_signed_about_the_target_trunk():
    height, width = 40, 60
    candidate = np.zeros((height, width), bool)
    candidate[10:30, 20:40] = True
    depth = np.full((height, width), 2.0, np.float32)
    depth[10:20, 20:40] = 2.5
    rgb = np.zeros((height, width, 3), np.uint8)
    blocks, pixels, block, (rows, cols) = refine_inputs(
        rgb,
        depth,
        candidate,
        candidate,
        candidate,
        pixels_per_m=200.0,
        tree_depth_m=2.0,
        target_column_px=30,
        trunk_columns_px=[30, 50],
        lowest_row_px=39,
        working_px_per_m=100.0,
    )
    assert block == 2 and blocks.shape == (13, 20, 30) and pixels.shape == (12, candidate.sum())
    assert np.array_equal(candidate[rows, cols], np.ones(rows.size, bool))
    offset, height_m, other = blocks[8], blocks[9], blocks[10]
    assert offset[0, 0] == pytest.approx((1 - 30) / 200.0) and offset[0, -1] > 0
    assert height_m[-1, 0] == pytest.approx((39 - 39) / 200.0) and height_m[0, 0] > height_m[-1, 0]
    assert other[0, 25] == pytest.approx(1 / 200.0)  # cell centre column 51, 1 px from the trunk at 50
    at = {(r, c): k for k, (r, c) in enumerate(zip(rows, cols, strict=True))}
    assert pixels[4, at[15, 30]] == pytest.approx(0.5 / 0.5) and pixels[4, at[25, 30]] == 0
    assert blocks[4, 7, 15] == pytest.approx(1.0)
    assert (blocks[11] == 0).all() and (blocks[12] == 2).all()  # no neighbour stage: no ownership


def test_ownership_grids_reach_the_block_grid_at_any_working_resolution():
    height, width = 40, 60
    candidate = np.ones((height, width), bool)
    depth = np.full((height, width), 2.0, np.float32)
    margin = np.zeros((20, 30), np.float32)
    margin[:, 15:] = 0.5
    ownership = {"target_margin": margin, "target_path": np.ones((20, 30), np.float32)}
    for working_px_per_m, cells in ((100.0, (20, 30)), (50.0, (10, 15))):
        blocks, *_ = refine_inputs(
            np.zeros((height, width, 3), np.uint8),
            depth,
            candidate,
            candidate,
            candidate,
            pixels_per_m=200.0,
            tree_depth_m=2.0,
            target_column_px=30,
            trunk_columns_px=[30],
            lowest_row_px=39,
            working_px_per_m=working_px_per_m,
            ownership=ownership,
        )
        assert blocks.shape[1:] == cells
        assert blocks[11, :, 0].max() == 0 and blocks[11, :, -1].min() == 0.5 and (blocks[12] == 1).all()


def test_context_inputs_tell_a_thin_branch_from_a_trunk():
    height, width = 40, 60
    candidate = np.zeros((height, width), bool)
    candidate[5:35, 10:22] = True  # a 12 px trunk
    candidate[20, 30:55] = True  # a 1 px branch
    depth = np.full((height, width), 2.0, np.float32)
    rgb = np.zeros((height, width, 3), np.uint8)
    _, pixels, _, (rows, cols) = refine_inputs(
        rgb,
        depth,
        candidate,
        candidate,
        candidate,
        pixels_per_m=200.0,
        tree_depth_m=2.0,
        target_column_px=16,
        trunk_columns_px=[16],
        lowest_row_px=34,
        sensor_scale=0.5,
        context=True,
    )
    assert pixels.shape == (12 + CONTEXT_CHANNELS, candidate.sum())
    at = {(r, c): k for k, (r, c) in enumerate(zip(rows, cols, strict=True))}
    branch, trunk = at[20, 40], at[20, 16]
    cleanup_small, candidate_edge = pixels[12], pixels[17]
    assert cleanup_small[branch] == pytest.approx(3 / 9) and cleanup_small[trunk] == pytest.approx(1.0)
    assert candidate_edge[branch] == pytest.approx(0.5 / 5.0, abs=0.01)  # 1 px = 0.5 cm to the edge
    assert candidate_edge[trunk] > 5 * candidate_edge[branch]


def test_context_at_some_pixels_is_the_context_of_the_whole_image_there():
    rng = np.random.default_rng(1)
    candidate = rng.random((30, 40)) > 0.5
    cleanup = candidate & (rng.random((30, 40)) > 0.3)
    has_depth = candidate & (rng.random((30, 40)) > 0.2)
    relative = np.where(has_depth, rng.normal(0, 0.2, (30, 40)), 0).astype(np.float32)
    colour = rng.random((30, 40, 3)).astype(np.float32)
    options = {"pixels_per_m": 200.0, "sensor_scale": 0.5}
    everywhere = pixel_context(colour, candidate, cleanup, has_depth, relative, **options)
    at = np.flatnonzero(candidate)
    np.testing.assert_allclose(
        pixel_context(colour, candidate, cleanup, has_depth, relative, at=at, **options), everywhere[:, at], atol=1e-6
    )


def test_refine_candidates_add_the_trunk_foot_the_ground_cut_took():
    height, width = 60, 40
    cleanup = np.zeros((height, width), bool)
    cleanup[5:50, 18:22] = True  # the trunk, cut 3 cm above the ground at row 49
    ground = cleanup.copy()
    ground[10, 30:35] = True
    sky = np.ones((height, width), bool)
    sky[55:, :] = False
    candidates = refine_candidates(ground, sky, cleanup, target_column_px=20, pixels_per_m=100.0, trunk_foot_m=0.08)
    added = candidates & ~ground
    assert added[50:55, 17:23].all() and not added[:50].any() and not added[55:].any()
    assert not added[:, :17].any() and not added[:, 23:].any()
    assert np.array_equal(
        refine_candidates(ground, sky, cleanup, target_column_px=20, pixels_per_m=100.0, trunk_foot_m=0.0), ground
    )
    assert np.array_equal(
        refine_candidates(ground, None, cleanup, target_column_px=20, pixels_per_m=100.0, trunk_foot_m=0.08), ground
    )


@pytest.mark.parametrize("poolings", [2, 3])
def test_net_keeps_the_block_grid_shape(poolings):
    import torch

    net = build_refine_net(context=True, head_width=8, head_layers=2, poolings=poolings)
    assert net.cells(torch.zeros(1, BLOCK_CHANNELS, 50, 37)).shape == (1, 8, 50, 37)
    with pytest.raises(DatrInputError, match="poolings"):
        build_refine_net(poolings=4)


@pytest.mark.parametrize("head_layers", [1, 2])
def test_chunked_head_is_the_one_by_one_convolution_head(head_layers):
    import torch

    from datr_tools.mask.refine import HEAD_CHUNK_PX, PIXEL_CHANNELS

    torch.manual_seed(0)
    net = build_refine_net(context=True, head_width=8, head_layers=head_layers)
    pixels = 2 * HEAD_CHUNK_PX + 17  # two whole chunks and a short one
    cells = torch.randn(8, pixels, requires_grad=True)
    inputs = torch.randn(PIXEL_CHANNELS + CONTEXT_CHANNELS, pixels)
    convolved = net.head(torch.cat([cells, inputs])[None, ..., None])[0, 0, :, 0]
    expected = convolved + net.cleanup_gain * (2 * inputs[2] - 1)
    logits = net.pixel_logits(cells, inputs)
    assert torch.allclose(logits, expected, atol=1e-5)
    expected_gradient = torch.autograd.grad(expected.square().sum(), cells)[0]
    assert torch.allclose(torch.autograd.grad(logits.square().sum(), cells)[0], expected_gradient, atol=1e-4)


@pytest.fixture(scope="module")
def bundled_frame():
    tree = sample_path("synth", "r2s_4_0000")
    return load_synth_frame(tree, 0), read_tree_labels(tree / "frames" / "labels_0000.png")


def test_bundled_weights_improve_the_heuristic_mask(bundled_frame):
    capture, truth = bundled_frame
    masked = mask_capture(capture)
    stage = masked.stage("refine")
    assert stage.info["enabled"] and stage.info["added_px"] + stage.info["removed_px"] > 0
    heuristic = score_mask(masked.stage_masks["cleanup"], truth)
    refined = score_mask(masked.mask, truth)
    assert refined.iou > heuristic.iou + 0.01 and refined.thin_recall > heuristic.thin_recall - 0.05
    off = mask_capture(capture, MaskConfig().with_values({"refine.enabled": False}))
    assert np.array_equal(off.mask, off.stage_masks["cleanup"])
    unattached = mask_capture(capture, MaskConfig().with_values({"refine.max_gap_m": 0.0}))
    assert (unattached.mask >= masked.mask).all()
    assert (unattached.mask & ~masked.mask).sum() == stage.info["detached_px"]


def test_prior_mask_frames_keep_the_cleanup_mask(orchard_frame):
    capture, labels = orchard_frame
    import dataclasses

    with_prior = dataclasses.replace(capture, prior_mask=labels != 0)
    masked = mask_capture(with_prior)
    assert "skipped" in masked.stage("refine").info
    assert np.array_equal(masked.mask, masked.stage_masks["cleanup"])


def test_bad_weights_name_the_file(tmp_path, orchard_frame):
    capture, _ = orchard_frame
    bad = tmp_path / "net.pt"
    bad.write_bytes(b"not a state dict")
    with pytest.raises(DatrInputError, match=r"net.pt"):
        load_refine_net(bad)
    with pytest.raises(DatrInputError, match="not found"):
        mask_capture(capture, MaskConfig().with_values({"refine.weights": str(tmp_path / "missing.pt")}))


def test_training_learns_the_labels_of_a_frame(orchard_frame):
    capture, labels = orchard_frame
    frame = training_frame("orchard", capture, labels == 1, MaskConfig())
    _net, _, losses, scores = fit_refiner([frame], [frame], epochs=30, learning_rate=1e-2, note=lambda _: None)
    assert losses[-1] < 0.7 * losses[0]
    assert scores["refined_iou"] > 0.8
