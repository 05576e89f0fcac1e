"""mm-recon and rgb-only behind the reconstruction interface, with the shipped checkpoints."""

import json

import numpy as np
import pytest

from datr_tools.cli import main
from datr_tools.mask.pipeline import mask_capture
from datr_tools.recon import available_methods, open_tree_captures, reconstruct
from datr_tools.recon.mmrecon.inputs import prepare_inputs
from datr_tools.recon.mmrecon.training import load_model
from datr_tools.recon.mmrecon_backend import MMReconMethodConfig, shipped_checkpoint
from datr_tools.scale import retrieve_scale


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


def test_mm_recon_keeps_the_observed_cloud_and_is_metric(synthetic):
    tree, masked = synthetic
    recon = reconstruct(tree, masked, method="mm-recon", config=MMReconMethodConfig(samples=2), debug=True)
    observed = recon.points_m[recon.debug["observed"]]
    model = load_model(shipped_checkpoint("mm-recon"))
    inputs = prepare_inputs(tree.view.rgb, masked.mask, tree.view.camera, masked.points_camera_m, model.config, depth_m=tree.view.depth_m)
    # the kept points are the voxel-downsampled observation, back in metres
    assert np.allclose(observed, inputs.anchors * recon.debug["scale"], atol=1e-5)
    assert recon.debug["scale"] == pytest.approx(inputs.depth_scale_m, rel=0.15)
    assert (~recon.debug["observed"]).sum() > 0 and len(recon.points_m) >= 8192
    # the pipeline's own scale retrieval finds the result already metric
    from datr_tools.camera import transform_points

    again = retrieve_scale(transform_points(masked.camera_to_tree, recon.points_m), reference_m=masked.points_tree_m)
    assert again.scale == pytest.approx(1.0, abs=0.1)
    assert recon.has_mesh
    spread = recon.debug["point_spread_m"]
    assert np.all(spread[recon.debug["observed"]] == 0) and spread.max() > 0
    assert set(recon.debug["traits"]) >= {"trunk_diameter_cm", "branch_count", "samples"}


def test_reconstruct_command_on_the_field_frame(sample_data, tmp_path):
    out = tmp_path / "out"
    code = main(["reconstruct", str(sample_data / "field_tree"), "--out", str(out), "--method", "mm-recon",
                 "--samples", "2", "--uncertainty-out", str(tmp_path / "unc")])
    assert code == 0
    written = list(out.glob("*/reconstruction.ply"))
    assert len(written) == 1
    record = json.loads((written[0].parent / "reconstruction.json").read_text())
    assert record["method"] == "mm-recon" and record["method_config"]["samples"] == 2
    uncertainty = json.loads((tmp_path / "unc" / "uncertainty.json").read_text())
    assert uncertainty["samples"] == 2 and "trunk_diameter_cm" in uncertainty["traits"]
    assert np.load(tmp_path / "unc" / "point_spread.npy").ndim == 1


def test_a_checkpoint_of_the_other_variant_is_refused(synthetic):
    tree, masked = synthetic
    from datr_tools.errors import DatrInputError

    with pytest.raises(DatrInputError, match="rgb-only"):
        reconstruct(tree, masked, method="mm-recon", config=MMReconMethodConfig(checkpoint=str(shipped_checkpoint("rgb-only"))))
