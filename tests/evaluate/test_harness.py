import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree

from datr_tools.cli import main
from datr_tools.evaluate.harness import EvaluationConfig, evaluate, read_per_tree
from datr_tools.evaluate.metrics import MetricConfig
from datr_tools.io.clouds import read_cloud

FAST = EvaluationConfig(metrics=MetricConfig(n_points=2048), gt_surface_points=20_000, gt_trait_points=20_000)


@pytest.fixture(scope="module")
def report(tiny_synth_trees, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    summary = evaluate(
        tiny_synth_trees, ["zed-single", "zed-planar"], out, config=FAST, data_description="two tiny trees"
    )
    return out, summary


def test_summary_has_one_row_per_method_and_the_gt_row(report):
    out, summary = report
    assert list(summary["method"]) == ["gt", "zed-single", "zed-planar"]
    on_disk = pd.read_csv(out / "summary.csv")
    for column in (
        "method",
        "cd_l2_m",
        "cd_l2_std_m",
        "jsd",
        "fscore_1cm",
        "trunk_mae_cm",
        "trunk_mae_std_cm",
        "trunk_mae_p75_cm",
        "trunk_mape_pct",
        "branch_mae",
        "branch_mae_std",
        "branch_mae_p75",
        "branch_mape_pct",
        "seconds_per_tree",
    ):
        assert column in on_disk.columns
    gt = summary.set_index("method").loc["gt"]
    # a second sample of the mesh is far closer to the mesh than any sensor reconstruction
    assert gt["cd_l2_m"] < summary.set_index("method").loc["zed-single", "cd_l2_m"]
    assert 0 <= gt["jsd"] < 0.1


def test_per_tree_rows_and_clouds_reproduce_the_reported_chamfer(report, tiny_synth_trees):
    out, _ = report
    per_tree = pd.read_csv(out / "per_tree.csv", dtype={"error": str})
    assert len(per_tree) == 2 * 3 and set(per_tree["status"]) <= {"ok", "failed"}
    assert (per_tree[per_tree["method"] == "gt"]["status"] == "ok").all()
    failed = per_tree[per_tree["status"] == "failed"]
    assert failed["error"].str.startswith("failed: ").all() and failed["trunk_diameter_cm"].isna().all()
    for row in per_tree[per_tree["method"] != "gt"].itertuples():
        recon = read_cloud(out / "clouds" / row.method / f"{row.tree_id}.ply").points_m
        gt = read_cloud(out / "clouds" / "gt" / f"{row.tree_id}.ply").points_m
        # an independent Chamfer distance: KD-trees both ways, mean of the two one-sided means
        cd = cKDTree(gt).query(recon)[0].mean() + cKDTree(recon).query(gt)[0].mean()
        assert cd == pytest.approx(row.cd_l2_m, rel=0.01)
        assert (out / "recon" / row.method / f"{row.tree_id}.ply").exists()
        assert (out / "figures" / row.method / f"{row.tree_id}.png").stat().st_size > 1000
    truth = per_tree.groupby("tree_id")["gt_branch_count"].nunique()
    assert (truth == 1).all()  # every method is scored against the same ground truth


def test_report_has_the_three_tables_and_the_published_rows(report):
    out, _ = report
    text = (out / "report.md").read_text()
    for heading in ("Table I", "Table II", "Table III"):
        assert heading in text
    assert "*(published)*" in text and "**zed-planar** (ours)" in text and "two tiny trees" in text
    assert "figures/zed-single/" in text


def test_rerun_resumes_without_recomputing(report, tiny_synth_trees):
    out, _ = report
    before = (out / "per_tree.csv").read_text()
    evaluate(tiny_synth_trees, ["zed-single", "zed-planar"], out, config=FAST)
    assert (out / "per_tree.csv").read_text() == before
    # a new method adds its rows, the old ones stay
    per_tree = read_per_tree(out / "per_tree.csv")
    per_tree[per_tree["method"] != "zed-planar"].to_csv(out / "per_tree.csv", index=False)
    evaluate(tiny_synth_trees, ["zed-single", "zed-planar"], out, config=FAST)
    assert len(read_per_tree(out / "per_tree.csv")) == 6


def test_failing_method_is_reported_not_fatal(tiny_synth_trees, tmp_path):
    summary = evaluate(tiny_synth_trees[:1], ["external"], tmp_path, config=FAST)  # no external folder
    row = pd.read_csv(tmp_path / "per_tree.csv").set_index("method").loc["external"]
    assert row["status"] == "failed" and "external" in row["error"]
    assert summary.set_index("method").loc["external", "n_ok"] == 0


def test_cli_on_a_saved_set(tiny_synth_trees, tmp_path):
    data = tiny_synth_trees[0].parent
    assert (
        main(
            [
                "evaluate",
                "--data",
                str(data),
                "--trees",
                "1",
                "--methods",
                "zed-single",
                "--out",
                str(tmp_path),
                "--points",
                "1024",
                "--no-figures",
            ]
        )
        == 0
    )
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert list(summary["method"]) == ["gt", "zed-single"] and np.isfinite(summary["cd_l2_m"]).all()
