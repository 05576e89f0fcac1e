"""The real-vs-synthetic table: how the data engine's release-form frames compare with DATR's real field frames.

    python benchmarks/realism_table.py --real sample_data/field_tree --synthetic DIR/release [--limit 30] [--csv OUT.csv]

Every frame (real or synthetic, DATR's release form: ``color/`` + ``point/``) is measured by
:func:`datr_tools.evaluate.realism.measure_release_frame`. The table gives, per figure, the range
measured over the real frames kept aside for evaluation (``REAL_RANGES``, from the project's
reference notes, not measured here), the real frame(s) given, the synthetic frames' minimum /
median / maximum and the share of synthetic frames within the real range.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datr_tools.evaluate.realism import FIGURES, measure_release_frame

# Ranges over DATR's real field frames kept aside (reference/REAL_FRAMES.md); None: not reported there.
REAL_RANGES = {
    "trunk_depth_m": (1.36, 1.49),
    "pixel_mm": (1.07, 1.16),
    "depth_noise_mm": (1.9, 2.8),
    "edge_loss_px": (1.0, 3.5),
    "silhouette_minus_extent_cm": (0.3, 0.8),
    "stray_fraction": (0.004, 0.044),
    "stray_median_cm": (15.0, 45.0),
    "stray_max_cm": (15.0, 45.0),
    "visible_height_m": (1.7, 2.0),
    "top_margin_px": (0, 5),
    "base_margin_px": (200, 300),
    "trunk_diameter_cm": (2.5, 6.0),
}
DIGITS = {"stray_fraction": 3, "mask_px": 0, "top_margin_px": 0, "base_margin_px": 0, "points_per_branch_m": 0}


def measure(folders: list[Path]) -> pd.DataFrame:
    rows = []
    for folder in folders:
        try:
            rows.append(measure_release_frame(folder))
        except Exception as error:  # a frame that cannot be measured is reported, the others go on
            print(f"{folder}: {error}", file=sys.stderr)
        else:
            print(f"measured {folder}", file=sys.stderr, flush=True)
    return pd.DataFrame(rows)


def table(real: pd.DataFrame, synthetic: pd.DataFrame) -> str:
    lines = [
        "| figure | real range (frames kept aside) | real frame(s) here | synthetic min / median / max | synthetic within range |",
        "|---|---|---|---|---|",
    ]
    for name in FIGURES:
        digits = DIGITS.get(name, 2)
        fmt = lambda v, digits=digits: "–" if not np.isfinite(v) else f"{v:.{digits}f}"
        low_high = REAL_RANGES.get(name)
        values = synthetic[name].astype(float).to_numpy() if len(synthetic) else np.array([])
        within = (
            "–"
            if low_high is None or not len(values)
            else f"{np.mean((values >= low_high[0]) & (values <= low_high[1])):.0%}"
        )
        lines.append(
            f"| `{name}` | {'not reported' if low_high is None else f'{low_high[0]:g}–{low_high[1]:g}'} | "
            f"{', '.join(fmt(v) for v in real[name].astype(float))} | "
            f"{' / '.join(fmt(f(values)) for f in (np.min, np.median, np.max)) if len(values) else '–'} | {within} |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--real", nargs="+", type=Path, default=[Path("sample_data/field_tree")], help="real release-form frame folders"
    )
    parser.add_argument("--synthetic", type=Path, required=True, help="a release/ folder of datr synth --release-form")
    parser.add_argument("--limit", type=int, default=30, help="synthetic frames measured (the first by name)")
    parser.add_argument("--csv", type=Path, help="write every frame's figures here")
    args = parser.parse_args(argv)
    synthetic_folders = sorted(p for p in args.synthetic.iterdir() if p.is_dir() and not p.name.startswith("."))[
        : args.limit
    ]
    real, synthetic = measure(args.real), measure(synthetic_folders)
    if args.csv:
        pd.concat([real.assign(kind="real"), synthetic.assign(kind="synthetic")]).to_csv(args.csv, index=False)
    print(f"{len(real)} real frame(s), {len(synthetic)} synthetic frame(s)\n")
    print(table(real, synthetic))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
