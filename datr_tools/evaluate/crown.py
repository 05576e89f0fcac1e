"""Scores of the whole tree beyond the frame: the crown prior's geometry, traits and uncertainty.

For a synthetic tree the capture camera is known (``frames/camera_0000.json``), so the ground
truth splits into what the frame holds and what lies **above the frame** (outside the image).
Per tree:

- ``cut``: the frame cuts the tree (the target's label reaches the capture view's top row);
- ``cd_above_m``: CD-l2 (as :mod:`datr_tools.evaluate.metrics` defines it) between the scored
  reconstruction's points outside the image and the ground truth's, both taken from the scored,
  ICP-aligned subsamples; NaN when either has fewer than ``MIN_ABOVE_POINTS`` points there (a
  reconstruction without a crown has none);
- ``gt_above_share`` and ``recon_above_share``: the share of each subsample outside the image;
- ``height_within_2sd``, ``count_within_2sd``: the truth lies within two standard deviations
  (``tree_height_sd_m``, ``branch_count_sd``) of the estimate (NaN without an sd).

:func:`whole_tree_summary` reduces them, over the cut trees, to the errors of height and of the
whole-tree primary count, the above-frame CD and the share of trees whose truth is within 2 sd.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from datr_tools.evaluate.metrics import chamfer_distance, error_statistics

MIN_ABOVE_POINTS = 20
# The whole tree beyond the frame, per method: what `datr evaluate` prints after each summary.
WHOLE_TREE_SUMMARY_COLUMNS = (
    "method",
    "cut_trees",
    "cd_l2_m",
    "cd_above_m",
    "height_cut_mae_m",
    "height_cut_max_m",
    "branch_cut_mae",
    "branch_cut_max",
    "height_within_2sd",
    "count_within_2sd",
)
CROWN_COLUMNS = (
    "cut",
    "cd_above_m",
    "gt_above_share",
    "recon_above_share",
    "tree_height_seen_m",
    "tree_height_sd_m",
    "branch_count_seen",
    "branch_count_sd",
    "crown_inferred",
    "height_within_2sd",
    "count_within_2sd",
)


def capture_camera_of(tree_dir: str | Path):
    """The capture view's camera (its pose in the tree's world frame) of a ``datr synth`` tree."""
    from datr_tools.io.camera import Camera

    return Camera.load(Path(tree_dir) / "frames" / "camera_0000.json")


def tree_is_cut(tree_dir: str | Path) -> bool:
    """The target tree's label reaches the capture view's top row."""
    from datr_tools.evaluate.masks import read_tree_labels

    return bool(read_tree_labels(Path(tree_dir) / "frames" / "labels_0000.png")[0].any())


def above_frame_scores(reconstruction_m: np.ndarray, ground_truth_m: np.ndarray, camera) -> dict:
    """``cd_above_m``, ``gt_above_share``, ``recon_above_share`` of scored clouds (world frame, metres)."""
    from datr_tools.crown.frame import FrameCut

    cut = FrameCut(camera)
    recon_above = reconstruction_m[~cut.inside(reconstruction_m)]
    gt_above = ground_truth_m[~cut.inside(ground_truth_m)]
    enough = len(recon_above) >= MIN_ABOVE_POINTS and len(gt_above) >= MIN_ABOVE_POINTS
    return {
        "cd_above_m": chamfer_distance(recon_above, gt_above) if enough else float("nan"),
        "gt_above_share": len(gt_above) / max(len(ground_truth_m), 1),
        "recon_above_share": len(recon_above) / max(len(reconstruction_m), 1),
    }


def within_2sd(estimate: float, sd: float, truth: float) -> float:
    """1.0 when ``truth`` lies within 2 ``sd`` of ``estimate``, 0.0 when not, NaN without an sd."""
    if not (np.isfinite(estimate) and np.isfinite(sd) and np.isfinite(truth)):
        return float("nan")
    return float(abs(estimate - truth) <= 2 * sd)


def whole_tree_columns(traits_row: dict, truth: dict) -> dict:
    """The whole-tree trait columns of one tree from its trait table row (``traits_row``: the
    tree table's columns) and its truth (``tree_height_m``, ``branch_count``)."""
    value = lambda name: float(traits_row.get(name, np.nan)) if traits_row.get(name, "") != "" else float("nan")
    inferred = str(traits_row.get("crown_inferred", "")).strip().lower() in ("true", "1", "1.0")
    return {
        "tree_height_seen_m": value("tree_height_seen_m"),
        "tree_height_sd_m": value("tree_height_sd_m"),
        "branch_count_seen": value("branch_count_seen"),
        "branch_count_sd": value("branch_count_sd"),
        "crown_inferred": inferred,
        "height_within_2sd": within_2sd(value("tree_height_m"), value("tree_height_sd_m"), truth["tree_height_m"]),
        "count_within_2sd": within_2sd(value("branch_count"), value("branch_count_sd"), truth["branch_count"]),
    }


def whole_tree_summary(group: pd.DataFrame, *, height: str, count: str) -> dict:
    """Over one method's cut trees: height and whole-tree primary count errors (MAE, worst), the
    above-frame CD (mean, worst) and the shares of trees whose truth lies within 2 sd.

    ``height`` and ``count`` name the truth columns (``gt_tree_height_m``, ``gt_branch_count``).
    """
    cut = group[group["cut"].astype(bool)] if "cut" in group else group.iloc[0:0]
    heights = error_statistics(cut["tree_height_m"].astype(float), cut[height].astype(float))
    counts = error_statistics(cut["branch_count"].astype(float), cut[count].astype(float))
    above = cut["cd_above_m"].astype(float) if "cd_above_m" in cut else pd.Series(dtype=float)
    share = lambda column: (
        float(np.nanmean(group[column].astype(float)))
        if column in group and group[column].notna().any()
        else float("nan")
    )
    return {
        "cut_trees": int(len(cut)),
        "height_cut_mae_m": heights["mae"],
        "height_cut_max_m": heights["mae_max"],
        "branch_cut_mae": counts["mae"],
        "branch_cut_max": counts["mae_max"],
        "cd_above_m": float(above.mean()) if above.notna().any() else float("nan"),
        "cd_above_max_m": float(above.max()) if above.notna().any() else float("nan"),
        "height_within_2sd": share("height_within_2sd"),
        "count_within_2sd": share("count_within_2sd"),
    }
