"""Raw frames as a user's camera gives them: masks and trunks of unseen synthetic trees.

    python benchmarks/eval_raw_frames.py --synth-dir D [--synth-dir D2 ...] --out OUT [--frames 3] [--no-run]

Each ``--synth-dir`` is a ``datr synth`` folder (e.g. ``datr synth --trees 10 --seed S --frames 3
--scale 1``) whose seeds neither training nor tuning used. Two parts:

1. **Masks**: every frame masked with the default configuration (trajectory frames told where the
   capture view saw the target, as ``datr mask-eval`` does) and scored against its labels: IoU,
   precision, recall per frame; the mean and the worst; every capture view (frame 0) and its IoU;
   the frames whose mask is mostly another object (precision < 0.5); the warnings each carried.
2. **Trunks** (unless ``--no-run``): ``datr run`` on the tree folders (default method), each
   tree's trunk diameter against the truth (``traits.json``): MAE, worst, and every tree off by more
   than 1 cm with its status (which must say ``mask_uncertain``, ``target_ambiguous`` or ``failed``).

Writes ``OUT/frames.csv``, ``OUT/trees.csv`` and prints both summaries.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FLAGS = ("mask_uncertain", "target_ambiguous")


def mask_rows(synth_dirs: list[Path], frames: int | None) -> pd.DataFrame:
    """One row per frame: its scores against the labels and the mask's warnings."""
    from datr_tools.evaluate.masks import score_mask, synth_frames
    from datr_tools.mask.pipeline import MaskConfig, mask_capture
    from datr_tools.mask.sky import make_sky_estimator

    config = MaskConfig()
    estimator = make_sky_estimator(config.sky)
    rows = []
    for folder in synth_dirs:
        for frame_id, capture, truth in synth_frames(folder, frames_per_tree=frames):
            masked = mask_capture(capture, config, sky_estimator=estimator, require_tree=False)
            score = score_mask(masked.mask, truth)
            rows.append(
                {
                    "set": folder.name,
                    "frame": frame_id,
                    "capture_view": frame_id.endswith("/0000"),
                    "iou": score.iou,
                    "precision": score.precision,
                    "recall": score.recall,
                    "warnings": "; ".join(masked.confidence.warnings()),
                    "seconds": sum(stage.info.get("seconds", 0.0) for stage in masked.stages),
                }
            )
            print(f"{folder.name}/{frame_id}: IoU {score.iou:.3f}  {rows[-1]['warnings'][:80]}", flush=True)
    return pd.DataFrame(rows)


def trunk_rows(synth_dirs: list[Path], out: Path) -> pd.DataFrame:
    """``datr run`` on every tree folder; one row per tree: its trunk against the truth and its status."""
    from datr_tools.pipeline import PipelineConfig, run_trees

    rows = []
    for folder in synth_dirs:
        trees = sorted(p for p in folder.iterdir() if (p / "manifest.json").exists())
        outcomes = run_trees(trees, out / "runs" / folder.name, PipelineConfig(), progress=False)
        for tree, outcome in zip(trees, outcomes, strict=True):
            truth = json.loads((tree / "traits.json").read_text())["trunk_diameter_cm"]
            traits = (
                None
                if outcome.result is None or outcome.result.extraction is None
                else outcome.result.extraction.traits
            )
            if traits is None and "kept" in outcome.outputs:  # finished by an earlier run
                traits_file = out / "runs" / folder.name / outcome.tree_id / "traits.json"
                measured = json.loads(traits_file.read_text())["trunk_diameter_cm"]
            else:
                measured = float("nan") if traits is None else traits.trunk_diameter_cm
            status = str(outcome.status)
            rows.append(
                {
                    "set": folder.name,
                    "tree_id": outcome.tree_id,
                    "trunk_cm": measured,
                    "truth_cm": truth,
                    "error_cm": abs(measured - truth),
                    "flagged": status.startswith("failed") or any(flag in status for flag in FLAGS),
                    "status": status,
                }
            )
    return pd.DataFrame(rows)


def summarise_masks(frames: pd.DataFrame) -> None:
    capture = frames[frames["capture_view"]]
    print(
        f"\nmasks: {len(frames)} frames, IoU mean {frames['iou'].mean():.3f} (worst {frames['iou'].min():.3f}); "
        f"capture views {len(capture)}: mean {capture['iou'].mean():.3f}, worst {capture['iou'].min():.3f}, "
        f"{int((capture['iou'] < 0.75).sum())} below 0.75; "
        f"{int((frames['precision'] < 0.5).sum())} frames mostly another object (precision < 0.5); "
        f"masking {frames['seconds'].median():.2f} s per frame (median of the stages)"
    )
    for row in frames.sort_values("iou").head(5).itertuples():
        print(f"  worst: {row.set}/{row.frame} IoU {row.iou:.3f} precision {row.precision:.3f} [{row.warnings}]")


def summarise_trunks(trees: pd.DataFrame) -> None:
    measured = trees[np.isfinite(trees["error_cm"])]
    off = trees[trees["error_cm"] > 1.0]
    print(
        f"\ntrunks: {len(measured)} of {len(trees)} trees measured, MAE {measured['error_cm'].mean():.3f} cm, "
        f"worst {measured['error_cm'].max():.3f} cm; {len(off)} off by more than 1 cm, "
        f"{int((~off['flagged']).sum())} of them without mask_uncertain / target_ambiguous / failed"
    )
    for row in trees.sort_values("error_cm", ascending=False).head(5).itertuples():
        print(f"  {row.set}/{row.tree_id}: {row.trunk_cm:.2f} cm for {row.truth_cm:.2f} [{row.status}]")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--synth-dir", type=Path, action="append", required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--frames", type=int, default=None, help="frames per tree (default: all)")
    parser.add_argument("--no-run", action="store_true", help="masks only (no datr run)")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    frames = mask_rows(args.synth_dir, args.frames)
    frames.to_csv(args.out / "frames.csv", index=False)
    summarise_masks(frames)
    if not args.no_run:
        trees = trunk_rows(args.synth_dir, args.out)
        trees.to_csv(args.out / "trees.csv", index=False)
        summarise_trunks(trees)


if __name__ == "__main__":
    main()
