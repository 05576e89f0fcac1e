"""How well the mask's confidence follows the mask's quality, on labelled synthetic frames.

    python benchmarks/calibrate_mask_confidence.py --synth-dir D [--synth-dir D2 ...] --out FRAMES.csv

Every frame of each ``datr synth`` folder is masked with the default configuration and scored
against its labels. Per frame: IoU, precision, recall; the trunk width the mask shows in the ground
band, the truth's and the trunk's depth width (metres); the visible area (m²); the fraction of the
mask whose segmenter probability is unsure (0.2–0.8); the outer crown's mean probability (the
mask's pixels more than ``confidence.crown_offset_m`` sideways from the trunk); the mirror
agreement; the warnings. Prints
the width offsets (what ``confidence.max_trunk_width_excess_m`` / ``..._deficit_m`` are set
from), the correlations of the confidence's inputs with the IoU, and how many low-IoU frames each
mirror threshold flags.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def frame_rows(synth_dirs: list[Path]) -> pd.DataFrame:
    """One row per frame: its scores, its trunk widths and the confidence's inputs."""
    from datr_tools.evaluate.masks import score_mask, synth_frames
    from datr_tools.mask.confidence import mask_trunk_width_m
    from datr_tools.mask.pipeline import MaskConfig, mask_capture
    from datr_tools.mask.sky import make_sky_estimator

    config = MaskConfig()
    sky = make_sky_estimator(config.sky)
    rows = []
    for folder in synth_dirs:
        for frame_id, capture, truth in synth_frames(folder):
            masked = mask_capture(capture, config, sky_estimator=sky, require_tree=False)
            target = masked.target.target
            metres_per_px = target.depth_m / capture.camera.fx
            segment = masked.stage("segment")
            probability = segment.products["segment_probability"][masked.mask]
            score = score_mask(masked.mask, truth)
            rows.append(
                {
                    "frame": f"{folder.name}/{frame_id}",
                    "iou": score.iou,
                    "precision": score.precision,
                    "recall": score.recall,
                    "width_mask_m": mask_trunk_width_m(masked.mask, target, metres_per_px),
                    "width_truth_m": mask_trunk_width_m(truth, target, metres_per_px),
                    "width_depth_m": target.width_m,
                    "area_m2": masked.mask.sum() * metres_per_px**2,
                    "unsure": float(((probability > 0.2) & (probability < 0.8)).mean()),
                    "outer_crown": masked.confidence.measures.get("outer_crown_probability"),
                    "mirror": segment.info.get("mirror_agreement"),
                    "warnings": "; ".join(masked.confidence.warnings()),
                }
            )
    return pd.DataFrame(rows)


def summarise(frames: pd.DataFrame) -> None:
    """Print the width offsets, the correlations with the IoU, what all the checks flag and the
    mirror thresholds' catch."""
    widths = pd.DataFrame(
        {
            "mask_minus_truth_cm": 100 * (frames.width_mask_m - frames.width_truth_m),
            "depth_minus_truth_cm": 100 * (frames.width_depth_m - frames.width_truth_m),
        }
    )
    print(widths.describe().round(3).to_string())
    print(frames[["iou", "unsure", "outer_crown", "mirror"]].corr().round(2).to_string())
    low, high = frames.iou < 0.8, frames.iou >= 0.85
    warned = frames.warnings.fillna("") != ""
    print(
        f"all checks: {int((low & warned).sum())} of {int(low.sum())} frames with IoU < 0.8 flagged, "
        f"{int((high & warned).sum())} of {int(high.sum())} with IoU >= 0.85"
    )
    for threshold in (0.88, 0.9, 0.92):
        flagged = frames.mirror < threshold
        print(
            f"mirror < {threshold}: {flagged.sum()} of {len(frames)} frames flagged "
            f"(their IoU {frames.iou[flagged].mean():.3f}); {int((low & flagged).sum())} of {int(low.sum())} "
            "frames with IoU < 0.8 among them"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synth-dir", type=Path, action="append", required=True)
    parser.add_argument("--out", type=Path, required=True, help="CSV of the per-frame rows")
    args = parser.parse_args()
    frames = frame_rows(args.synth_dir)
    frames.to_csv(args.out, index=False)
    summarise(frames)


if __name__ == "__main__":
    main()
