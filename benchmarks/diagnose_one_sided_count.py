"""Which true primaries a one-sided cloud's extraction does not count, and what became of them.

    python benchmarks/diagnose_one_sided_count.py [--azimuths 0,45,...] [--out MISSED.csv]

The five seed trees (``datr_tools/data/seeds``) meshed by the tube mesher are seen from one side
at 2 m from each azimuth (``eval_traits.single_side_cloud``) and measured without a camera. Each
counted true primary is matched to the extracted branch whose nodes lie nearest its first 60 %
(median distance); it counts as found when that branch is a counted primary within 5 cm. The
rest are sorted by what the nearest branch is: none within 5 cm (hidden), a side branch within
5 cm (hung from a neighbouring primary), a primary too short to count, or anything else. Also
printed: the share found by how far the primary's base points towards the viewer.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

FOUND_WITHIN_M = 0.05


def primary_rows(tree_name: str, skeleton, truth, azimuth_deg: float) -> list[dict]:
    """One row per counted true primary of one tree seen from ``azimuth_deg``."""
    from eval_traits import single_side_cloud

    from datr_tools.skeleton.mesh import tube_mesh
    from datr_tools.traits.extract import extract_traits

    result = extract_traits(single_side_cloud(tube_mesh(skeleton), azimuth_deg=azimuth_deg))
    to_input = np.linalg.inv(result.transform)
    found = [
        (
            branch,
            result.skeleton.positions_m[result.skeleton.branch_nodes(branch.branch_id)] @ to_input[:3, :3].T
            + to_input[:3, 3],
        )
        for branch in result.traits.branches
    ]
    viewer = np.array([np.cos(np.radians(azimuth_deg)), np.sin(np.radians(azimuth_deg))])
    rows = []
    for primary in (b for b in truth.branches if b.counted):
        nodes = skeleton.positions_m[skeleton.branch_nodes(primary.branch_id)]
        first = nodes[: max(2, int(0.6 * len(nodes)))]
        distances = [
            float(np.median(np.min(np.linalg.norm(first[:, None] - points[None], axis=2), axis=1)))
            for _, points in found
        ]
        nearest = found[int(np.argmin(distances))][0]
        heading = nodes[min(5, len(nodes) - 1), :2] - nodes[0, :2]
        rows.append(
            {
                "tree": tree_name,
                "azimuth_deg": azimuth_deg,
                "length_cm": primary.length_cm,
                "facing": float(heading @ viewer / max(np.linalg.norm(heading), 1e-9)),
                "nearest_m": min(distances),
                "nearest_order": nearest.order,
                "nearest_counted": nearest.counted,
            }
        )
    return rows


def outcome(row: pd.Series) -> str:
    """What became of a true primary (module notes)."""
    if row.nearest_m > FOUND_WITHIN_M:
        return "hidden (no branch within 5 cm)"
    if row.nearest_order == 1:
        return "found" if row.nearest_counted else "found, shorter than 10 cm"
    if row.nearest_order == 2:
        return "a side branch of another primary"
    return "a deeper branch"


def main() -> int:
    from datr_tools.synth.seeds import load_seed_skeleton, seed_paths
    from datr_tools.traits.definitions import traits_from_skeleton

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--azimuths", default="0,45,90,135,180,225,270,315")
    parser.add_argument("--out", type=Path, default=None, help="CSV of one row per true primary and azimuth")
    args = parser.parse_args()
    rows = []
    for path in seed_paths():
        skeleton = load_seed_skeleton(path)
        truth = traits_from_skeleton(skeleton)
        for azimuth in (float(a) for a in args.azimuths.split(",")):
            rows += primary_rows(path.stem, skeleton, truth, azimuth)
    table = pd.DataFrame(rows)
    table["outcome"] = table.apply(outcome, axis=1)
    clouds = table.groupby(["tree", "azimuth_deg"]).ngroups
    print(f"{len(table)} true primaries over {clouds} clouds")
    print(table.outcome.value_counts().to_string())
    missed = table[table.outcome != "found"]
    print(f"not counted: {len(missed) / clouds:.2f} per cloud; median facing {missed.facing.median():+.2f}")
    facing = pd.cut(table.facing, [-1.0, -0.5, 0.0, 0.5, 1.0], include_lowest=True)
    print((table.outcome == "found").groupby(facing, observed=True).mean().round(3).to_string())
    if args.out:
        table.to_csv(args.out, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
