"""The two crown priors side by side on held-out generated trees, in the tokens' own terms.

    OMP_NUM_THREADS=1 python benchmarks/eval_crown_priors.py [--model DIR] [--trees 300] [--seed 7001] \
        [--samples 16] [--equal-weights]

For each of ``--trees`` data-engine trees of run seed ``--seed`` (not the training run's) that
its capture camera's frame cuts: the exact seen features (``datr_tools.training.crown``), spoiled
once like an extraction's (the training noise), go to the nearest-neighbour library and to the
diffusion model of ``--model`` (default: the shipped ``datr_tools/data/crown``), K = ``--samples``
crowns each (the library with its fitted field weights, or with ``--equal-weights`` every field
weighed alike). Per prior, against the true crown: the leader's top (the exit's height plus the leader
above it) and the whole-tree primary count (the spoiled tree's seen counted primaries, the
missed ones, the crown's counted primaries; the truth: the whole tree's count by the trait
definitions), mean absolute error, worst tree, and the share of
trees whose truth lies within 2 sd (the samples' sd x ``spread_scale`` of ``CrownConfig``, with
the measurement's own in quadrature, as ``datr_tools.crown.infer`` computes it). No meshing and
no rendering: it compares the priors, not the pipeline (``datr evaluate`` measures that).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def crown_estimates(crowns, seen_count: int, exit_z: float, min_length_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Leader-top heights and whole-tree counts of K crowns."""
    heights = np.array([exit_z + c.leader_height_m() for c in crowns])
    counts = np.array([seen_count + c.added_count(min_length_m=min_length_m) for c in crowns], dtype=float)
    return heights, counts


def main() -> int:
    from datr_tools.crown.infer import CrownConfig, seen_sd, shipped_crown_model
    from datr_tools.crown.model import load_crown_model, sample_crowns
    from datr_tools.crown.nearest import CrownLibrary
    from datr_tools.crown.tokens import SEEN_FIELDS
    from datr_tools.synth.streams import stream
    from datr_tools.training.crown import CrownTrainConfig, crown_examples, spoil

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--trees", type=int, default=300)
    parser.add_argument("--seed", type=int, default=7001)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument(
        "--equal-weights", action="store_true", help="the library's fields weighed alike (as before 2026-12-25)"
    )
    args = parser.parse_args()
    folder = args.model or shipped_crown_model()
    crown_config = CrownConfig()
    train = CrownTrainConfig(trees=args.trees, seed=args.seed, cameras_per_tree=1)
    examples = crown_examples(train)
    rng = stream("crown_noise", args.seed)
    library = CrownLibrary.load(folder)
    priors = {
        "nearest": library.with_field_weights(np.ones_like(library.field_weights)) if args.equal_weights else library
    }
    if (folder / "model.pt").exists():
        priors["diffusion"] = load_crown_model(folder)
    seen_length = SEEN_FIELDS.index("length_m")
    rows: dict[str, list] = {name: [] for name in priors}
    for example in examples:
        seen, _ = spoil(example.seen, example.crown, rng, train.noise)
        seen_count = int(np.sum(seen.primaries[:, seen_length] >= 0.1))
        true_top = example.seen.exit_m[2] + example.crown.leader_height_m()
        true_count = example.branch_count
        for name, prior in priors.items():
            clock = time.perf_counter()
            crowns = (
                prior.nearest(seen, samples=args.samples)
                if name == "nearest"
                else sample_crowns(prior, seen, samples=args.samples, seed=0)
            )
            seconds = time.perf_counter() - clock
            heights, counts = crown_estimates(crowns, seen_count, seen.exit_m[2], 0.1)
            height_sd, count_sd = seen_sd(0.0, seen_count, crown_config)
            sd_h = np.hypot(crown_config.spread_scale * heights.std(), height_sd)
            sd_c = np.hypot(crown_config.spread_scale * counts.std(), count_sd)
            rows[name].append(
                (
                    abs(heights.mean() - true_top),
                    abs(round(counts.mean()) - true_count),
                    abs(heights.mean() - true_top) <= 2 * sd_h,
                    abs(round(counts.mean()) - true_count) <= 2 * sd_c,
                    seconds,
                )
            )
    report = {"trees": args.trees, "cut_examples": len(examples), "seed": args.seed, "model": str(folder)}
    for name, values in rows.items():
        v = np.array(values, dtype=float)
        report[name] = {
            "leader_top_mae_m": round(float(v[:, 0].mean()), 4),
            "leader_top_max_m": round(float(v[:, 0].max()), 4),
            "count_mae": round(float(v[:, 1].mean()), 3),
            "count_max": int(v[:, 1].max()),
            "height_within_2sd": round(float(v[:, 2].mean()), 3),
            "count_within_2sd": round(float(v[:, 3].mean()), 3),
            "seconds_per_tree": round(float(v[:, 4].mean()), 4),
        }
    print(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
