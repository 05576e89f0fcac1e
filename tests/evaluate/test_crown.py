"""Scores of the whole tree beyond the frame: above-frame CD, cut trees, truth within 2 sd."""

import numpy as np
import pandas as pd

from datr_tools.evaluate.crown import above_frame_scores, whole_tree_columns, whole_tree_summary, within_2sd
from datr_tools.synth.views import CaptureConfig, capture_camera


def _camera():
    return capture_camera(CaptureConfig(resolution_scale=0.2), seed=3)


def test_points_above_the_frame_are_scored_apart():
    rng = np.random.default_rng(0)
    below = np.column_stack([rng.normal(0, 0.05, (500, 2)), rng.uniform(0.1, 1.0, 500)])
    above = np.column_stack([rng.normal(0, 0.05, (300, 2)), rng.uniform(3.0, 3.5, 300)])
    truth = np.vstack([below, above])
    scores = above_frame_scores(truth, truth, _camera())
    assert scores["cd_above_m"] == 0.0
    assert np.isclose(scores["gt_above_share"], 300 / 800) and np.isclose(scores["recon_above_share"], 300 / 800)
    shifted = above_frame_scores(np.vstack([below, above + [0, 0, 0.2]]), truth, _camera())
    assert shifted["cd_above_m"] > 0.1
    missing = above_frame_scores(below, truth, _camera())
    assert np.isnan(missing["cd_above_m"]) and missing["recon_above_share"] == 0


def test_truth_within_two_sd():
    assert within_2sd(3.0, 0.2, 3.35) == 1.0
    assert within_2sd(3.0, 0.1, 3.35) == 0.0
    assert np.isnan(within_2sd(3.0, float("nan"), 3.2))
    columns = whole_tree_columns(
        {
            "tree_height_m": 3.0,
            "tree_height_sd_m": 0.2,
            "branch_count": 20,
            "branch_count_sd": 1.0,
            "crown_inferred": "True",
        },
        {"tree_height_m": 3.1, "branch_count": 25},
    )
    assert columns["crown_inferred"] is True
    assert columns["height_within_2sd"] == 1.0 and columns["count_within_2sd"] == 0.0


def test_the_summary_reads_the_cut_trees_only():
    per_tree = pd.DataFrame(
        {
            "cut": [True, True, False],
            "tree_height_m": [3.0, 2.0, 1.5],
            "gt_tree_height_m": [3.2, 2.1, 1.9],
            "branch_count": [20, 10, 8],
            "gt_branch_count": [24, 10, 8],
            "cd_above_m": [0.1, 0.3, np.nan],
            "height_within_2sd": [1.0, 0.0, 1.0],
            "count_within_2sd": [1.0, 1.0, np.nan],
        }
    )
    summary = whole_tree_summary(per_tree, height="gt_tree_height_m", count="gt_branch_count")
    assert summary["cut_trees"] == 2
    assert np.isclose(summary["height_cut_mae_m"], 0.15) and np.isclose(summary["height_cut_max_m"], 0.2)
    assert summary["branch_cut_mae"] == 2 and summary["branch_cut_max"] == 4
    assert np.isclose(summary["cd_above_m"], 0.2) and summary["cd_above_max_m"] == 0.3
    assert np.isclose(summary["height_within_2sd"], 2 / 3) and summary["count_within_2sd"] == 1.0
