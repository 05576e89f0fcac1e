"""How a method's extraction reads the primaries its frame holds: the numbers behind
``datr_tools.crown.infer.COUNT_READINGS``.

    OMP_NUM_THREADS=1 python benchmarks/measure_seen_count.py --data DIR [--method zed-single] [--out TABLE.csv]

``DIR`` holds ``datr synth`` trees. For every tree the pipeline runs without the crown stage;
each primary the extraction found (counted or too short to count) is matched to a true primary
attached in the frame (within 6 cm in height and 45 deg in azimuth, longest found first).
Printed: the share of true counted primaries among the found ones by measured length, and the
two fields of ``CountReading``: ``missed_share`` (true counted primaries neither counted nor
among the short ones that are real, per counted primary found) and ``short_share`` (the share
of found primaries measured from ``SHORT_PRIMARY_MIN_CM`` up to the counting length that are
true counted primaries).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

MATCH_DZ_M, MATCH_AZIMUTH_RAD = 0.06, np.radians(45.0)


def primaries(traits, skeleton, cut, *, keep=None) -> list[dict]:
    """Attachment height (m), azimuth (rad, crown frame), length and counted flag of each primary."""
    rows = []
    for branch in traits.branches:
        nodes = skeleton.branch_nodes(branch.branch_id)
        if branch.order != 1 or branch.inferred or (keep is not None and not keep[nodes[0]]):
            continue
        attach = cut.to_crown @ skeleton.positions_m[skeleton.attachment_node(branch.branch_id)]
        step = cut.to_crown @ skeleton.positions_m[nodes[min(3, len(nodes) - 1)]] - attach
        rows.append(
            {
                "z": attach[2],
                "az": np.arctan2(step[1], step[0]),
                "length_cm": branch.length_cm,
                "counted": branch.counted,
            }
        )
    return rows


def match(found: list[dict], true: list[dict]) -> list[int | None]:
    """For each found primary, the index of its true one (or None), longest found first."""
    taken: set[int] = set()
    matched: list[int | None] = [None] * len(found)
    for i in sorted(range(len(found)), key=lambda i: -found[i]["length_cm"]):
        scores = [
            (
                abs(found[i]["z"] - t["z"]) / MATCH_DZ_M
                + abs(np.angle(np.exp(1j * (found[i]["az"] - t["az"])))) / MATCH_AZIMUTH_RAD,
                j,
            )
            for j, t in enumerate(true)
            if j not in taken
            and abs(found[i]["z"] - t["z"]) < MATCH_DZ_M
            and abs(np.angle(np.exp(1j * (found[i]["az"] - t["az"])))) < MATCH_AZIMUTH_RAD
        ]
        if scores:
            matched[i] = min(scores)[1]
            taken.add(matched[i])
    return matched


def tree_rows(tree_dir: Path, method: str) -> list[dict]:
    """One row per found primary and per true counted primary in the frame left unmatched."""
    from datr_tools.crown.frame import FrameCut
    from datr_tools.crown.infer import seen_features
    from datr_tools.evaluate.crown import capture_camera_of
    from datr_tools.pipeline import PipelineConfig, capture_view, measure_tree, reconstruct_tree
    from datr_tools.recon import get_method
    from datr_tools.skeleton.graph import TreeSkeleton
    from datr_tools.traits.definitions import traits_from_skeleton

    recon = dataclasses.replace(get_method(method).config_type(), infer_crown=False)
    config = PipelineConfig(method=method, recon=recon)
    result = measure_tree(reconstruct_tree(tree_dir, config), config)
    if result.extraction is None:
        return []
    extraction = result.extraction
    cut = seen_features(extraction, capture_view(result.masked))[1]
    found = primaries(extraction.traits, extraction.skeleton, cut)
    skeleton = TreeSkeleton.load(tree_dir / "skeleton.json")
    true_cut = FrameCut(capture_camera_of(tree_dir))
    true = primaries(traits_from_skeleton(skeleton), skeleton, true_cut, keep=true_cut.inside(skeleton.positions_m))
    matched = match(found, true)
    rows = [
        {
            "tree_id": tree_dir.name,
            "found": True,
            "length_cm": f["length_cm"],
            "counted": f["counted"],
            "true_counted": m is not None and true[m]["counted"],
        }
        for f, m in zip(found, matched, strict=True)
    ]
    left = set(range(len(true))) - {m for m in matched if m is not None}
    rows += [
        {"tree_id": tree_dir.name, "found": False, "length_cm": np.nan, "counted": False, "true_counted": True}
        for j in sorted(left)
        if true[j]["counted"]
    ]
    return rows


def reading(table: pd.DataFrame, short_min_cm: float) -> dict:
    """The CountReading fields a table of matched primaries gives."""
    found = table[table["found"]]
    short = found[~found["counted"] & (found["length_cm"] >= short_min_cm)]
    counted = int(found["counted"].sum())
    true_counted = int(table["true_counted"].sum())
    return {
        "counted_found": counted,
        "true_counted": true_counted,
        "short_found": len(short),
        "missed_share": (true_counted - counted - int(short["true_counted"].sum())) / max(counted, 1),
        "short_share": float(short["true_counted"].mean()) if len(short) else 0.0,
    }


def main() -> int:
    from datr_tools.crown.infer import SHORT_PRIMARY_MIN_CM
    from datr_tools.evaluate.harness import tree_folders

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--method", default="zed-single")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    table = pd.DataFrame(
        [row for tree_dir in tree_folders(args.data) for row in tree_rows(Path(tree_dir), args.method)]
    )
    found = table[table["found"]].copy()
    found["measured_cm"] = pd.cut(found["length_cm"], [0, 5, 8, 10, 12, 15, 20, 30, np.inf])
    by_length = found.groupby("measured_cm", observed=False)["true_counted"].agg(["size", "mean"])
    with pd.option_context("display.width", 200):
        print(by_length.rename(columns={"size": "found", "mean": "true_counted_share"}).round(3).to_string())
    print(f"\n{table['tree_id'].nunique()} trees, {args.method}:")
    for name, value in reading(table, SHORT_PRIMARY_MIN_CM).items():
        print(f"  {name:16s} {value:.3f}" if isinstance(value, float) else f"  {name:16s} {value}")
    if args.out:
        table.to_csv(args.out, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
