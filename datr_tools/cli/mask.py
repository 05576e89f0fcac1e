"""``datr mask`` (background removal of one frame) and ``datr mask-eval`` (the masking ablation)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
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
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--debug-images", action="store_true", help="also write the mask after each stage (stages/)")
    parser.set_defaults(handler=run_mask)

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

    train = subparsers.add_parser(
        "mask-train",
        help="train the learned refinement stage of masking on datr synth frames",
        description=(
            "Mask every frame of the --synth-dir folders with the heuristic stages and train the refinement "
            "net on their ground-truth labels; writes OUT.pt (state dict), OUT.json and OUT_log.txt."
        ),
    )
    train.add_argument("--synth-dir", type=Path, action="append", required=True, help="datr synth folder (repeatable)")
    train.add_argument(
        "--validation-dir", type=Path, action="append", default=[], help="datr synth folder scored after each epoch"
    )
    train.add_argument("--frames", type=int, default=1, help="frames per tree (default 1)")
    train.add_argument("--epochs", type=int, default=10)
    train.add_argument(
        "--crops-per-frame", type=int, default=6, help="training windows per frame and epoch (default 6)"
    )
    train.add_argument("--crop-cells", type=int, default=96, help="window side in block-grid cells (default 96)")
    train.add_argument("--learning-rate", type=float, default=5e-3)
    train.add_argument("--seed", type=int, default=0)
    train.add_argument(
        "--thin-weight",
        type=float,
        default=1.0,
        help="loss weight of thin-branch pixels (ground truth <= 3 px wide; default 1)",
    )
    train.add_argument("--config", type=Path, help="JSON with (part of) a MaskConfig for the heuristic stages")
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

    from datr_tools.errors import DatrInputError
    from datr_tools.io.frames import load_capture, load_synth_frame
    from datr_tools.mask.pipeline import mask_capture, save_masked_capture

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
    if args.synth_tree is not None:
        capture = load_synth_frame(args.synth_tree, args.frame)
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
    import itertools
    import shlex
    import sys

    from datr_tools.evaluate.masks import synth_frames
    from datr_tools.training.mask_refiner import train_refiner

    def frames(folders):
        return itertools.chain.from_iterable(synth_frames(folder, frames_per_tree=args.frames) for folder in folders)

    train_refiner(
        frames(args.synth_dir),
        validation=frames(args.validation_dir),
        out_path=args.out.with_suffix(".pt"),
        epochs=args.epochs,
        crops_per_frame=args.crops_per_frame,
        crop_cells=args.crop_cells,
        learning_rate=args.learning_rate,
        seed=args.seed,
        thin_weight=args.thin_weight,
        config=_load_config(args),
        command="datr " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
    )
    print(f"written: {args.out.with_suffix('.pt')} (+ .json, _log.txt)")
    return 0
