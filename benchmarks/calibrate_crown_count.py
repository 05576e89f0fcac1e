"""How the whole-tree primary count's sd would cover the truth with other calibration constants,
from the per-tree tables of ``datr evaluate`` runs (no pipeline is rerun).

    python benchmarks/calibrate_crown_count.py REPORT_DIR [REPORT_DIR ...] \
        [--scales 1.0,1.2,...] [--variances 0.11,0.2,...] [--made-with SCALE,VARIANCE]

Each ``REPORT_DIR`` is the ``--out`` of a ``datr evaluate`` run; ``--made-with`` gives the
``CrownConfig.spread_scale`` and ``seen_count_variance_per_branch`` it ran with (default: the
class's). Per tree, the samples' count sd is recovered from the
reported sd: ``sd^2 = (count_spread_scale x samples_sd)^2 + variance x seen``. For every pair of
a count spread factor and a seen-count variance per branch it prints, per report and method, the
share of trees whose truth lies within 2 sd, the mean sd, and the count's signed mean error on cut
trees (estimate - truth).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def samples_sd(rows: pd.DataFrame, *, scale: float, variance: float) -> np.ndarray:
    """The samples' own count sd of each row, from the sd reported with ``scale`` and ``variance``."""
    seen_variance = variance * np.maximum(rows["branch_count_seen"].astype(float), 1.0)
    spread = np.sqrt(np.maximum(rows["branch_count_sd"].astype(float) ** 2 - seen_variance, 0.0))
    return np.where(rows["crown_inferred"].astype(str).str.lower().isin(("true", "1", "1.0")), spread / scale, 0.0)


def coverage_table(
    reports: list[Path], scales: list[float], variances: list[float], *, made_with: tuple[float, float]
) -> pd.DataFrame:
    out = []
    for report in reports:
        table = pd.read_csv(report / "per_tree.csv")
        for method, rows in table.groupby("method"):
            rows = rows[rows["branch_count_sd"].notna()]
            if rows.empty:  # the ground-truth rows
                continue
            spread = samples_sd(rows, scale=made_with[0], variance=made_with[1])
            error = rows["branch_count"].astype(float) - rows["gt_branch_count"].astype(float)
            seen = np.maximum(rows["branch_count_seen"].astype(float), 1.0)
            cut = rows["cut"].astype(bool)
            for scale in scales:
                for variance in variances:
                    sd = np.hypot(scale * spread, np.sqrt(variance * seen))
                    out.append(
                        {
                            "report": report.name,
                            "method": method,
                            "trees": len(rows),
                            "count_spread_scale": scale,
                            "seen_variance": variance,
                            "within_2sd": float(np.mean(np.abs(error) <= 2 * sd)),
                            "mean_sd": float(np.mean(sd)),
                            "cut_bias": float(error[cut].mean()) if cut.any() else float("nan"),
                        }
                    )
    return pd.DataFrame(out)


def main() -> int:
    from datr_tools.crown.infer import CrownConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("reports", type=Path, nargs="+")
    parser.add_argument("--scales", default="1.0,1.2,1.4,1.6,1.8,2.0")
    parser.add_argument("--variances", default="0.11,0.2,0.3")
    parser.add_argument("--made-with", default="")
    args = parser.parse_args()
    floats = lambda text: [float(v) for v in text.split(",")]
    base = CrownConfig()
    scale, variance = (
        floats(args.made_with) if args.made_with else (base.spread_scale, base.seen_count_variance_per_branch)
    )
    table = coverage_table(args.reports, floats(args.scales), floats(args.variances), made_with=(scale, variance))
    with pd.option_context("display.width", 200, "display.max_rows", 500):
        print(table.round(3).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
