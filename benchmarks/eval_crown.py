"""``datr evaluate`` on saved trees with the crown stage varied: left out, or another prior.

    OMP_NUM_THREADS=1 python benchmarks/eval_crown.py --data DIR --variant VARIANT --out REPORT \
        [--methods zed-single,mm-recon] [--crown-folder DIR] [--choice medoid|median] [--samples K]

``--variant``: ``off`` (``infer_crown = False``: only what was seen, today's lower bounds),
``nearest`` or ``diffusion`` (``CrownConfig.prior``; ``--crown-folder`` instead of the shipped
``datr_tools/data/crown``). ``--choice``: which sample's crown is kept for the surface and the
branches sheet (``CrownConfig.choice``); ``--samples``: K crowns per tree (``CrownConfig.samples``). Everything else is ``datr evaluate --data DIR --no-figures`` (the
same harness, the same scores: ``datr_tools.evaluate.harness.evaluate``); the default variant
of the pipeline is what ``datr evaluate`` itself runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main() -> int:
    from datr_tools.cli.evaluate import whole_tree_summary
    from datr_tools.crown.infer import CHOICES, CrownConfig
    from datr_tools.evaluate.harness import EvaluationConfig, evaluate, tree_folders
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.recon import get_method

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--variant", choices=("off", "nearest", "diffusion"), required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--methods", default="zed-single,mm-recon")
    parser.add_argument("--crown-folder", default="")
    parser.add_argument("--choice", choices=CHOICES, default=CrownConfig.choice)
    parser.add_argument("--samples", type=int, default=CrownConfig.samples)
    args = parser.parse_args()
    methods = args.methods.split(",")
    configs = {}
    for method in methods:
        recon = get_method(method).config_type()
        if args.variant == "off":
            recon = dataclasses.replace(recon, infer_crown=False)
        crown = CrownConfig(
            prior="nearest" if args.variant == "off" else args.variant,
            checkpoint=args.crown_folder,
            choice=args.choice,
            samples=args.samples,
        )
        configs[method] = PipelineConfig(method=method, recon=recon, crown=crown)
    summary = evaluate(
        tree_folders(args.data),
        methods,
        args.out,
        config=EvaluationConfig(figures=False),
        pipeline_configs=configs,
        data_description=f"{args.data} (crown: {args.variant})",
    )
    print(whole_tree_summary(summary, digits=4))
    seconds = summary.get("seconds_per_tree")
    if seconds is not None:
        print(summary[["method", "seconds_per_tree"]].to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
