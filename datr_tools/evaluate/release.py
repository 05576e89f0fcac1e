"""Trait accuracy on synthetic frames in DATR's release form (``datr evaluate --release-form``).

A ``datr synth --release-form`` folder holds, per tree, the ground truth (``DIR/<tree_id>/``)
and the capture view as DATR releases field frames (``DIR/release/<tree_id>/``: masked RGBA and
the ZED cloud in millimetres, no intrinsics, no pose). Each method runs the whole pipeline on the
release frames (:func:`datr_tools.pipeline.run_trees`, into ``REPORT/runs/<method>/``), and its
trait table is scored against the ground truth:

- ``trunk_diameter_cm``, ``tree_height_m``: absolute errors (height on every tree: a truncated
  tree's height is a lower bound, and the error says by how much), and height again on the trees
  not cut by the frame;
- ``branch_count``: absolute errors on the trees **not** cut by the frame (on a cut tree the
  count is a lower bound);
- ``height_truncated``: recall and precision against the truth (the target tree's label reaches
  the top row of the capture view);
- ``mean_branch_diameter_mm`` and ``mean_crotch_angle_deg`` against the ground truth's counted
  primaries that the camera sees (attachment inside the capture view's image): relative error
  and absolute error of the per-tree means;
- the geometry of each run's ``reconstruction.ply`` (put in the tree's world frame through the
  capture camera's pose, as ``datr evaluate`` does; :func:`release_geometry`): CD-l2 of the whole
  tree and of the part above the frame, and the whole-tree traits of the cut trees with the
  share of trees whose truth lies within 2 sd (:mod:`datr_tools.evaluate.crown`).

Every statistic comes with its worst tree; ``agreement.csv`` holds, per tree, the spread of the
methods' estimates. A run folder made by another version of the toolkit (``datr run
DIR/release/* --out RUN``) is scored the same way with :func:`score_runs`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from datr_tools.errors import DatrInputError
from datr_tools.evaluate.crown import whole_tree_summary
from datr_tools.evaluate.metrics import error_statistics
from datr_tools.evaluate.report import whole_tree_section, write_csv_atomic
from datr_tools.io.atomic import atomic_path

RELEASE = "release"
TRAIT_COLUMNS = (
    "trunk_diameter_cm",
    "branch_count",
    "tree_height_m",
    "mean_branch_diameter_mm",
    "mean_crotch_angle_deg",
)


def release_trees(data_dir: str | Path) -> list[tuple[str, Path, Path]]:
    """(tree_id, ground-truth folder, release folder) of every tree with both, sorted by id."""
    data_dir = Path(data_dir)
    release = data_dir / RELEASE
    if not release.is_dir():
        raise DatrInputError("no release/ folder: make the data with datr synth --release-form", data_dir)
    trees = [
        (p.name, data_dir / p.name, p)
        for p in sorted(release.iterdir())
        if p.is_dir() and not p.name.startswith(".") and (data_dir / p.name / "skeleton.json").exists()
    ]
    if not trees:
        raise DatrInputError("no tree has both its ground truth and its release frame", data_dir)
    return trees


def release_ground_truth(tree_dir: str | Path) -> dict:
    """The truth a release frame's traits are scored against (module docstring)."""
    import cv2

    from datr_tools.evaluate.harness import ground_truth_traits
    from datr_tools.io.camera import Camera
    from datr_tools.skeleton.graph import TreeSkeleton
    from datr_tools.synth.scene import LABELS

    tree_dir = Path(tree_dir)
    truth = ground_truth_traits(tree_dir)
    labels = cv2.imread(str(tree_dir / "frames" / "labels_0000.png"), cv2.IMREAD_UNCHANGED)
    if labels is None:
        raise DatrInputError("ground truth lacks frames/labels_0000.png", tree_dir)
    camera = Camera.load(tree_dir / "frames" / "camera_0000.json")
    skeleton = TreeSkeleton.load(tree_dir / "skeleton.json")
    uv, depth = camera.project(skeleton.positions_m)
    seen_nodes = (
        (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] < camera.width) & (uv[:, 1] >= 0) & (uv[:, 1] < camera.height)
    )
    seen = [b for b in truth["branches"] if b["counted"] and seen_nodes[skeleton.attachment_node(b["branch_id"])]]
    mean = lambda values: float(np.mean(values)) if values else float("nan")
    return {
        "trunk_diameter_cm": float(truth["trunk_diameter_cm"]),
        "branch_count": float(truth["branch_count"]),
        "tree_height_m": float(truth["tree_height_m"]),
        "height_truncated": bool((labels[0] == LABELS["target_tree"]).any()),
        "mean_branch_diameter_mm": mean([b["basal_diameter_mm"] for b in seen]),
        "mean_crotch_angle_deg": mean([b["crotch_angle_deg"] for b in seen]),
        "seen_branches": len(seen),
    }


def release_geometry(tree_dir: Path, tree_run: Path, *, config=None) -> dict:
    """Whole-tree and above-frame CD-l2 of one tree's run folder against its ground truth (NaN
    columns when the run wrote no reconstruction)."""
    from datr_tools.evaluate.crown import above_frame_scores, capture_camera_of
    from datr_tools.evaluate.harness import load_ground_truth
    from datr_tools.evaluate.metrics import MetricConfig, geometry_scores
    from datr_tools.io.camera import transform_points
    from datr_tools.io.clouds import read_cloud
    from datr_tools.io.json_files import read_json_object

    config = config or MetricConfig()
    if not (tree_run / "reconstruction.ply").exists():
        return dict.fromkeys(("cd_l2_m", "cd_above_m", "gt_above_share", "recon_above_share", "seconds_crown"), np.nan)
    record = read_json_object(tree_run / "reconstruction.json", what="reconstruction record")
    camera = capture_camera_of(tree_dir)
    tree_to_world = camera.pose @ np.linalg.inv(np.asarray(record["camera_to_tree"], dtype=np.float64))
    points = transform_points(tree_to_world, read_cloud(tree_run / "reconstruction.ply", units="m").points_m)
    gt = load_ground_truth(tree_dir, points=100_000, seed=config.seed)
    scores = geometry_scores(points, gt.surface_m, config=config)
    return {
        "cd_l2_m": scores.cd_l2_m,
        **above_frame_scores(scores.reconstruction_points, scores.ground_truth_points, camera),
        "seconds_crown": float(record.get("seconds", {}).get("crown", np.nan)),
    }


def _read_run(run_dir: Path) -> pd.DataFrame:
    from datr_tools.export.tables import read_trait_tables

    for name in ("traits.csv", "traits.xlsx"):
        if (run_dir / name).exists():
            return read_trait_tables(run_dir / name)["trees"]
    raise DatrInputError("no traits.csv or traits.xlsx in the run folder", run_dir)


def _truncated(value) -> float:
    text = str(value).strip().lower()
    return 1.0 if text in ("true", "1", "1.0") else 0.0 if text in ("false", "0", "0.0") else float("nan")


def score_runs(data_dir: str | Path, runs: dict[str, str | Path], out: str | Path) -> pd.DataFrame:
    """Score the trait tables of pipeline runs on a release-form data set; write the report.

    Parameters
    ----------
    data_dir : path
        The ``datr synth --release-form`` folder.
    runs : dict of str to path
        Method label -> run folder (with ``traits.csv`` or ``traits.xlsx``).
    out : path
        Report folder: ``per_tree.csv``, ``summary.csv``, ``agreement.csv``, ``report.md``.

    Returns
    -------
    DataFrame
        The summary, one row per method.
    """
    from datr_tools.evaluate.crown import whole_tree_columns

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    folders = {tree_id: tree_dir for tree_id, tree_dir, _ in release_trees(data_dir)}
    truths = {tree_id: release_ground_truth(tree_dir) for tree_id, tree_dir in folders.items()}
    rows = []
    for method, run_dir in runs.items():
        table = _read_run(Path(run_dir)).set_index("tree_id")
        for tree_id, truth in truths.items():
            row = {"tree_id": tree_id, "method": method, **{f"gt_{k}": v for k, v in truth.items()}}
            row["cut"] = bool(truth["height_truncated"])
            row.update(release_geometry(folders[tree_id], Path(run_dir) / tree_id))
            if tree_id in table.index:
                found = table.loc[tree_id]
                row.update(whole_tree_columns(found.to_dict(), truth))
                row["status"] = str(found.get("status", ""))
                for column in TRAIT_COLUMNS:
                    row[column] = float(found[column]) if column in found and pd.notna(found[column]) else float("nan")
                row["height_truncated"] = _truncated(found.get("height_truncated", ""))
                row["trunk_diameter_uncertainty_cm"] = float(
                    found.get("trunk_diameter_uncertainty_cm", np.nan) or np.nan
                )
            else:
                row["status"] = "missing"
            rows.append(row)
    per_tree = pd.DataFrame(rows)
    summary = summarise_release(per_tree)
    write_csv_atomic(per_tree, out / "per_tree.csv")
    write_csv_atomic(summary, out / "summary.csv")
    agreement = release_agreement(per_tree)
    write_csv_atomic(agreement, out / "agreement.csv")
    write_release_report(summary, agreement, per_tree, out)
    return summary


def summarise_release(per_tree: pd.DataFrame) -> pd.DataFrame:
    """One row per method: MAE and worst tree of each trait, truncation recall and precision."""
    rows = []
    for method, group in per_tree.groupby("method", sort=False):
        measured = group[~group["status"].astype(str).str.startswith(("failed", "missing"))]
        row = {"method": method, "n_trees": len(group), "n_measured": len(measured)}
        for column in ("trunk_diameter_cm", "tree_height_m"):
            stats = error_statistics(group[column], group[f"gt_{column}"])
            row[f"{column}_mae"], row[f"{column}_worst"] = stats["mae"], stats["mae_max"]
        uncut = group[~group["gt_height_truncated"].astype(bool)]
        stats = error_statistics(uncut["tree_height_m"], uncut["gt_tree_height_m"])
        row["tree_height_m_uncut_mae"], row["tree_height_m_uncut_worst"] = stats["mae"], stats["mae_max"]
        stats = error_statistics(uncut["branch_count"], uncut["gt_branch_count"])
        row.update(
            branch_count_uncut_trees=len(uncut),
            branch_count_uncut_mae=stats["mae"],
            branch_count_uncut_worst=stats["mae_max"],
            branch_count_uncut_bias=float(np.nanmean(uncut["branch_count"] - uncut["gt_branch_count"]))
            if len(uncut)
            else np.nan,
        )
        flagged, truth = group["height_truncated"], group["gt_height_truncated"].astype(bool)
        known = flagged.notna()
        hits = float(((flagged == 1) & truth & known).sum())
        row["truncated_recall"] = (
            hits / max(float((truth & known).sum()), 1.0) if (truth & known).any() else float("nan")
        )
        row["truncated_precision"] = (
            hits / float((flagged[known] == 1).sum()) if (flagged[known] == 1).any() else float("nan")
        )
        ratio = group["mean_branch_diameter_mm"] / group["gt_mean_branch_diameter_mm"] - 1
        row["branch_diameter_rel_error"] = float(np.nanmean(np.abs(ratio)))
        row["branch_diameter_rel_worst"] = float(np.nanmax(np.abs(ratio))) if ratio.notna().any() else float("nan")
        row["branch_diameter_rel_bias"] = float(np.nanmean(ratio))
        stats = error_statistics(group["mean_crotch_angle_deg"], group["gt_mean_crotch_angle_deg"])
        row["crotch_mae_deg"], row["crotch_worst_deg"] = stats["mae"], stats["mae_max"]
        row.update(whole_tree_summary(group, height="gt_tree_height_m", count="gt_branch_count"))
        row["cd_l2_m"] = float(group["cd_l2_m"].mean()) if group["cd_l2_m"].notna().any() else np.nan
        row["cd_l2_max_m"] = float(group["cd_l2_m"].max()) if group["cd_l2_m"].notna().any() else np.nan
        row["seconds_crown_per_tree"] = (
            float(group["seconds_crown"].mean()) if group["seconds_crown"].notna().any() else np.nan
        )
        if "trunk_diameter_uncertainty_cm" in group:
            error = np.abs(group["trunk_diameter_cm"] - group["gt_trunk_diameter_cm"])
            sigma = group["trunk_diameter_uncertainty_cm"]
            row["trunk_within_2_sigma"] = float(np.nanmean(error <= 2 * sigma)) if sigma.notna().any() else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def release_agreement(per_tree: pd.DataFrame) -> pd.DataFrame:
    """Per tree, the spread (largest less smallest) of each trait over the methods."""
    rows = []
    for tree_id, group in per_tree.groupby("tree_id", sort=False):
        row = {"tree_id": tree_id, "methods": int(group["method"].nunique())}
        for column in ("trunk_diameter_cm", "branch_count", "tree_height_m"):
            values = group[column].dropna()
            row[f"{column}_spread"] = float(values.max() - values.min()) if len(values) > 1 else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def _cell(value, digits: int) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def write_release_report(summary: pd.DataFrame, agreement: pd.DataFrame, per_tree: pd.DataFrame, out: Path) -> Path:
    """``out/report.md``: the summary table, the agreement between methods and the failures."""
    header = [
        "method",
        "measured",
        "trunk MAE (cm)",
        "worst",
        "branch MAE, uncut (trees)",
        "worst",
        "height MAE (m)",
        "worst",
        "height MAE, uncut (m)",
        "truncated recall",
        "precision",
        "branch diam. rel. error",
        "worst",
        "crotch MAE (deg)",
        "worst",
        "trunk within 2σ",
    ]
    lines = [
        "# Traits on release-form frames",
        "",
        "Each method ran the whole pipeline on DATR-release-form synthetic frames (masked RGBA + ZED cloud in mm); "
        "errors against the ground truth (module `datr_tools.evaluate.release`).",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" for _ in header) + "|",
    ]
    for r in summary.itertuples():
        lines.append(
            "| "
            + " | ".join(
                [
                    str(r.method),
                    f"{r.n_measured}/{r.n_trees}",
                    _cell(r.trunk_diameter_cm_mae, 3),
                    _cell(r.trunk_diameter_cm_worst, 2),
                    f"{_cell(r.branch_count_uncut_mae, 2)} ({r.branch_count_uncut_trees})",
                    _cell(r.branch_count_uncut_worst, 0),
                    _cell(r.tree_height_m_mae, 3),
                    _cell(r.tree_height_m_worst, 2),
                    _cell(r.tree_height_m_uncut_mae, 3),
                    _cell(r.truncated_recall, 2),
                    _cell(r.truncated_precision, 2),
                    _cell(r.branch_diameter_rel_error, 2),
                    _cell(r.branch_diameter_rel_worst, 2),
                    _cell(r.crotch_mae_deg, 1),
                    _cell(r.crotch_worst_deg, 1),
                    _cell(getattr(r, "trunk_within_2_sigma", np.nan), 2),
                ]
            )
            + " |"
        )
    lines += [""] + whole_tree_section(summary)
    if len(agreement) and agreement["methods"].max() > 1:
        lines += [
            "",
            "## Agreement between methods (spread per tree)",
            "",
            "| trait | mean spread | worst tree |",
            "|---|---|---|",
        ]
        for column in ("trunk_diameter_cm", "branch_count", "tree_height_m"):
            values = agreement[f"{column}_spread"]
            lines.append(f"| {column} | {_cell(values.mean(), 3)} | {_cell(values.max(), 3)} |")
    failed = per_tree[per_tree["status"].astype(str).str.startswith(("failed", "missing"))]
    if len(failed):
        lines += ["", "## Failures", "", "| tree | method | status |", "|---|---|---|"]
        lines += [f"| {r.tree_id} | {r.method} | {str(r.status)[:160]} |" for r in failed.itertuples()]
    path = out / "report.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path


def evaluate_release(
    data_dir: str | Path, methods: list[str], out: str | Path, *, progress: bool = True
) -> pd.DataFrame:
    """Run every method's pipeline on the release frames of ``data_dir`` (trees already in a
    method's run table are not run again) and score them (:func:`score_runs`)."""
    from datr_tools.pipeline import PipelineConfig, run_trees
    from datr_tools.recon import get_method

    out = Path(out)
    trees = release_trees(data_dir)
    runs: dict[str, str | Path] = {}
    for method in methods:
        get_method(method)
        run_dir = out / "runs" / method
        done = set()
        if (run_dir / "traits.csv").exists():
            table = _read_run(run_dir)
            done = set(table.loc[~table["status"].astype(str).str.startswith("failed"), "tree_id"].astype(str))
        todo = [release for tree_id, _, release in trees if tree_id not in done]
        if todo:
            run_trees(todo, run_dir, PipelineConfig(method=method), progress=progress)
        runs[method] = run_dir
    return score_runs(data_dir, runs, out)
