"""``datr crown-train``: train the crown prior on the data engine's trees."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    from datr_tools.cli.options import add_stage_arguments
    from datr_tools.training.crown import CrownTrainConfig

    parser = subparsers.add_parser(
        "crown-train",
        help="build the crown prior (what the frame cuts off) from generated trees",
        description=(
            "Generate --training.trees trees of the data engine (skeletons only, nothing is rendered), cut each by "
            "its capture camera's frame and spoil what the frame saw like an extraction; writes the nearest-neighbour "
            "library OUT/library.npz, with --training.steps N > 0 the diffusion prior OUT/model.pt (state dict) too, "
            "OUT/config.json and OUT/train_log.jsonl (with the command). The shipped prior is datr_tools/data/crown: "
            "its MODEL_CARD.md gives the command that made it."
        ),
    )
    add_stage_arguments(parser, "training", CrownTrainConfig, title="training")
    parser.add_argument("--out", type=Path, required=True, help="model folder")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import shlex
    import sys

    from datr_tools.cli.options import stage_values
    from datr_tools.training.crown import CrownTrainConfig, train_crown

    config = CrownTrainConfig().with_values(stage_values(args, "training", CrownTrainConfig))
    folder = train_crown(
        config,
        args.out,
        command="datr " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        progress=lambda line: print(f"datr crown-train: {line}", flush=True),
    )
    print(f"written: {folder}/library.npz{' and model.pt' if config.steps else ''} (+ config.json, train_log.jsonl)")
    return 0
