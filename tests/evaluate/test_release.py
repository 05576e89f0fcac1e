"""datr evaluate --release-form and the realism figures, on tiny release-form trees."""

import numpy as np
import pandas as pd
import pytest

from datr_tools.cli import main
from datr_tools.evaluate.realism import FIGURES, measure_release_frame
from datr_tools.evaluate.release import release_ground_truth, release_trees, score_runs


@pytest.fixture(scope="module")
def release_data(tmp_path_factory):
    out = tmp_path_factory.mktemp("release")
    assert (
        main(
            [
                "synth",
                "--trees",
                "2",
                "--seed",
                "12",
                "--scale",
                "0.3",
                "--release-form",
                "--no-shadows",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    return out


def test_realism_figures_of_the_real_and_a_synthetic_frame(sample_data, release_data):
    real = measure_release_frame(sample_data / "field_tree")
    assert set(FIGURES) <= set(real) and real["frame"] == "field_tree"
    assert 1.3 < real["trunk_depth_m"] < 1.6 and real["top_margin_px"] == 0 and 0 < real["stray_fraction"] < 0.1
    assert 1.0 < real["depth_noise_mm"] < 4.0 and 0.3 < real["valid_fraction"] < 0.9
    synthetic = measure_release_frame(release_data / "release" / "r2s_12_0000")
    assert np.isfinite([synthetic[name] for name in FIGURES]).all()


def test_release_runs_are_scored_with_their_worst_tree_and_agreement(release_data, tmp_path):
    trees = release_trees(release_data)
    assert [t[0] for t in trees] == ["r2s_12_0000", "r2s_12_0001"]
    truth = release_ground_truth(trees[0][1])
    assert truth["trunk_diameter_cm"] > 0 and isinstance(truth["height_truncated"], bool)
    assert (
        main(
            [
                "evaluate",
                "--release-form",
                "--data",
                str(release_data),
                "--methods",
                "zed-single",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    per_tree = pd.read_csv(tmp_path / "per_tree.csv")
    assert len(per_tree) == 2 and set(per_tree["method"]) == {"zed-single"}
    summary = pd.read_csv(tmp_path / "summary.csv").set_index("method").loc["zed-single"]
    errors = (per_tree["trunk_diameter_cm"] - per_tree["gt_trunk_diameter_cm"]).abs()
    assert summary["trunk_diameter_cm_mae"] == pytest.approx(errors.mean()) and summary[
        "trunk_diameter_cm_worst"
    ] == pytest.approx(errors.max())
    assert "worst" in (tmp_path / "report.md").read_text()
    # another run folder scored beside it: the same trees, a second label, their spread per tree
    again = score_runs(
        release_data,
        {"zed-single": tmp_path / "runs" / "zed-single", "copy": tmp_path / "runs" / "zed-single"},
        tmp_path / "two",
    )
    assert list(again["method"]) == ["zed-single", "copy"]
    assert (pd.read_csv(tmp_path / "two" / "agreement.csv")["trunk_diameter_cm_spread"] == 0).all()
