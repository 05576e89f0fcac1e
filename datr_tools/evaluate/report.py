"""From per-tree scores to ``summary.csv`` and ``report.md`` (the paper's Tables I-III).

``per_tree`` has one row per (tree, method) — the ``gt`` method is the ground-truth cloud itself
— with the columns written by :mod:`datr_tools.evaluate.harness`. :func:`summarise` reduces it to
one row per method; :func:`write_report` lays the summary out like the paper's tables with the
published rows beside ours, and draws the bar charts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from datr_tools.evaluate import published
from datr_tools.evaluate.crown import whole_tree_summary
from datr_tools.evaluate.metrics import MetricConfig, error_statistics
from datr_tools.io.atomic import atomic_path

GT_METHOD = "gt"
GEOMETRY_COLUMNS = ("cd_l2_m", "cd_l2_sq_m2", "jsd", "fscore_1cm", "fscore_2cm", "gt_uncovered_5cm")
# (prefix in summary.csv, per-tree estimate column, per-tree truth column, unit suffix of the MAE columns)
TRAITS = (
    ("trunk", "trunk_diameter_cm", "gt_trunk_diameter_cm", "_cm"),
    ("branch", "branch_count", "gt_branch_count", ""),
    ("height", "tree_height_m", "gt_tree_height_m", "_m"),
)


def _mean_std(values: pd.Series) -> tuple[float, float]:
    values = values.dropna().to_numpy(dtype=float)
    if len(values) == 0:
        return float("nan"), float("nan")
    return float(np.mean(values)), float(np.std(values))


def summarise(per_tree: pd.DataFrame) -> pd.DataFrame:
    """One row per method: geometry means and stds, trait error statistics, time per tree.

    Trait statistics follow :func:`~datr_tools.evaluate.metrics.error_statistics` (failed
    extractions are counted in ``*_n_failed``, not in the errors); standard deviations are
    population standard deviations over trees.
    """
    rows = []
    methods = list(dict.fromkeys(per_tree["method"]))
    for method in sorted(methods, key=lambda m: (m != GT_METHOD, methods.index(m))):
        group = per_tree[per_tree["method"] == method]
        row = {"method": method, "n_trees": int(len(group)), "n_ok": int((group["status"] == "ok").sum())}
        for column in GEOMETRY_COLUMNS:
            mean, std = _mean_std(group[column]) if column in group else (float("nan"), float("nan"))
            row[column] = mean
            row[f"{column[:-2]}_std_m" if column == "cd_l2_m" else f"{column}_std"] = std
        for prefix, estimate, truth, unit in TRAITS:
            stats = error_statistics(group[estimate].astype(float), group[truth].astype(float))
            row[f"{prefix}_mae{unit}"] = stats["mae"]
            row[f"{prefix}_mae_std{unit}"] = stats["mae_std"]
            row[f"{prefix}_mae_p75{unit}"] = stats["mae_p75"]
            row[f"{prefix}_mae_max{unit}"] = stats["mae_max"]
            row[f"{prefix}_mape_pct"] = stats["mape_pct"]
            row[f"{prefix}_mape_std_pct"] = stats["mape_std_pct"]
            row[f"{prefix}_mape_p75_pct"] = stats["mape_p75_pct"]
            row[f"{prefix}_n_failed"] = stats["n_failed"]
        if method != GT_METHOD:
            row.update(whole_tree_summary(group, height="gt_tree_height_m", count="gt_branch_count"))
        row["seconds_per_tree"] = _mean_std(group["seconds_total"])[0]
        row["seconds_crown_per_tree"] = _mean_std(group["seconds_crown"])[0] if "seconds_crown" in group else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


def method_agreement(per_tree: pd.DataFrame) -> pd.DataFrame:
    """Per tree, how far the methods (``gt`` left out) disagree: the spread (largest less
    smallest estimate) of trunk diameter, branch count and height over the methods that gave one."""
    measured = per_tree[per_tree["method"] != GT_METHOD]
    rows = []
    for tree_id, group in measured.groupby("tree_id", sort=False):
        row = {"tree_id": tree_id, "methods": int(group["method"].nunique())}
        for prefix, estimate, _, unit in TRAITS:
            values = group[estimate].astype(float).dropna()
            row[f"{prefix}_spread{unit}"] = float(values.max() - values.min()) if len(values) > 1 else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def write_csv_atomic(frame: pd.DataFrame, path: str | Path) -> Path:
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)
    return Path(path)


def _cell(value, digits: int) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _label(method: str) -> str:
    return "gt (ground-truth cloud)" if method == GT_METHOD else method


def _trait_table(summary: pd.DataFrame, prefix: str, published_rows: dict, digits: int) -> str:
    u = next(unit for name, _, _, unit in TRAITS if name == prefix)
    header = [
        "method",
        f"MAE ({u[1:] or 'count'}) mean",
        "std",
        "75th",
        "worst tree",
        "MAPE % mean",
        "std",
        "75th",
        "failed / trees",
    ]
    rows = []
    for _, r in summary.iterrows():
        rows.append(
            [
                f"**{_label(r['method'])}** (ours)",
                _cell(r[f"{prefix}_mae{u}"], digits),
                _cell(r[f"{prefix}_mae_std{u}"], digits),
                _cell(r[f"{prefix}_mae_p75{u}"], digits),
                _cell(r[f"{prefix}_mae_max{u}"], digits),
                _cell(r[f"{prefix}_mape_pct"], 2),
                _cell(r[f"{prefix}_mape_std_pct"], 2),
                _cell(r[f"{prefix}_mape_p75_pct"], 2),
                f"{int(r[f'{prefix}_n_failed'])} / {int(r['n_trees'])}",
            ]
        )
    for name, p in published_rows.items():
        rows.append(
            [f"{name} *(published)*"]
            + [_cell(p[k], digits) for k in ("mae", "mae_std", "mae_p75")]
            + ["–"]
            + [_cell(p[k], 2) for k in ("mape_pct", "mape_std_pct", "mape_p75_pct")]
            + ["– / 30"]
        )
    return _table(header, rows)


def whole_tree_section(summary: pd.DataFrame) -> list[str]:
    """The whole tree beyond the frame: one row per method (the crown prior's figures)."""
    if "cut_trees" not in summary or not summary["cut_trees"].notna().any():
        return []
    rows = [
        [
            _label(str(r["method"])),
            f"{int(r['cut_trees'])}",
            _cell(r["cd_l2_m"], 4),
            _cell(r["cd_above_m"], 4),
            _cell(r["cd_above_max_m"], 4),
            _cell(r["height_cut_mae_m"], 3),
            _cell(r["height_cut_max_m"], 2),
            _cell(r["branch_cut_mae"], 2),
            _cell(r["branch_cut_max"], 0),
            _cell(r["height_within_2sd"], 2),
            _cell(r["count_within_2sd"], 2),
            _cell(r["seconds_crown_per_tree"], 2),
        ]
        for _, r in summary.iterrows()
        if r["method"] != GT_METHOD
    ]
    return [
        "## The whole tree beyond the frame",
        "",
        "CD-l2 of the whole tree (as Table I) and of the part above the frame (the scored points outside the capture "
        "view's image, reconstruction against ground truth; – without reconstructed points there); height and "
        "whole-tree primary-count errors on the trees the frame cuts; the share of trees whose truth lies within 2 sd "
        "of the estimate (`tree_height_sd_m`, `branch_count_sd`; trees without an sd left out).",
        "",
        _table(
            [
                "method",
                "cut trees",
                "CD whole (m)",
                "CD above frame (m)",
                "worst",
                "height MAE, cut (m)",
                "worst",
                "count MAE, cut",
                "worst",
                "height within 2 sd",
                "count within 2 sd",
                "crown s / tree",
            ],
            rows,
        ),
        "",
    ]


def _mask_section(per_tree: pd.DataFrame) -> list[str]:
    """Each measured tree's mask IoU beside its trunk error and its warnings, the worst tree named."""
    if "mask_iou" not in per_tree or not per_tree["mask_iou"].notna().any():
        return []
    rows = per_tree[per_tree["method"] != GT_METHOD].copy()
    rows["trunk_error_cm"] = (rows["trunk_diameter_cm"] - rows["gt_trunk_diameter_cm"]).abs()
    rows = rows.sort_values(["mask_iou", "trunk_error_cm"], ascending=[True, False])
    worst = rows.iloc[0]
    table = [
        [
            str(r.tree_id),
            _label(r.method),
            _cell(r.mask_iou, 3),
            _cell(r.mask_precision, 3),
            _cell(r.mask_recall, 3),
            _cell(r.trunk_error_cm, 2),
            str(r.warnings or r.error or "")[:120],
        ]
        for r in rows.itertuples()
    ]
    return [
        "## Masks: each tree's mask beside its trunk",
        "",
        f"Mask of the capture view against the true tree pixels (labels), worst first. The worst tree is "
        f"**{worst.tree_id}** ({_label(worst.method)}: mask IoU {worst.mask_iou:.3f}, trunk error "
        f"{_cell(worst.trunk_error_cm, 2)} cm). Mean mask IoU {rows['mask_iou'].mean():.3f}.",
        "",
        _table(["tree", "method", "mask IoU", "precision", "recall", "trunk |error| (cm)", "warnings"], table),
        "",
    ]


def _bar_charts(ours: dict, figures: Path) -> None:
    """One bar chart per headline metric, ours beside the paper's published rows."""
    from datr_tools.export.figures import metric_bar_chart

    bars = [
        ("cd_l2_m", "CD-l2 (m)", {k: v["cd_l2_m"] for k, v in published.TABLE_I.items()}),
        ("jsd", "JSD", {k: v["jsd"] for k, v in published.TABLE_I.items()}),
        ("fscore_1cm", "F-score @ 1 cm", {}),
        ("trunk_mae_cm", "trunk diameter MAE (cm)", {k: v["mae"] for k, v in published.TABLE_II.items()}),
        ("branch_mae", "branch count MAE", {k: v["mae"] for k, v in published.TABLE_III.items()}),
    ]
    for column, label, paper in bars:
        metric_bar_chart(
            {_label(m) if m != GT_METHOD else "gt": r[column] for m, r in ours.items()},
            published=paper,
            ylabel=label,
            title=label,
            path=figures / f"bar_{column}.png",
        )


def _geometry_rows(ours: dict) -> list[list[str]]:
    """Table I's rows: each method of this run, then the paper's published ones."""
    geometry_rows = []
    for method, r in ours.items():
        geometry_rows.append(
            [
                f"**{_label(method)}** (ours)",
                _cell(r["cd_l2_m"], 4),
                _cell(r["cd_l2_std_m"], 4),
                _cell(r["jsd"], 4),
                _cell(r["jsd_std"], 4),
                _cell(r["cd_l2_sq_m2"] * 1e3 if np.isfinite(r["cd_l2_sq_m2"]) else np.nan, 3),
                _cell(r["fscore_1cm"], 3),
                _cell(r["fscore_2cm"], 3),
                _cell(r["gt_uncovered_5cm"], 3),
                _cell(r["seconds_per_tree"], 1),
            ]
        )
    for name, p in published.TABLE_I.items():
        geometry_rows.append(
            [
                f"{name} *(published)*",
                _cell(p["cd_l2_m"], 4),
                _cell(p["cd_l2_std_m"], 4),
                _cell(p["jsd"], 4),
                _cell(p["jsd_std"], 4),
            ]
            + ["–"] * 5
        )
    return geometry_rows


def _report_header(n_trees: int, data_description: str, metric_config: MetricConfig) -> list[str]:
    """The report's title, what was evaluated and the metric definitions."""
    c = metric_config
    return [
        "# DATR Tools evaluation report",
        "",
        f"{n_trees} trees. {data_description}".strip(),
        "",
        "Rows marked **(ours)** were measured by this run; rows marked *(published)* are copied from "
        f"{published.PAPER} and were measured by the paper's authors with their own pipeline (AppleQSM, their "
        "point counts): compare orders of magnitude, not decimals.",
        "",
        "## Metric definitions",
        "",
        f"- Every cloud is reduced to **{c.n_points} points** (uniform random subsampling, seed {c.seed}); the reconstruction "
        f"is aligned to the ground truth by point-to-point ICP (open3d, correspondence {c.icp_max_correspondence_m} m, "
        f"`ICPConvergenceCriteria(relative_rmse={c.icp_relative_rmse:g}, max_iteration={c.icp_max_iterations})`) from where "
        "its pipeline put it (no re-centring on the ground truth).",
        "- **CD-l2 (m)** = mean_a d(a, GT) + mean_b d(b, R): the sum of the two one-sided mean nearest-neighbour distances, "
        "not halved, not squared. **CD-l2² (×10⁻³ m²)** is the same with squared distances.",
        f"- **JSD**: Jensen-Shannon divergence (base 2) of occupancy on the {c.jsd_grid_resolution}³ grid of Achlioptas et al., "
        "both clouds normalised into the unit sphere by one shared transform.",
        "- **F@1cm, F@2cm**: F-score of precision and recall at the distance; **uncovered 5 cm**: share of ground-truth "
        "points farther than 5 cm from the reconstruction.",
        "- Traits: absolute errors against the ground-truth traits of the synthetic tree (`traits.json`); MAE, population "
        "std and 75th percentile of the absolute errors, and the same of the absolute percentage errors. Trees whose "
        "extraction failed are counted in *failed*, not in the errors.",
        "- The **gt** row: geometry of a second, independent sample of the ground-truth mesh against the first (the floor of "
        "CD at this point count); traits of the ground-truth cloud through our trait extractor (the paper's R2S-Val row).",
        "",
    ]


def _agreement_section(per_tree: pd.DataFrame) -> list[str]:
    """How far the methods' estimates of each trait spread on the same tree (none for one method)."""
    agreement = method_agreement(per_tree)
    if len(agreement) and agreement["methods"].max() > 1:
        spread = [
            [
                prefix,
                _cell(agreement[f"{prefix}_spread{unit}"].mean(), 2),
                _cell(agreement[f"{prefix}_spread{unit}"].max(), 2),
            ]
            for prefix, _, _, unit in TRAITS
        ]
        return [
            "## Agreement between methods on the same tree",
            "",
            "Spread (largest less smallest estimate over the methods) per tree, mean and worst tree "
            "(`agreement.csv` has every tree).",
            "",
            _table(["trait", "mean spread", "worst tree"], spread),
            "",
        ]
    return []


def _failures_section(per_tree: pd.DataFrame) -> list[str]:
    """Every run that did not end ``ok``, with its error."""
    failures = per_tree[per_tree["status"] != "ok"]
    if len(failures):
        return [
            "## Failures",
            "",
            _table(
                ["tree", "method", "status", "error"],
                [[str(r.tree_id), r.method, r.status, str(r.error)[:160]] for r in failures.itertuples()],
            ),
            "",
        ]
    return []


def _figures_section(tree_figures: dict[str, list[Path]] | None) -> list[str]:
    """Links to the per-tree overlay figures, by method."""
    if not tree_figures:
        return []
    lines = [
        "## Per-tree views (reconstruction in red over the ground truth in grey; azimuth 0° = the capture view, and 45°)",
        "",
    ]
    for method, paths in tree_figures.items():
        lines += [f"### {method}", ""] + [f"![{Path(p).stem}]({Path(p).as_posix()})" for p in paths] + [""]
    return lines


def write_report(
    summary: pd.DataFrame,
    per_tree: pd.DataFrame,
    out: str | Path,
    *,
    metric_config: MetricConfig = MetricConfig(),
    data_description: str = "",
    tree_figures: dict[str, list[Path]] | None = None,
) -> Path:
    """Write ``out/report.md`` and its bar charts (``out/figures/bar_*.png``).

    Parameters
    ----------
    summary : DataFrame
        From :func:`summarise`.
    per_tree : DataFrame
        The per-tree rows (for the failure list).
    out : path
        The report folder.
    metric_config : MetricConfig
        The metric parameters stated in the report.
    data_description : str
        Which trees were evaluated (seeds, split, frames), in words.
    tree_figures : dict, optional
        Per method, the per-tree overlay figures to link (relative to ``out``).
    """
    out = Path(out)
    ours = {r["method"]: r for _, r in summary.iterrows()}
    _bar_charts(ours, out / "figures")
    n_trees = int(summary["n_trees"].max()) if len(summary) else 0
    lines = [
        *_report_header(n_trees, data_description, metric_config),
        "## Table I — geometric reconstruction quality (synthetic trees)",
        "",
        _table(
            [
                "method",
                "CD-l2 mean (m)",
                "std",
                "JSD mean",
                "std",
                "CD-l2² (×10⁻³ m²)",
                "F@1cm",
                "F@2cm",
                "uncovered 5 cm",
                "s / tree",
            ],
            _geometry_rows(ours),
        ),
        "",
        "![CD-l2](figures/bar_cd_l2_m.png) ![JSD](figures/bar_jsd.png) ![F-score](figures/bar_fscore_1cm.png)",
        "",
        "## Table II — trunk diameter (synthetic trees)",
        "",
        _trait_table(summary, "trunk", published.TABLE_II, 2),
        "",
        "![trunk MAE](figures/bar_trunk_mae_cm.png)",
        "",
        "## Table III — primary branch count (synthetic trees)",
        "",
        _trait_table(summary, "branch", published.TABLE_III, 2),
        "",
        "![branch MAE](figures/bar_branch_mae.png)",
        "",
    ]
    lines += _agreement_section(per_tree)
    lines += whole_tree_section(summary)
    lines += _mask_section(per_tree)
    lines += _failures_section(per_tree)
    lines += _figures_section(tree_figures)
    path = out / "report.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return path
