"""``datr synth``: synthetic trees, their orchard frames and ground truth."""

from __future__ import annotations

from datr_tools.cli.options import DefaultsHelpFormatter


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "synth",
        help="generate synthetic apple trees with ground truth and ZED X Mini frames of them",
        description=(
            "Generate synthetic tall-spindle apple trees (Real2Sim from the bundled seed skeletons, or "
            "procedural), place each in an orchard row and render ZED X Mini frames: DIR/<tree_id>/ gets "
            "tree.ply, skeleton.json, traits.json, manifest.json and frames/{rgb,depth,labels,camera,cloud}_XXXX."
        ),
        formatter_class=DefaultsHelpFormatter,
    )
    _add_tree_options(parser)
    _add_capture_options(parser)
    _add_output_options(parser)
    parser.set_defaults(handler=run)


def _add_tree_options(parser) -> None:
    """Which trees: how many, their run seed, the split, the generator, or given skeletons."""
    parser.add_argument(
        "--trees", type=int, default=None, help="number of trees (default: 1; the whole split, 30, with --split val)"
    )
    parser.add_argument(
        "--seed", type=int, default=0, help="run seed (training split); tree i gets its own seed from it"
    )
    parser.add_argument(
        "--split",
        choices=("train", "val2", "val"),
        default="train",
        help="val2: the frozen 30-tree validation split of the current data engine; val: the first frozen "
        "split, made with the first engine's trees, camera and stereo model (fixed seeds, --seed ignored)",
    )
    parser.add_argument(
        "--mode", choices=("real2sim", "procedural", "mixed"), default="real2sim", help="tree generator mode"
    )
    parser.add_argument(
        "--from-skeleton",
        nargs="+",
        metavar="FILE.json",
        help="film these tree skeletons (AppleQSM real2sim JSON, centimetres, as in datr_tools/data/seeds) instead of "
        "generated trees: DIR/<file stem>/ like any tree, its truth from the skeleton (--seed seeds the scenes)",
    )


def _add_capture_options(parser) -> None:
    """How each tree is filmed: frames, resolution, sky, distance, stereo noise, shadows, or a row pass."""
    parser.add_argument(
        "--frames",
        type=int,
        default=1,
        help="frames per tree: the capture view 0000 plus trajectory frames along the row",
    )
    parser.add_argument(
        "--scale", type=float, default=0.5, help="resolution relative to the 1920x1200 sensor (0.5: 600x960 portrait)"
    )
    parser.add_argument("--sky", choices=("random", "clear", "overcast"), default="random", help="sky of the scenes")
    parser.add_argument(
        "--distance-m",
        metavar="NEAR,FAR",
        help="range of the camera's distance from the row, metres (default 1.33,1.52: DATR's field frames)",
    )
    parser.add_argument(
        "--disparity-noise",
        type=float,
        default=None,
        help="stereo disparity noise sigma_d in full-sensor pixels (default 0.2)",
    )
    parser.add_argument("--no-shadows", action="store_true", help="no cast sun shadows (faster)")
    parser.add_argument(
        "--row-pass",
        action="store_true",
        help="one row of --trees trees filmed along its whole length: DIR/pass/ (the row-pass format), "
        "DIR/<tree_id>/ ground truth, DIR/row.json (tree_id, position_m of every tree)",
    )
    parser.add_argument(
        "--frame-stride",
        type=int,
        default=2,
        help="with --row-pass: write every n-th frame of the 15 fps pass (2: 11.9 cm apart at 2 mph)",
    )


def _add_output_options(parser) -> None:
    """Where and what is written: the folder, the release form, training views, the clouds' stride."""
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--overwrite", action="store_true", help="rewrite trees already complete in --out")
    parser.add_argument(
        "--release-form",
        action="store_true",
        help="also write each capture view as DATR releases its field frames: DIR/release/<tree_id>/"
        "color/frame_0000.png (RGBA, alpha = tree mask) and point/frame_0000.ply (ZED cloud, mm, camera frame)",
    )
    parser.add_argument("--view-sets", default="", help="comma-separated training view sets to add: zero123pp, random")
    parser.add_argument("--view-size", type=int, default=320, help="side of the square training views (px)")
    parser.add_argument("--random-views", type=int, default=32, help="views in the random set")
    parser.add_argument(
        "--cloud-stride", type=int, default=1, help="keep every n-th pixel (both directions) in the ZED clouds"
    )


def run(args) -> int:
    from dataclasses import replace

    from datr_tools.errors import DatrInputError
    from datr_tools.synth.dataset import VAL_TREES, SynthConfig, synthesize
    from datr_tools.synth.generator import TreeConfig
    from datr_tools.synth.scene import SceneConfig
    from datr_tools.synth.stereo import StereoConfig
    from datr_tools.synth.views import CaptureConfig

    if not 0.05 <= args.scale <= 2:  # below 0.05 a frame is under 60x96 px: too small to render a tree
        raise DatrInputError(f"--scale must be in [0.05, 2], got {args.scale}")
    for option, value, low in (
        ("--trees", args.trees, 1),
        ("--frames", args.frames, 1),
        ("--random-views", args.random_views, 1),
        ("--view-size", args.view_size, 16),
        ("--cloud-stride", args.cloud_stride, 1),
        ("--frame-stride", args.frame_stride, 1),
    ):
        if value is not None and value < low:
            raise DatrInputError(f"{option} must be at least {low}, got {value}")
    if args.disparity_noise is not None and not 0 <= args.disparity_noise < 100:
        raise DatrInputError(f"--disparity-noise must be a number of pixels in [0, 100), got {args.disparity_noise}")
    n_trees = args.trees if args.trees is not None else (VAL_TREES if args.split != "train" else 1)
    stereo = StereoConfig() if args.disparity_noise is None else StereoConfig(disparity_noise_px=args.disparity_noise)
    capture = CaptureConfig(resolution_scale=args.scale)
    if args.distance_m is not None:
        capture = capture.with_values({"distance_range_m": _distance_range(args.distance_m)})
    config = SynthConfig(
        tree=TreeConfig(mode=args.mode),
        scene=replace(SceneConfig(), sky=args.sky),
        capture=capture,
        stereo=stereo,
        frames=args.frames,
        cloud_stride=args.cloud_stride,
        view_sets=tuple(v.strip() for v in args.view_sets.split(",") if v.strip()),
        view_size_px=args.view_size,
        random_views=args.random_views,
        shadows=not args.no_shadows,
        release_form=args.release_form,
    )

    def report(tree_dir):
        print(f"datr synth: wrote {tree_dir}", flush=True)

    if args.from_skeleton:
        from datr_tools.synth.dataset import synthesize_from_skeletons

        if args.row_pass or args.split != "train" or args.trees is not None or args.mode != "real2sim":
            raise DatrInputError(
                "--from-skeleton films the files given: --row-pass, --split, --trees and --mode do not apply"
            )
        written = synthesize_from_skeletons(
            args.out, args.from_skeleton, args.seed, config, overwrite=args.overwrite, progress=report
        )
        print(f"datr synth: {len(written)} tree(s) from skeleton files in {args.out}")
        return 0

    if args.row_pass:
        from datr_tools.synth.row_pass import RowPassConfig, write_row_pass

        if args.split != "train" or args.view_sets or args.release_form or args.frames != 1:
            raise DatrInputError(
                "--row-pass writes one pass: --split, --view-sets, --release-form and --frames do not apply"
            )
        row = RowPassConfig(synth=config, frame_stride=args.frame_stride)
        write_row_pass(
            args.out, n_trees, args.seed, row, progress=lambda line: print(f"datr synth: {line}", flush=True)
        )
        print(f"datr synth: a pass along {n_trees} tree(s) in {args.out}/pass (truth in {args.out}/row.json)")
        return 0

    written = synthesize(
        args.out, n_trees, args.seed, config, split=args.split, overwrite=args.overwrite, progress=report
    )
    print(f"datr synth: {len(written)} tree(s) in {args.out} ({args.split} split)")
    return 0


def _distance_range(text: str) -> tuple[float, float]:
    """``NEAR,FAR`` metres, 0.3 <= NEAR <= FAR <= 5 (the ZED X Mini's useful range for a tree)."""
    from datr_tools.errors import DatrInputError

    try:
        near, far = (float(part) for part in text.split(","))
    except ValueError:
        raise DatrInputError(f"--distance-m must be NEAR,FAR in metres, got {text!r}") from None
    if not 0.3 <= near <= far <= 5.0:
        raise DatrInputError(f"--distance-m must satisfy 0.3 <= NEAR <= FAR <= 5 (metres), got {text!r}")
    return near, far
