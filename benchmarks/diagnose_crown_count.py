"""Where a cut tree's whole-tree count goes wrong: the extraction's seen count, or the crown prior.

    OMP_NUM_THREADS=1 python benchmarks/diagnose_crown_count.py --data DIR [--method zed-single] \
        [--crown-folder DIR] [--samples 32] [--out TABLE.csv]

For every tree of ``DIR`` (``datr synth`` trees) that its frame cuts, the prior (the library of
``--crown-folder``, default the shipped one) is asked twice: with the exact seen features (the
true skeleton clipped to the capture frame: ``measure_seen_noise.exact_seen``) and with those
the pipeline's extraction gives (``measure_seen_noise.extracted_seen``, no crown stage). Per
tree: the true count, the seen counts (primaries of at least the trait definition's minimum
length), the true count above the frame and below it not seen (truth less the exact seen count),
the prior's mean and sd of what it adds, and the whole-tree estimates. Printed below: the count
MAE with the exact and with the extracted features (what a perfect extraction would leave to
the prior), and the MAE of the best constant addition to the exact seen count, chosen on these
very trees (a floor that only tuning to them reaches).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def added_by_prior(library, seen, samples: int, min_length_m: float) -> np.ndarray:
    """What each of the K nearest crowns adds to the seen count."""
    return np.array([c.added_count(min_length_m=min_length_m) for c in library.nearest(seen, samples=samples)])


def tree_row(tree_dir: Path, library, method: str, samples: int) -> dict | None:
    from measure_seen_noise import exact_seen, extracted_seen

    from datr_tools.crown.tokens import SEEN_FIELDS
    from datr_tools.evaluate.harness import ground_truth_traits
    from datr_tools.traits.definitions import TraitConfig

    exact = exact_seen(tree_dir)
    extracted = extracted_seen(tree_dir, method) if exact is not None else None
    if extracted is None:
        return None
    min_length_m = TraitConfig().min_branch_length_cm / 100
    truth = int(ground_truth_traits(tree_dir)["branch_count"])
    row: dict = {"tree_id": tree_dir.name, "truth": truth}
    for name, seen in (("exact", exact), ("extracted", extracted)):
        count = int(np.sum(seen.primaries[:, SEEN_FIELDS.index("length_m")] >= min_length_m))
        added = added_by_prior(library, seen, samples, min_length_m)
        row |= {f"seen_{name}": count, f"added_{name}": added.mean(), f"added_{name}_sd": added.std()}
        row[f"estimate_{name}"] = round(count + added.mean())
    row["true_added"] = truth - row["seen_exact"]
    return row


def main() -> int:
    from datr_tools.crown.infer import CrownConfig, shipped_crown_model
    from datr_tools.crown.nearest import CrownLibrary
    from datr_tools.evaluate.harness import tree_folders

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--method", default="zed-single")
    parser.add_argument("--crown-folder", type=Path, default=None)
    parser.add_argument("--samples", type=int, default=CrownConfig.samples)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    library = CrownLibrary.load(args.crown_folder or shipped_crown_model())
    rows = [tree_row(Path(t), library, args.method, args.samples) for t in tree_folders(args.data)]
    table = pd.DataFrame([row for row in rows if row is not None])
    with pd.option_context("display.width", 220):
        print(table.round(2).to_string(index=False))
    for name in ("exact", "extracted"):
        error = table[f"estimate_{name}"] - table["truth"]
        print(
            f"{name:9s} features: count MAE {error.abs().mean():.2f} (worst {error.abs().max()}), bias {error.mean():+.2f}"
        )
    best = float(np.median(table["true_added"]))
    floor = (table["seen_exact"] + best - table["truth"]).abs().mean()
    print(f"best constant addition on these trees: {best:g} primaries, count MAE {floor:.2f} on the exact seen count")
    if args.out:
        table.to_csv(args.out, index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
