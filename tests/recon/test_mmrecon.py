"""MM-Recon: tiny configurations (seconds), checkpoints, sampling, the RGB-only ablation."""

import json

import numpy as np
import pytest
import torch

from datr_tools.errors import DatrInputError
from datr_tools.recon.mmrecon.checkpoint import load_model
from datr_tools.recon.mmrecon.config import MMReconConfig, preset
from datr_tools.recon.mmrecon.diffusion import cosine_alpha_bar
from datr_tools.recon.mmrecon.inference import point_spread, sample_completion
from datr_tools.recon.mmrecon.inputs import assign_targets, prepare_inputs, voxel_downsample
from datr_tools.recon.mmrecon.model import MMRecon
from datr_tools.recon.mmrecon.reconstruct import mesh_from_points, reconstruct_view
from datr_tools.training.mmrecon import make_cached_view, train, training_loss
from datr_tools.training.mmrecon_views import synthetic_view


@pytest.fixture(scope="module")
def view():
    return synthetic_view(7, resolution_scale=0.25, gt_surface_points=8000)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cache = tmp_path_factory.mktemp("cache")
    train(
        preset("tiny", steps=2),
        out,
        cache_dir=cache,
        train_trees=2,
        log_every=1,
        checkpoint_every=1,
        progress=lambda _: None,
    )
    return out, cache


def test_view_has_partial_cloud_on_the_ground_truth(view):
    assert view.mask.any() and len(view.partial_points) > 500
    assert 0.2 < view.gt_visible.mean() < 0.8
    # the observed cloud lies on the ground-truth surface up to stereo noise
    from scipy.spatial import cKDTree

    distance = cKDTree(view.gt_points).query(view.partial_points)[0]
    assert np.median(distance) < 0.02


def test_canonical_frame_comes_from_the_partial_cloud_only(view):
    config = preset("tiny")
    inputs = prepare_inputs(view.rgb, view.mask, view.camera, view.partial_points, config, depth_m=view.depth_m)
    assert inputs.depth_scale_m == pytest.approx(np.median(view.partial_points[:, 2]))
    assert np.median(inputs.anchors[:, 2]) == pytest.approx(1.0, abs=0.05)
    assert inputs.rgb.shape == (config.image_height_px, config.image_width_px, 3)
    # anchors project inside the crop, on the mask
    fx, fy, cx, cy = inputs.intrinsics
    u = fx * inputs.anchors[:, 0] / inputs.anchors[:, 2] + cx
    v = fy * inputs.anchors[:, 1] / inputs.anchors[:, 2] + cy
    assert (
        (u > -1).all() and (u < config.image_width_px).all() and (v > -1).all() and (v < config.image_height_px).all()
    )


def test_targets_go_to_the_nearest_anchor_within_reach():
    config = preset("tiny")
    anchors = np.array([[0.0, 0, 1], [0.5, 0, 1]], np.float32)
    targets = np.array([[0.01, 0, 1], [0.02, 0, 1], [0.49, 0, 1], [3.0, 0, 1]], np.float32)
    assigned = assign_targets(anchors, targets, config)
    assert assigned.counts.tolist() == [2, 1]  # the far target is nobody's
    first = assigned.offsets[assigned.starts[0] : assigned.starts[1]]
    assert np.allclose(np.sort(first[:, 0]), [0.01, 0.02], atol=config.voxel_canon)


@pytest.mark.parametrize("variant", ["mm-recon", "rgb-only"])
def test_training_loss_is_finite_and_has_gradients(variant, tmp_path):
    config = preset("tiny", variant=variant)
    views = [make_cached_view(11 + i, config, resolution_scale=0.25) for i in range(2)]
    model = MMRecon(config)
    losses = training_loss(model, views, np.random.default_rng(0), cosine_alpha_bar(config.diffusion_steps))
    assert torch.isfinite(losses["total"])
    assert ("depth" in losses) == (variant == "rgb-only")
    losses["total"].backward()
    assert model.rgb_encoder.down1[0].weight.grad.abs().sum() > 0


def test_rgb_only_drops_the_depth_and_point_tokens(view):
    model = MMRecon(preset("tiny", variant="rgb-only"))
    assert not hasattr(model, "depth_encoder") and not hasattr(model, "point_encoder")
    full = MMRecon(preset("tiny"))
    assert hasattr(full, "depth_encoder") and hasattr(full, "point_encoder")
    assert sum(p.numel() for p in model.parameters()) < sum(p.numel() for p in full.parameters())
    inputs = prepare_inputs(view.rgb, view.mask, view.camera, view.partial_points, model.config, depth_m=view.depth_m)
    sample = sample_completion(model.eval(), inputs)
    assert not sample.observed.any()  # nothing observed in 3-D: every point is generated
    other = prepare_inputs(
        view.rgb, view.mask, view.camera, view.partial_points * 1.3, model.config, depth_m=view.depth_m * 0.7
    )
    assert np.allclose(sample_completion(model, other).points, sample.points)  # depth and cloud are not read


def test_sampling_keeps_the_observed_points(view):
    model = MMRecon(preset("tiny")).eval()
    inputs = prepare_inputs(view.rgb, view.mask, view.camera, view.partial_points, model.config, depth_m=view.depth_m)
    sample = sample_completion(model, inputs, seed=3)
    assert sample.points.shape[1] == 3 and sample.points.dtype == np.float32
    assert sample.observed.sum() == len(inputs.anchors)
    assert np.array_equal(sample.points[sample.observed], inputs.anchors)
    again = sample_completion(model, inputs, seed=3)
    assert np.array_equal(again.points, sample.points)  # seeded


def test_checkpoint_round_trip_with_weights_only(tiny_run):
    out, _ = tiny_run
    state = torch.load(out / "model.pt", weights_only=True)
    model = load_model(out)
    assert all(torch.equal(state[k], v) for k, v in model.state_dict().items())
    assert MMReconConfig.load(out / "config.json") == preset("tiny", steps=2)
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == [1, 2] and all(np.isfinite(r["total"]) for r in log)
    assert (out / "checkpoints" / "step_000002.pt").exists()


def test_resume_continues_from_the_saved_step(tiny_run):
    out, cache = tiny_run
    train(
        preset("tiny", steps=3), out, cache_dir=cache, train_trees=2, log_every=1, resume=True, progress=lambda _: None
    )
    steps = [json.loads(line)["step"] for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]
    with pytest.raises(DatrInputError, match="another configuration"):
        train(
            preset("tiny", steps=4, width=16), out, cache_dir=cache, train_trees=2, resume=True, progress=lambda _: None
        )


def test_reconstruction_keeps_the_partial_cloud_and_puts_generated_points_in_its_metres(view, tiny_run):
    model = load_model(tiny_run[0])
    result = reconstruct_view(
        model, view.rgb, view.depth_m, view.mask, view.camera, view.partial_points, samples=2, min_points=0
    )
    partial = view.partial_points[np.isfinite(view.partial_points).all(1) & (view.partial_points[:, 2] > 0)]
    assert result.metric and len(result.samples_m) == 2 and len(partial) > 500
    # the observed points are the measured cloud itself, leading every sample, not its voxel anchors
    assert result.observed.sum() == len(partial) and result.observed[: len(partial)].all()
    for sample in result.samples_m:
        assert np.array_equal(sample[: len(partial)], partial)
    # the generated points are the model's canonical output times the median depth: no height-ratio rescaling
    inputs = prepare_inputs(view.rgb, view.mask, view.camera, view.partial_points, model.config, depth_m=view.depth_m)
    assert result.metres_per_unit == inputs.depth_scale_m == pytest.approx(np.median(partial[:, 2]))
    canonical = sample_completion(model, inputs, seed=0)
    generated = canonical.points[~canonical.observed]
    assert len(generated) > 0 and np.allclose(result.points_m[~result.observed], inputs.depth_scale_m * generated)
    assert "metric capture" in result.scale_source
    assert np.all(result.point_spread_m[result.observed] == 0)


def test_rgb_only_reconstruction_is_not_metric_and_is_not_rescaled(view):
    model = MMRecon(preset("tiny", variant="rgb-only")).eval()
    result = reconstruct_view(model, view.rgb, view.depth_m, view.mask, view.camera, view.partial_points, min_points=0)
    assert not result.metric and not result.observed.any()
    inputs = prepare_inputs(view.rgb, view.mask, view.camera, None, model.config, depth_m=view.depth_m)
    assert (
        result.metres_per_unit
        == inputs.depth_scale_m
        == pytest.approx(np.median(view.depth_m[view.mask & (view.depth_m > 0)]))
    )
    assert np.allclose(result.points_m, inputs.depth_scale_m * sample_completion(model, inputs, seed=0).points)
    assert "scale retrieval" in result.scale_source and "pipeline" in result.scale_source


def test_point_spread_is_zero_for_identical_samples():
    points = np.random.default_rng(0).normal(size=(50, 3))
    assert np.all(point_spread([points, points.copy()]) == 0)
    assert np.all(point_spread([points, points + [0.1, 0, 0]]) > 0)


def test_mesh_from_points_wraps_a_branch():
    z = np.linspace(0, 0.5, 400)
    angle = np.random.default_rng(0).uniform(0, 2 * np.pi, 400)
    points = np.stack([0.02 * np.cos(angle), 0.02 * np.sin(angle), z], 1)
    vertices, faces = mesh_from_points(points)
    assert len(faces) > 100
    radius = np.hypot(vertices[:, 0], vertices[:, 1])
    assert 0.01 < np.median(radius) < 0.04  # a tube around the 2 cm branch


def test_mesh_from_points_skips_a_slab_the_dilation_does_not_reach():
    # found on an engine tree: a slab holding no dilated cell, only points within its search reach
    # (the ball of radius 1.5 voxels reaches 1 voxel along an axis, the search 2)
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.001, 0.0], [0.12, 0.0, 0.0]])
    vertices, faces = mesh_from_points(points, voxel_m=0.006, radius_m=0.009, slab_voxels=3)
    assert len(faces) > 0 and vertices[:, 0].min() < 0.01 and vertices[:, 0].max() > 0.11


def test_bad_inputs_name_the_problem(view):
    config = preset("tiny")
    with pytest.raises(DatrInputError, match="mask"):
        prepare_inputs(
            view.rgb, np.zeros_like(view.mask), view.camera, view.partial_points, config, depth_m=view.depth_m
        )
    with pytest.raises(DatrInputError, match="depth"):
        prepare_inputs(view.rgb, view.mask, view.camera, view.partial_points, config)
    with pytest.raises(DatrInputError, match="variant"):
        preset("tiny", variant="nerf")
    assert voxel_downsample(np.zeros((0, 3)), 0.01).shape == (0, 3)


def test_sparse_completions_are_densified_by_further_draws(view, tiny_run):
    model = load_model(tiny_run[0])
    one = reconstruct_view(model, view.rgb, view.depth_m, view.mask, view.camera, view.partial_points, min_points=0)
    dense = reconstruct_view(
        model, view.rgb, view.depth_m, view.mask, view.camera, view.partial_points, min_points=len(one.points_m) + 1
    )
    assert len(dense.points_m) > len(one.points_m)
    assert dense.observed.sum() == one.observed.sum() == len(view.partial_points)  # observed points are kept once
    assert np.array_equal(dense.points_m[: len(one.points_m)], one.points_m)  # further draws only add generated points


def test_datr_train_command_runs_and_resumes(tmp_path):
    from datr_tools.cli import main

    out, cache = tmp_path / "run", tmp_path / "cache"
    assert (
        main(["train", "--config", "tiny", "--out", str(out), "--cache", str(cache), "--steps", "1", "--trees", "1"])
        == 0
    )
    assert (
        main(
            [
                "train",
                "--config",
                "tiny",
                "--out",
                str(out),
                "--cache",
                str(cache),
                "--steps",
                "2",
                "--trees",
                "1",
                "--resume",
            ]
        )
        == 0
    )
    assert torch.load(out / "train_state.pt", weights_only=True)["step"] == 2
    assert MMReconConfig.load(out / "config.json").steps == 2
    assert main(["train", "--config", "tiny"]) == 2  # no --out: an error message, not a traceback


def test_gpu_size_configuration_builds():
    model = MMRecon(preset("base"))
    small = MMRecon(preset("small"))
    assert sum(p.numel() for p in model.parameters()) > 5 * sum(p.numel() for p in small.parameters())
