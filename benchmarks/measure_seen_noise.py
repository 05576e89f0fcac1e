"""How far an extraction's seen features lie from the exact ones: the numbers behind
``datr_tools.training.crown.SeenNoiseConfig`` (what the crown library's seen trees are spoiled with).

    OMP_NUM_THREADS=1 python benchmarks/measure_seen_noise.py --data DIR [--method zed-single] [--out TABLE.csv]

``DIR`` holds ``datr synth`` trees. For every tree its frame cuts, the pipeline runs without the
crown stage and the prior's condition is read from its extraction
(``datr_tools.crown.infer.seen_features``); the exact condition is ``seen_tree`` of the true
skeleton (``skeleton.json``) clipped to the capture frame. Printed: one row per tree and the
SeenNoiseConfig fields they give (log means and sds of the ratios, the exit height's sd, the
direction's rms angle, the share of seen primaries found, the camera's rms offset).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def exact_seen(tree_dir: Path):
    """The exact seen features of a synth tree, or None when its frame holds it whole."""
    from datr_tools.crown.frame import FrameCut, clip_to_frame
    from datr_tools.crown.tokens import seen_tree
    from datr_tools.evaluate.crown import capture_camera_of
    from datr_tools.evaluate.harness import ground_truth_traits
    from datr_tools.skeleton.graph import TreeSkeleton

    skeleton = TreeSkeleton.load(tree_dir / "skeleton.json")
    cut = FrameCut(capture_camera_of(tree_dir))
    if cut.inside(skeleton.positions_m).all():
        return None
    trunk_m = ground_truth_traits(tree_dir)["trunk_diameter_cm"] / 100
    return seen_tree(clip_to_frame(skeleton, cut), cut, trunk_diameter_m=trunk_m)


def extracted_seen(tree_dir: Path, method: str):
    """The seen features the crown stage reads from the pipeline's extraction of a tree."""
    from datr_tools.crown.infer import seen_features
    from datr_tools.pipeline import PipelineConfig, capture_view, measure_tree, reconstruct_tree
    from datr_tools.recon import get_method

    recon = dataclasses.replace(get_method(method).config_type(), infer_crown=False)
    config = PipelineConfig(method=method, recon=recon)
    result = measure_tree(reconstruct_tree(tree_dir, config), config)
    if result.extraction is None:
        return None
    return seen_features(result.extraction, capture_view(result.masked))[0]


def compare(tree_id: str, seen, exact) -> dict:
    cos = float(np.clip(seen.direction @ exact.direction, -1.0, 1.0))
    return {
        "tree_id": tree_id,
        "exit_dz_m": float(seen.exit_m[2] - exact.exit_m[2]),
        "direction_deg": float(np.degrees(np.arccos(cos))),
        "exit_diameter_log": float(np.log(seen.exit_diameter_m / exact.exit_diameter_m)),
        "taper_log": float(np.log(seen.taper_per_m / exact.taper_per_m))
        if seen.taper_per_m * exact.taper_per_m > 0
        else np.nan,
        "trunk_log": float(np.log(seen.trunk_diameter_m / exact.trunk_diameter_m)),
        "camera_offset_m": float(np.linalg.norm(seen.camera_m - exact.camera_m)),
        "primaries": len(seen.primaries),
        "primaries_exact": len(exact.primaries),
    }


def noise_fields(table: pd.DataFrame) -> dict:
    """The SeenNoiseConfig fields the per-tree table gives."""
    return {
        "exit_height_sd_m": table["exit_dz_m"].std(),
        "direction_rms_deg": float(np.sqrt(np.mean(table["direction_deg"] ** 2))),
        "exit_diameter_log_mean": table["exit_diameter_log"].mean(),
        "exit_diameter_log_sd": table["exit_diameter_log"].std(),
        "taper_log_mean": table["taper_log"].mean(),
        "taper_log_sd": table["taper_log"].std(),
        "trunk_log_sd": table["trunk_log"].std(),
        "camera_rms_m": float(np.sqrt(np.mean(table["camera_offset_m"] ** 2))),
        "found_share": table["primaries"].sum() / max(table["primaries_exact"].sum(), 1),
    }


def main() -> int:
    from datr_tools.evaluate.harness import tree_folders

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--method", default="zed-single")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    for tree_dir in tree_folders(args.data):
        exact = exact_seen(Path(tree_dir))
        seen = extracted_seen(Path(tree_dir), args.method) if exact is not None else None
        if seen is not None:
            rows.append(compare(Path(tree_dir).name, seen, exact))
    table = pd.DataFrame(rows)
    with pd.option_context("display.width", 200):
        print(table.round(4).to_string(index=False))
    print(f"\n{len(table)} cut trees, {args.method}:")
    for name, value in noise_fields(table).items():
        print(f"  {name:24s} {value:.4f}")
    if args.out:
        table.to_csv(args.out, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
