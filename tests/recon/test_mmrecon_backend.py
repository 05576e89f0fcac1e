"""mm-recon and rgb-only behind the reconstruction interface, with the shipped checkpoints."""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from datr_tools.cli import main
from datr_tools.io.camera import transform_points
from datr_tools.io.clouds import read_cloud
from datr_tools.mask.pipeline import mask_capture
from datr_tools.pipeline import PipelineConfig, _scale_to_zed, reconstruct_tree, trait_spread
from datr_tools.recon import available_methods, open_tree_captures, reconstruct
from datr_tools.recon.mmrecon.checkpoint import load_model
from datr_tools.recon.mmrecon.inference import sample_completion
from datr_tools.recon.mmrecon.inputs import prepare_inputs
from datr_tools.recon.mmrecon_backend import MMReconMethodConfig, shipped_checkpoint


@pytest.fixture(scope="module")
def synthetic(sample_data):
    tree = open_tree_captures(sample_data / "synth" / "r2s_4_0000")[0]
    return tree, mask_capture(tree.view)


def test_both_learned_methods_are_registered():
    methods = available_methods()
    assert {"mm-recon", "rgb-only"} <= set(methods)
    assert methods["mm-recon"].config_type is MMReconMethodConfig


@pytest.mark.parametrize("method", ["mm-recon", "rgb-only"])
def test_shipped_checkpoints_load_with_weights_only(method):
    model = load_model(shipped_checkpoint(method))
    assert model.config.variant == method
    size_mb = (shipped_checkpoint(method) / "model.pt").stat().st_size / 1e6
    assert size_mb < 25


def _kept_within_1mm(inputs_m: np.ndarray, output_m: np.ndarray) -> float:
    """Share of the input points that have an output point within 1 mm."""
    return float(np.mean(cKDTree(output_m).query(inputs_m)[0] <= 1e-3))


def test_mm_recon_keeps_the_masked_cloud_as_measured_and_is_metric(synthetic):
    tree, masked = synthetic
    recon = reconstruct(tree, masked, method="mm-recon", config=MMReconMethodConfig(samples=2), debug=True)
    assert recon.metric
    observed, partial = recon.debug["observed"], masked.points_camera_m
    assert _kept_within_1mm(partial, recon.points_m) == 1.0
    assert observed.sum() == len(partial) and np.array_equal(recon.points_m[observed], partial)  # bit for bit
    assert (~observed).sum() > 0 and len(recon.points_m) > len(partial)
    # generated points: sample 0's first draw, canonical offsets times the median depth, nothing retrieved
    model = load_model(shipped_checkpoint("mm-recon"))
    inputs = prepare_inputs(
        tree.view.rgb, masked.mask, tree.view.camera, partial, model.config, depth_m=tree.view.depth_m
    )
    assert recon.debug["metres_per_unit"] == inputs.depth_scale_m
    first = sample_completion(model, inputs, seed=0)
    first = inputs.depth_scale_m * first.points[~first.observed]
    assert np.allclose(recon.points_m[~observed][: len(first)], first)
    for sample in recon.samples_m:
        assert np.array_equal(sample[: len(partial)], partial)
    assert recon.has_mesh
    spread = recon.point_spread_m
    assert np.all(spread[observed] == 0) and spread.max() > 0
    assert set(trait_spread([transform_points(masked.camera_to_tree, s) for s in recon.samples_m])) >= {
        "trunk_diameter_cm",
        "branch_count",
        "samples",
    }


def test_the_pipeline_keeps_mm_recon_metres_and_says_so(synthetic):
    tree, _ = synthetic
    result = reconstruct_tree(tree, PipelineConfig(method="mm-recon"))
    assert (
        not result.status.failed  # the story tree's mask warns of a neighbour's branches (mask_uncertain)
        and result.scale_factor == 1.0
        and result.scale_source.startswith("metric capture (mm-recon")
    )
    assert np.array_equal(result.points_tree_m, transform_points(result.camera_to_tree, result.reconstruction.points_m))
    assert _kept_within_1mm(result.masked.points_tree_m, result.points_tree_m) == 1.0


def test_rgb_only_is_scaled_once_by_the_pipeline(synthetic):
    tree, _ = synthetic
    result = reconstruct_tree(tree, PipelineConfig(method="rgb-only"))
    recon = result.reconstruction
    assert not recon.metric and not result.status.failed
    unscaled = transform_points(result.camera_to_tree, recon.points_m)
    scale, source = _scale_to_zed(unscaled, result.masked)
    assert result.scale_factor == scale and result.scale_source == source and "H_rec" in source
    assert abs(scale - 1) > 1e-3  # (1.025 here) so that applying it twice or never misses the 1e-9 m tolerance below
    assert np.allclose(result.points_tree_m, scale * unscaled, rtol=0, atol=1e-9)
    assert np.allclose(
        result.mesh_tree_m[0], scale * transform_points(result.camera_to_tree, recon.mesh_vertices_m), rtol=0, atol=1e-9
    )
    # and the method itself did not rescale: its points are the model's canonical output times the mask's median depth
    model = load_model(shipped_checkpoint("rgb-only"))
    inputs = prepare_inputs(
        tree.view.rgb, result.masked.mask, tree.view.camera, None, model.config, depth_m=tree.view.depth_m
    )
    first = sample_completion(model, inputs, seed=0).points
    assert np.allclose(recon.points_m[: len(first)], inputs.depth_scale_m * first)


def test_reconstruct_command_on_the_field_frame(sample_data, tmp_path):
    out = tmp_path / "out"
    code = main(
        [
            "reconstruct",
            str(sample_data / "field_tree"),
            "--out",
            str(out),
            "--method",
            "mm-recon",
            "--samples",
            "2",
            "--uncertainty-out",
            str(tmp_path / "unc"),
        ]
    )
    assert code == 0
    written = list(out.glob("*/reconstruction.ply"))
    assert len(written) == 1
    record = json.loads((written[0].parent / "reconstruction.json").read_text())
    assert record["method"] == "mm-recon" and record["method_config"]["samples"] == 2
    assert (
        record["metric_as_reconstructed"]
        and record["scale_factor"] == 1.0
        and "observed points kept as measured" in record["scale_source"]
    )
    # the real frame's masked cloud is in the written reconstruction as measured, with generated points added
    masked = mask_capture(open_tree_captures(sample_data / "field_tree")[0].view)
    cloud = read_cloud(written[0], units="m").points_m
    assert _kept_within_1mm(masked.points_tree_m, cloud) == 1.0
    assert len(cloud) > len(masked.points_tree_m) and record["points"] == len(cloud)
    uncertainty = json.loads((tmp_path / "unc" / "uncertainty.json").read_text())
    assert uncertainty["samples"] == 2 and "trunk_diameter_cm" in uncertainty["traits"]
    assert np.load(tmp_path / "unc" / "point_spread.npy").ndim == 1


def test_a_checkpoint_of_the_other_variant_is_refused(synthetic):
    tree, masked = synthetic
    from datr_tools.errors import DatrInputError

    with pytest.raises(DatrInputError, match="rgb-only"):
        reconstruct(
            tree, masked, method="mm-recon", config=MMReconMethodConfig(checkpoint=str(shipped_checkpoint("rgb-only")))
        )


def test_a_completed_tree_is_measured_and_its_crown_counted_from_the_camera_s_points(synthetic):
    """The trunk and the base of the whole-tree count come from the observed points alone (what the
    crown prior's missed primaries are missing from); the count seen stays MM-Recon's own."""
    from datr_tools.pipeline import capture_view, measure_tree
    from datr_tools.traits.definitions import branch_traits
    from datr_tools.traits.extract import extract_traits

    tree, _ = synthetic
    config = PipelineConfig(method="mm-recon")
    reconstructed = reconstruct_tree(tree, config)
    observed = reconstructed.point_labels == 0
    assert 0 < observed.sum() < len(observed)
    camera = extract_traits(
        reconstructed.points_tree_m[observed], config=config.traits, view=capture_view(reconstructed.masked)
    )
    result = measure_tree(reconstructed, config)
    found, crown = result.extraction, result.crown
    assert found.traits.trunk_diameter_cm == pytest.approx(camera.traits.trunk_diameter_cm, abs=1e-9)
    # the strays behind the tree are judged with the generated points present, so the camera's
    # points left differ by a few per cent from those of the camera's points alone
    assert found.measured_branch_count is not None
    assert abs(found.measured_branch_count - camera.traits.branch_count) <= 1
    assert crown is not None  # the story tree is cut by the frame
    for sample in crown.samples:
        inferred = sum(branch_traits(sample.joined.skeleton, b).counted for b in sample.joined.inferred_branch_ids)
        assert sample.branch_count == found.measured_branch_count + sample.missed_primaries + inferred
