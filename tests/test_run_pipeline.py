import json

import numpy as np
import pandas as pd
import pytest

from datr_tools.cli import main
from datr_tools.errors import DatrInputError
from datr_tools.export import read_trait_tables
from datr_tools.io.clouds import read_cloud
from datr_tools.pipeline import PipelineConfig, StageError, run_tree, run_trees
from datr_tools.recon.zed_planar import ZedPlanarConfig


@pytest.fixture(scope="module")
def broken_capture(tmp_path_factory):
    """A synthetic-tree folder whose capture view is not an image."""
    folder = tmp_path_factory.mktemp("captures") / "broken_tree"
    (folder / "frames").mkdir(parents=True)
    (folder / "frames" / "rgb_0000.png").write_bytes(b"not a png")
    return folder


@pytest.fixture(scope="module")
def run_output(sample_data, broken_capture, tmp_path_factory):
    """``datr run`` on the bundled real frame and a bundled synthetic tree, with a broken capture between them."""
    out = tmp_path_factory.mktemp("run")
    captures = [sample_data / "field_tree", broken_capture, sample_data / "synth" / "r2s_4_0000"]
    code = main(["run", *map(str, captures), "--out", str(out), "--no-progress", "--method", "zed-single"])
    return code, out


def test_mm_recon_is_the_default_method():
    from datr_tools.cli import build_parser
    from datr_tools.pipeline import PipelineConfig

    assert PipelineConfig().method == "mm-recon"
    from datr_tools.cli.run import pipeline_config

    assert pipeline_config(build_parser().parse_args(["run", "capture", "--out", "out"])).method == "mm-recon"


def test_run_writes_the_spreadsheet_with_a_status_per_tree(run_output):
    code, out = run_output
    assert code == 0  # some trees failed, not all
    for name in ("traits.xlsx", "traits.csv"):
        trees = read_trait_tables(out / name)["trees"].set_index("tree_id")
        assert list(trees.index) == ["field_tree", "broken_tree", "r2s_4_0000"]
        assert trees.loc["r2s_4_0000", "status"] == "ok" or trees.loc["r2s_4_0000", "status"].startswith("warn: ")
        # the real frame reaches the image's top edge: its height and branch count are lower bounds
        assert trees.loc["field_tree", "status"].startswith("warn: height_truncated")
        assert trees.loc["field_tree", "height_truncated"] in (True, "True")
        assert (
            trees.loc["broken_tree", "status"].startswith("failed: input:")
            and "rgb_0000.png" in trees.loc["broken_tree", "status"]
        )
        assert np.isnan(trees.loc["broken_tree", "trunk_diameter_cm"])
        assert trees.loc["field_tree", "scale_source"] == "metric sensor"
        # the real frame gives plausible traits (tall-spindle trees: trunk 3-8 cm)
        assert 3.0 < trees.loc["field_tree", "trunk_diameter_cm"] < 8.0
    branches = read_trait_tables(out / "traits.xlsx")["branches"]
    assert set(branches["tree_id"]) >= {"field_tree"}


def test_run_writes_each_tree_outputs(run_output):
    _, out = run_output
    tree = out / "field_tree"
    cloud = read_cloud(tree / "reconstruction.ply").points_m
    assert len(cloud) > 10_000
    assert cloud[:, 2].max() > 1.5  # tree frame: z up, the real tree is about 2 m tall
    for name in (
        "qsm/qsm.ply",
        "qsm/qsm.obj",
        "qsm/qsm.glb",
        "qsm/skeleton.json",
        "traits.json",
        "mask/mask.png",
        "summary.png",
    ):
        assert (tree / name).stat().st_size > 0, name
    info = json.loads((tree / "reconstruction.json").read_text())
    assert info["method"] == "zed-single" and info["scale_factor"] == 1.0
    assert json.loads((out / "config.json").read_text())["method"] == "zed-single"
    assert not (out / "broken_tree").exists()


def test_run_tree_keeps_the_reconstruction_when_traits_fail(tiny_synth_trees):
    config = PipelineConfig(traits=PipelineConfig().traits.with_values({"preprocess.voxel_size_mm": 5000.0}))
    result = run_tree(tiny_synth_trees[0], config)
    assert result.status.failed and result.status.stage == "traits" and result.extraction is None
    assert len(result.points_tree_m) > 100


def test_run_tree_reports_the_failing_stage(tiny_synth_trees):
    with pytest.raises(StageError) as error:
        run_tree(tiny_synth_trees[0], PipelineConfig(method="external"))
    assert error.value.stage == "recon"
    with pytest.raises(DatrInputError):
        PipelineConfig(method="zed-single", recon=ZedPlanarConfig())


def test_a_tree_masked_already_is_reconstructed_from_that_mask(tiny_synth_trees):
    from datr_tools.mask.pipeline import mask_capture, with_final_mask
    from datr_tools.pipeline import reconstruct_tree
    from datr_tools.recon.capture import open_tree_captures

    capture = open_tree_captures(tiny_synth_trees[0])[0]
    masked = mask_capture(capture.view)
    lower = masked.mask.copy()
    lower[: lower.shape[0] // 2] = False  # not what masking gives: the result must come from this one
    given = with_final_mask(masked, lower)
    result = reconstruct_tree(capture, PipelineConfig(method="zed-single"), masked=given)
    assert result.masked is given and result.seconds["mask"] < 0.01
    np.testing.assert_allclose(result.points_tree_m, given.points_tree_m)


def test_world_frame_puts_the_reconstruction_on_the_ground_truth(tiny_synth_trees):
    result = run_tree(tiny_synth_trees[0], PipelineConfig(method="zed-planar"))
    truth = read_cloud(tiny_synth_trees[0] / "tree.ply", units="m", mesh_points=20_000).points_m
    from datr_tools.evaluate.metrics import nearest_distances

    assert np.median(nearest_distances(result.points_world_m(), truth)) < 0.02


def test_rerun_updates_rows_instead_of_duplicating(tiny_synth_trees, tmp_path):
    run_trees([tiny_synth_trees[1]], tmp_path, progress=False, tables=("traits.csv",))
    run_trees([tiny_synth_trees[1]], tmp_path, progress=False, tables=("traits.csv",))
    trees = pd.read_csv(tmp_path / "traits.csv")
    assert list(trees["tree_id"]) == [tiny_synth_trees[1].name]


def test_the_crown_above_the_frame_joins_the_observation_as_it_was_measured(sample_data, tmp_path):
    from datr_tools.crown.frame import FrameCut
    from datr_tools.io.clouds import read_point_labels
    from datr_tools.pipeline import POINT_LABELS, write_reconstruction
    from datr_tools.recon.zed_single import ZedSingleConfig

    capture = sample_data / "synth" / "r2s_4_0000"  # the frame cuts its crown
    whole = run_tree(capture, PipelineConfig(method="zed-single"))
    seen = run_tree(capture, PipelineConfig(method="zed-single", recon=ZedSingleConfig(infer_crown=False)))
    labels = whole.point_labels
    observed, inferred = labels == POINT_LABELS.index("observed"), labels == POINT_LABELS.index("inferred")
    assert np.array_equal(whole.points_tree_m[observed], seen.points_tree_m)  # bit for bit
    assert inferred.sum() > 100 and observed.sum() + inferred.sum() == len(labels)
    view = whole.masked
    cut = FrameCut.from_camera_to_tree(view.camera, view.camera_to_tree)
    assert not cut.inside(whole.points_tree_m[inferred]).any()
    estimate, measured = whole.extraction.traits.summary(), seen.extraction.traits.summary()
    assert estimate["crown_inferred"] is True and measured["crown_inferred"] is False
    assert estimate["tree_height_seen_m"] == measured["tree_height_m"]
    assert estimate["branch_count_seen"] == measured["branch_count"]
    assert (
        estimate["tree_height_m"] > measured["tree_height_m"] and estimate["branch_count"] >= measured["branch_count"]
    )
    assert estimate["tree_height_sd_m"] > 0 and estimate["branch_count_sd"] > 0
    assert estimate["trunk_diameter_cm"] == measured["trunk_diameter_cm"]
    assert "tree_height_m and branch_count are inferred" in str(whole.status)
    assert any(b.inferred for b in whole.extraction.traits.branches)
    back, names = read_point_labels(write_reconstruction(whole, tmp_path, mask_outputs=False)["reconstruction"])
    assert np.array_equal(back, labels) and names == POINT_LABELS
