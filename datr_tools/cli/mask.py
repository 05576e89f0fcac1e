"""``datr mask`` (background removal of one frame) and ``datr mask-eval`` (the masking ablation)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    _register_mask(subparsers)
    _register_mask_eval(subparsers)
    _register_mask_train(subparsers)


def _register_mask(subparsers) -> None:
    from datr_tools.cli.options import add_target_arguments
    from datr_tools.mask.pipeline import METHODS

    parser = subparsers.add_parser(
        "mask",
        help="remove the background of one field frame (mask, masked RGB, colourised depth, partial cloud)",
        description=(
            "Mask one frame: --rgb with --depth and/or --cloud (and --camera when there is one), "
            "or --synth-tree DIR/<tree_id> --frame K for a datr synth frame. DATR's release form "
            "(RGBA with the mask in alpha + ZED cloud PLY in mm, no depth, no camera) is accepted: "
            "the cloud stands in for depth and intrinsics are fitted to the alpha mask."
        ),
    )
    source = parser.add_argument_group("frame")
    source.add_argument("--rgb", type=Path, help="RGB or RGBA image (PNG/JPG)")
    source.add_argument(
        "--depth", type=Path, help="depth: 16-bit PNG (camera depth_scale, default mm), float NPY (m) or EXR (m)"
    )
    source.add_argument(
        "--camera", type=Path, help="camera JSON (datr synth format); nominal ZED X Mini 4 mm without it"
    )
    source.add_argument("--cloud", type=Path, help="ZED point cloud PLY (camera frame)")
    source.add_argument(
        "--cloud-unit", choices=("m", "mm"), help="unit of --cloud (default: declared in the PLY or inferred)"
    )
    source.add_argument(
        "--intrinsics",
        choices=("auto", "nominal", "fit"),
        default="auto",
        help="without --camera: nominal ZED X Mini, or fitted from cloud + alpha mask (auto: fit when possible)",
    )
    source.add_argument("--synth-tree", type=Path, help="a datr synth tree folder (DIR/<tree_id>)")
    source.add_argument("--frame", type=int, default=0, help="frame number within --synth-tree (default 0)")
    options = parser.add_argument_group("masking")
    options.add_argument(
        "--config", type=Path, help='JSON with (part of) a MaskConfig, e.g. {"distance": {"max_depth_m": 3}}'
    )
    options.add_argument(
        "--max-depth-m", type=float, help="distance threshold (default: the central tree's depth + margin)"
    )
    options.add_argument("--sky-estimator", help="sky estimator name (colour, depth_pro)")
    options.add_argument(
        "--depth-pro-checkpoint", type=Path, help="local DepthPro checkpoint for --sky-estimator depth_pro"
    )
    options.add_argument("--no-prior-mask", action="store_true", help="ignore the alpha mask of an RGBA frame")
    options.add_argument("--method", choices=METHODS, help="masking method (default: the configuration's, learned)")
    add_target_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--debug-images", action="store_true", help="also write the mask after each stage (stages/)")
    parser.set_defaults(handler=run_mask)


def _register_mask_eval(subparsers) -> None:
    evaluate = subparsers.add_parser(
        "mask-eval",
        help="score masks against synthetic ground truth, stage by stage (ablation table)",
        description=(
            "Generate N synthetic trees (datr synth) or use --synth-dir, mask every frame and score each "
            "stage: IoU, precision, recall and thin-branch recall (branches <= 3 px wide)."
        ),
    )
    evaluate.add_argument("--trees", type=int, default=20, help="synthetic trees to generate (default 20)")
    evaluate.add_argument("--seed", type=int, default=1000, help="seed of the first tree")
    evaluate.add_argument("--frames", type=int, default=1, help="frames per tree (default 1)")
    evaluate.add_argument("--scale", type=float, default=0.5, help="resolution scale of the frames (default 0.5)")
    evaluate.add_argument(
        "--synth-dir", type=Path, help="score an existing datr synth folder instead of generating one"
    )
    evaluate.add_argument("--config", type=Path, help="JSON with (part of) a MaskConfig")
    evaluate.add_argument("--no-leave-one-out", action="store_true", help="only the cumulative ablation")
    evaluate.add_argument("--out", type=Path, required=True, help="output folder")
    evaluate.set_defaults(handler=run_mask_eval)


def _register_mask_train(subparsers) -> None:
    from datr_tools.cli.options import add_stage_arguments
    from datr_tools.training.segmenter import SegmenterTrainingConfig

    train = subparsers.add_parser(
        "mask-train",
        help="train the learned segmenter of masking on datr synth frames",
        description=(
            "Prepare every frame of the --synth-dir folders (the rule-based stages and the target stage run as at "
            "inference; cached in --cache) and train the segmenter on their labels; writes OUT.pt (state dict), "
            "OUT.json (architecture, training, data, every epoch) and OUT_log.txt. The shipped weights are "
            "datr_tools/data/segmenter/segmenter.pt: their .json holds the command that made them."
        ),
    )
    train.add_argument("--synth-dir", type=Path, action="append", required=True, help="datr synth folder (repeatable)")
    train.add_argument(
        "--validation-dir", type=Path, action="append", default=[], help="datr synth folder scored after each epoch"
    )
    train.add_argument("--cache", type=Path, help="where prepared frames are kept (default: OUT_cache/ beside OUT)")
    add_stage_arguments(train, "training", SegmenterTrainingConfig, title="training")
    train.add_argument("--out", type=Path, required=True, help="weights file (.pt)")
    train.set_defaults(handler=run_mask_train)


def _load_config(args):
    from datr_tools.io.json_files import read_json_object
    from datr_tools.mask.pipeline import MaskConfig

    if args.config is None:
        return MaskConfig()
    data = read_json_object(args.config, what="configuration")
    return MaskConfig.from_dict(data.get("config", data), source=args.config)


def run_mask(args: argparse.Namespace) -> int:
    import dataclasses
    import math

    from datr_tools.cli.options import target_values
    from datr_tools.errors import DatrInputError
    from datr_tools.io.frames import load_capture, load_synth_frame
    from datr_tools.mask.pipeline import mask_capture, save_masked_capture
    from datr_tools.mask.target import with_trajectory_hint

    if (args.rgb is None) == (args.synth_tree is None):
        raise DatrInputError("give either --rgb (with --depth and/or --cloud) or --synth-tree")
    config = _load_config(args)
    if args.max_depth_m is not None:
        if not (math.isfinite(args.max_depth_m) and args.max_depth_m > 0):
            raise DatrInputError(f"--max-depth-m must be a positive distance in metres, got {args.max_depth_m}")
        config = config.with_values({"distance.max_depth_m": args.max_depth_m})
    if args.sky_estimator is not None:
        config = config.with_values({"sky.estimator": args.sky_estimator})
    if args.depth_pro_checkpoint is not None:
        config = config.with_values({"sky.depth_pro_checkpoint": str(args.depth_pro_checkpoint)})
    if args.method is not None:
        config = config.with_values({"method": args.method})
    config = config.with_values(target_values(args))
    if args.synth_tree is not None:
        capture = load_synth_frame(args.synth_tree, args.frame)
        if args.frame != 0:  # a trajectory frame: the target is expected where the capture view saw it
            capture = with_trajectory_hint(capture, load_synth_frame(args.synth_tree, 0, cloud=False))
    else:
        if args.depth is None and args.cloud is None:
            raise DatrInputError("a frame needs --depth or --cloud", args.rgb)
        capture = load_capture(
            args.rgb,
            depth=args.depth,
            camera=args.camera,
            cloud=args.cloud,
            cloud_unit=args.cloud_unit,
            intrinsics=args.intrinsics,
        )
    if args.no_prior_mask:
        config = dataclasses.replace(config, use_prior_mask=False)
    try:
        masked = mask_capture(capture, config)
    except DatrInputError as error:
        if error.path is not None:
            raise
        frame = capture.sources.get("rgb") or capture.sources.get("depth")
        raise DatrInputError(f"masking failed: {error}", frame) from None
    paths = save_masked_capture(masked, args.out, debug_images=args.debug_images)
    for note in capture.notes:
        print(f"note: {note}")
    counts = " -> ".join(f"{name} {count}" for name, count in masked.pixel_counts.items())
    print(f"tree pixels: {counts}")
    print(
        f"partial cloud: {len(masked.points_camera_m)} points; outputs in {args.out} ({', '.join(p.name for p in paths.values())})"
    )
    return 0


def run_mask_eval(args: argparse.Namespace) -> int:
    from datr_tools.evaluate.masks import run_mask_evaluation

    result = run_mask_evaluation(
        args.out,
        trees=args.trees,
        seed=args.seed,
        frames=args.frames,
        scale=args.scale,
        synth_dir=args.synth_dir,
        config=_load_config(args),
        leave_one_out=not args.no_leave_one_out,
    )
    print(result["table_markdown"])
    print(f"written: {', '.join(str(p) for p in result['paths'].values())}")
    return 0


def run_mask_train(args: argparse.Namespace) -> int:
    import shlex
    import sys

    from datr_tools.cli.options import stage_values
    from datr_tools.training.segmenter import SegmenterTrainingConfig, train_segmenter

    config = SegmenterTrainingConfig().with_values(stage_values(args, "training", SegmenterTrainingConfig))
    out = args.out.with_suffix(".pt")
    weights = train_segmenter(
        args.synth_dir,
        out,
        validation_dirs=args.validation_dir,
        cache_dir=args.cache or out.with_name(out.stem + "_cache"),
        config=config,
        command="datr " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        progress=lambda line: print(f"datr mask-train: {line}", flush=True),
    )
    print(f"written: {weights} (+ .json, _log.txt)")
    return 0
