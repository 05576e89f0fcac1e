"""``datr train``: train MM-Recon (or its RGB-only ablation) on Real2Sim views from the data engine."""

from __future__ import annotations

from datr_tools.cli.options import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train the MM-Recon single-view reconstruction model on synthetic Real2Sim trees",
        description=(
            "Train MM-Recon from scratch on views of Real2Sim trees made by the data engine (cached as .npz "
            "under --cache). OUT gets model.pt (plain state dict), config.json, train_state.pt (for --resume), "
            "train_log.jsonl and checkpoints/. 'small' trains on 2 CPU cores in <= 90 min; 'base' is the "
            "GPU-size configuration (--device cuda)."
        ),
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--config", default="small", help="configuration: tiny, small, base, or a config.json")
    parser.add_argument(
        "--variant",
        choices=("mm-recon", "rgb-only"),
        default="mm-recon",
        help="rgb-only: the ablation without depth and point tokens",
    )
    parser.add_argument("--out", help="run folder (the checkpoint); required unless --build-cache")
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    parser.add_argument("--steps", type=int, default=None, help="training steps (default: the configuration's)")
    parser.add_argument("--trees", type=int, default=1000, help="distinct training trees")
    parser.add_argument(
        "--cache", default=None, help="folder of cached training views (default OUT/cache; may be shared by runs)"
    )
    parser.add_argument("--resume", action="store_true", help="continue the run in OUT from its last checkpoint")
    parser.add_argument(
        "--time-limit-min", type=float, default=None, help="stop (with a checkpoint) after this many minutes"
    )
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument(
        "--make-view-every",
        type=int,
        default=2,
        help="steps between views the run makes itself (raise it when --build-cache processes fill --cache)",
    )
    parser.add_argument(
        "--build-cache",
        action="store_true",
        help="only make the training views of --trees trees into --cache (from the last tree down), then exit",
    )
    parser.add_argument("--checkpoint-every", type=int, default=200, help="steps between checkpoints")
    parser.add_argument("--seed", type=int, default=0, help="seed of the initialisation and of the batches")
    parser.set_defaults(handler=run)


def run(args) -> int:
    from dataclasses import replace
    from pathlib import Path

    import torch

    from datr_tools.errors import DatrInputError
    from datr_tools.recon.mmrecon.config import MMReconConfig, preset
    from datr_tools.training.mmrecon import build_cache, train

    if args.threads:
        torch.set_num_threads(args.threads)
    if args.config.endswith(".json"):
        config = replace(MMReconConfig.load(args.config), variant=args.variant)
    else:
        config = preset(args.config, variant=args.variant)
    if args.steps is not None:
        config = replace(config, steps=args.steps)
    if args.device.startswith("cuda"):
        config = replace(config, bf16=False)  # fp32 on GPUs unless a config says otherwise
    if args.build_cache:
        if not args.cache:
            raise DatrInputError("--build-cache needs --cache")
        # from the last tree down, so that the training run (which reads what exists) gets variety early
        build_cache(
            args.cache,
            range(args.trees - 1, -1, -1),
            config,
            progress=lambda index: print(f"view {index} cached", flush=True),
        )
        return 0
    if not args.out:
        raise DatrInputError("datr train needs --out (the run folder)")
    train(
        config,
        Path(args.out),
        cache_dir=args.cache,
        train_trees=args.trees,
        device=args.device,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        make_view_every=args.make_view_every,
        seed=args.seed,
        time_limit_s=None if args.time_limit_min is None else 60 * args.time_limit_min,
        progress=lambda line: print(line, flush=True),
    )
    return 0
