"""Held-out synthetic views scored against their ground truth: zed-single vs mm-recon vs rgb-only.

Definitions are those of :mod:`datr_tools.evaluate.metrics` (8,192 points per cloud, ICP to the
ground truth, CD-l2 = mean_a d(a,B) + mean_b d(b,A) in metres, F-score at 1 cm, share of
ground truth farther than 5 cm from the reconstruction). The views are the data engine's frozen
validation split (tree seeds 2**32 + i), disjoint from the training seeds.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from datr_tools.errors import DatrInputError
from datr_tools.evaluate.metrics import geometry_scores
from datr_tools.evaluate.report import write_csv_atomic
from datr_tools.io.atomic import atomic_path
from datr_tools.io.camera import Camera, transform_points
from datr_tools.recon.mmrecon.reconstruct import reconstruct_view
from datr_tools.skeleton.graph import TreeSkeleton
from datr_tools.training.mmrecon_views import TrainingView, synthetic_view


def validation_view(index: int, *, cache_dir: str | Path | None = None) -> TrainingView:
    """The capture view of validation tree ``index`` (0-29, the data engine's ``r2s_val_<index>``).

    With ``cache_dir`` the view is kept there (``val_<index>.npz``) and read back next time.
    """
    from datr_tools.synth.dataset import tree_seeds

    path = None if cache_dir is None else Path(cache_dir) / f"val_{index:02d}.npz"
    if path is not None and path.exists():
        with np.load(path) as data:
            return TrainingView(
                rgb=data["rgb"],
                mask=data["mask"],
                depth_m=data["depth_m"],
                camera=Camera.from_dict(json.loads(str(data["camera"]))),
                partial_points=data["partial_points"],
                gt_points=data["gt_points"],
                gt_visible=data["gt_visible"],
                skeleton=TreeSkeleton(
                    **{k: np.asarray(v) for k, v in json.loads(str(data["skeleton"])).items() if k != "units"}
                ),
            )
    view = synthetic_view(tree_seeds(index + 1, 0, split="val")[index][1], random_streams="legacy")
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as handle:
            np.savez(
                handle,
                rgb=view.rgb,
                mask=view.mask,
                depth_m=view.depth_m,
                camera=json.dumps(view.camera.to_dict()),
                partial_points=view.partial_points,
                gt_points=view.gt_points,
                gt_visible=view.gt_visible,
                skeleton=json.dumps(view.skeleton.to_dict()),
            )
    return view


def _trait_row(points_cam: np.ndarray, view: TrainingView) -> dict:
    from datr_tools.traits import extract_traits
    from datr_tools.traits.extract import CAMERA_CLOUD

    points_tree = transform_points(view.camera.pose, points_cam)
    try:
        traits = extract_traits(points_tree, config=CAMERA_CLOUD).traits
    except DatrInputError as error:  # a failed extraction is a measured failure, recorded as NaN
        return {"trunk_diameter_cm": float("nan"), "branch_count": float("nan"), "trait_error": str(error)[:120]}
    return {"trunk_diameter_cm": traits.trunk_diameter_cm, "branch_count": traits.branch_count}


def score_views(
    models: dict,
    indices,
    out_csv: str | Path,
    *,
    cache_dir: str | Path | None = None,
    samples: int = 1,
    traits: bool = True,
    progress=print,
) -> pd.DataFrame:
    """One row per (view, method) appended to ``out_csv`` as it is measured; rows already there are skipped.

    Parameters
    ----------
    models : dict of str -> MMRecon
        Methods to score besides ``zed-single`` (the partial cloud itself).
    indices : iterable of int
        Validation trees (0-29).
    """
    from datr_tools.scale import retrieve_scale
    from datr_tools.traits.definitions import traits_from_skeleton

    out_csv = Path(out_csv)
    done = pd.read_csv(out_csv) if out_csv.exists() else pd.DataFrame(columns=["view", "method"])
    finished = set(zip(done["view"].astype(int), done["method"], strict=True))
    rows = done.to_dict("records")
    for i in indices:
        todo = [m for m in ("zed-single", *models) if (i, m) not in finished]
        if not todo:
            continue
        view = validation_view(i, cache_dir=cache_dir)
        truth = traits_from_skeleton(view.skeleton)
        for name in todo:
            t0 = time.perf_counter()
            if name == "zed-single":
                points, generated = view.partial_points.astype(np.float64), 0
            else:
                result = reconstruct_view(
                    models[name], view.rgb, view.depth_m, view.mask, view.camera, view.partial_points, samples=samples
                )
                points, generated = result.points_m, int((~result.observed).sum())
                if not result.metric:  # as the pipeline does: s = H_ZED / H_rec, both upright
                    upright = view.camera.pose[:3, :3]
                    points = (
                        points * retrieve_scale(points @ upright.T, reference_m=view.partial_points @ upright.T).scale
                    )
            seconds = time.perf_counter() - t0
            row = {
                "view": i,
                "method": name,
                "points": len(points),
                "generated": generated,
                "seconds": round(seconds, 2),
                **geometry_scores(points, view.gt_points.astype(np.float64)).as_row(),
                "true_trunk_diameter_cm": truth.trunk_diameter_cm,
                "true_branch_count": truth.branch_count,
            }
            if traits:
                row.update(_trait_row(points, view))
            rows.append(row)
            write_csv_atomic(pd.DataFrame(rows), out_csv)
            progress({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()})
    return pd.DataFrame(rows)


def summarise_scores(rows: pd.DataFrame) -> pd.DataFrame:
    """Per method: mean geometry scores and trait error statistics (MAE, std, 75th percentile)."""
    from datr_tools.evaluate.metrics import error_statistics

    table = []
    for method, group in rows.groupby("method", sort=False):
        entry = {"method": method, "trees": len(group)}
        for column in ("cd_l2_m", "fscore_1cm", "gt_uncovered_5cm", "jsd", "seconds", "generated"):
            entry[column] = float(group[column].mean())
        if "trunk_diameter_cm" in group:
            for trait in ("trunk_diameter_cm", "branch_count"):
                stats = error_statistics(group[trait].to_numpy(float), group[f"true_{trait}"].to_numpy(float))
                entry.update({f"{trait}_{k}": v for k, v in stats.items()})
        table.append(entry)
    return pd.DataFrame(table)


PAPER_TARGETS = {"cd_l2_m": 0.0246, "trunk_diameter_cm_mae": 0.47, "branch_count_mae": 4.13}
SUMMARY_COLUMNS = (
    ("cd_l2_m", "CD-l2 (m)", "{:.4f}"),
    ("fscore_1cm", "F@1cm", "{:.3f}"),
    ("gt_uncovered_5cm", "GT > 5 cm", "{:.3f}"),
    ("trunk_diameter_cm_mae", "trunk MAE (cm)", "{:.2f}"),
    ("trunk_diameter_cm_mape_pct", "trunk MAPE %", "{:.1f}"),
    ("branch_count_mae", "branch MAE", "{:.2f}"),
    ("branch_count_mape_pct", "branch MAPE %", "{:.1f}"),
    ("generated", "generated pts", "{:.0f}"),
    ("seconds", "s / tree", "{:.1f}"),
)


def summary_markdown(summary: pd.DataFrame) -> str:
    """The summary as a Markdown table (with the paper's DATR row on R2S-Val for reference)."""
    header = "| method | trees | " + " | ".join(title for _, title, _ in SUMMARY_COLUMNS) + " |"
    lines = [header, "|" + "---|" * (2 + len(SUMMARY_COLUMNS))]
    for _, row in summary.iterrows():
        cells = [fmt.format(row[key]) if key in row and pd.notna(row[key]) else "-" for key, _, fmt in SUMMARY_COLUMNS]
        lines.append(f"| {row['method']} | {int(row['trees'])} | " + " | ".join(cells) + " |")
    paper = [f"{PAPER_TARGETS[key]}" if key in PAPER_TARGETS else "-" for key, _, _ in SUMMARY_COLUMNS]
    lines.append("| paper DATR (R2S-Val, 30 trees) | 30 | " + " | ".join(paper) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """``python -m datr_tools.training.mmrecon_validation``: score checkpoints on validation trees."""
    import argparse

    from datr_tools.recon.mmrecon.checkpoint import load_model

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="report folder (per_view.csv, summary.csv)")
    parser.add_argument("--trees", type=int, default=20, help="validation trees 0..N-1")
    parser.add_argument("--mm-recon", default=None, help="mm-recon checkpoint folder")
    parser.add_argument("--rgb-only", default=None, help="rgb-only checkpoint folder")
    parser.add_argument("--cache", default=None, help="folder to keep the rendered validation views in")
    parser.add_argument("--no-traits", action="store_true")
    args = parser.parse_args(argv)
    models = {
        name: load_model(path) for name, path in (("mm-recon", args.mm_recon), ("rgb-only", args.rgb_only)) if path
    }
    out = Path(args.out)
    rows = score_views(
        models,
        range(args.trees),
        out / "per_view.csv",
        cache_dir=args.cache,
        traits=not args.no_traits,
        progress=lambda row: print(row, flush=True),
    )
    summary = summarise_scores(rows)
    write_csv_atomic(summary, out / "summary.csv")
    with atomic_path(out / "summary.md") as tmp:
        tmp.write_text(summary_markdown(summary))
    print(summary_markdown(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
