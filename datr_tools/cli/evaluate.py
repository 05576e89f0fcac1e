"""``datr evaluate``: every reconstruction method on the same synthetic validation trees."""

from __future__ import annotations

from datr_tools.cli.options import DefaultsHelpFormatter

DEFAULT_FRAMES = 21  # the capture view + 20 trajectory frames (the paper's R2S-NeRF: 15-30 views)


def whole_tree_summary(summary, *, digits: int) -> str:
    """The whole-tree columns (:data:`~datr_tools.evaluate.crown.WHOLE_TREE_SUMMARY_COLUMNS`) of a
    summary table, as printed text."""
    from datr_tools.evaluate.crown import WHOLE_TREE_SUMMARY_COLUMNS

    columns = [c for c in WHOLE_TREE_SUMMARY_COLUMNS if c in summary]
    return summary[columns].to_string(index=False, float_format=lambda v: f"{v:.{digits}g}")


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "evaluate",
        help="score reconstruction methods on synthetic trees (the paper's Tables I-III)",
        description=(
            "Run the whole pipeline with every method on the same synthetic trees and score geometry (CD-l2, JSD, "
            "F-score after ICP) and traits (trunk diameter, branch count) against the ground truth. Writes "
            "REPORT/summary.csv, per_tree.csv, report.md, the scored clouds and figures. Trees: the frozen validation "
            "split (datr synth --split val) unless --seed (fresh trees of that run seed) or --data (a saved set) is given. "
            "A rerun into the same REPORT resumes."
        ),
        formatter_class=DefaultsHelpFormatter,
    )
    parser.add_argument("--trees", type=int, default=30, help="number of trees (the validation split has 30: R2S-Val)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--seed", type=int, default=None, help="generate fresh trees with this run seed instead of the validation split"
    )
    source.add_argument("--data", default=None, help="a folder of datr synth trees to evaluate on (no generation)")
    parser.add_argument("--methods", default="zed-single,zed-planar", help="comma-separated reconstruction methods")
    parser.add_argument("--out", required=True, help="report folder")
    parser.add_argument(
        "--frames", type=int, default=DEFAULT_FRAMES, help="frames per generated tree (capture view + trajectory)"
    )
    parser.add_argument("--scale", type=float, default=0.5, help="resolution of generated frames relative to 1920x1200")
    parser.add_argument("--points", type=int, default=8192, help="points per cloud in every geometric metric")
    parser.add_argument("--no-figures", action="store_true", help="skip the per-tree overlay figures")
    parser.add_argument(
        "--release-form",
        action="store_true",
        help="score the traits of each method on the release-form frames of --data (datr synth --release-form): "
        "trunk, branch count on uncut trees, height, truncation flags, branch diameter and crotch angle, "
        "worst tree and agreement between methods",
    )
    parser.add_argument(
        "--runs",
        default="",
        metavar="LABEL=DIR,...",
        help="with --release-form: also score these existing run folders (datr run DIR/release/* --out DIR)",
    )
    parser.set_defaults(handler=run)


def evaluation_trees(args) -> tuple[list, str]:
    """The tree folders to evaluate on (generating them when needed) and their description."""
    from pathlib import Path

    from tqdm import tqdm

    from datr_tools.evaluate.harness import tree_folders

    if args.data is not None:
        folders = tree_folders(args.data)[: args.trees]
        return folders, f"Trees: the first {len(folders)} of the saved set `{args.data}`."
    from dataclasses import replace

    from datr_tools.synth.dataset import SynthConfig, synthesize

    split = "val" if args.seed is None else "train"
    config = SynthConfig(frames=args.frames)
    config = replace(config, capture=replace(config.capture, resolution_scale=args.scale))
    data_dir = Path(args.out) / "data"
    with tqdm(total=args.trees, desc="synthesising trees", unit="tree") as bar:
        folders = synthesize(
            data_dir,
            args.trees,
            0 if args.seed is None else args.seed,
            config,
            split=split,
            progress=lambda _: bar.update(1),
        )
    what = (
        "the frozen validation split (`datr synth --split val`)"
        if split == "val"
        else f"fresh trees of run seed {args.seed}"
    )
    return folders, (
        f"Trees: {what}, {args.frames} frames each (capture view + {args.frames - 1} trajectory frames), "
        f"resolution scale {args.scale}; generated into `{data_dir}`."
    )


def run(args) -> int:
    from dataclasses import replace

    from tqdm import tqdm

    from datr_tools.errors import DatrInputError
    from datr_tools.evaluate.harness import EvaluationConfig, evaluate

    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods:
        raise DatrInputError("--methods is empty")
    if args.release_form:
        return run_release(args, methods)
    for option, value in (("--trees", args.trees), ("--frames", args.frames), ("--points", args.points)):
        if value < 1:
            raise DatrInputError(f"{option} must be at least 1, got {value}")
    if not 0.05 <= args.scale <= 2:
        raise DatrInputError(f"--scale must be in [0.05, 2], got {args.scale}")
    folders, description = evaluation_trees(args)
    config = EvaluationConfig(figures=not args.no_figures)
    config = replace(config, metrics=replace(config.metrics, n_points=args.points))
    with tqdm(total=len(folders) * (len(methods) + 1), desc="evaluating", unit="run") as bar:
        summary = evaluate(
            folders,
            methods,
            args.out,
            config=config,
            data_description=description,
            progress=lambda tree_id, method: (bar.set_postfix_str(f"{tree_id} {method}"), bar.update(1)),
        )
    columns = ["method", "n_ok", "cd_l2_m", "jsd", "fscore_1cm", "trunk_mae_cm", "branch_mae", "seconds_per_tree"]
    print(summary[columns].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(whole_tree_summary(summary, digits=4))
    print(f"report: {args.out}/report.md")
    return 0


def run_release(args, methods: list[str]) -> int:
    """``datr evaluate --release-form``: traits of each method on release-form frames."""
    from datr_tools.errors import DatrInputError
    from datr_tools.evaluate.release import evaluate_release, score_runs

    if args.data is None:
        raise DatrInputError(
            "--release-form scores a saved data set: give --data DIR (made by datr synth --release-form)"
        )
    extra = {}
    for item in filter(None, (part.strip() for part in args.runs.split(","))):
        label, _, folder = item.partition("=")
        if not folder:
            raise DatrInputError(f"--runs takes LABEL=DIR, got {item!r}")
        extra[label] = folder
    summary = evaluate_release(args.data, methods, args.out)
    if extra:
        from pathlib import Path

        runs = {m: Path(args.out) / "runs" / m for m in methods}
        summary = score_runs(args.data, {**runs, **extra}, args.out)
    columns = [
        "method",
        "n_measured",
        "trunk_diameter_cm_mae",
        "trunk_diameter_cm_worst",
        "branch_count_uncut_mae",
        "tree_height_m_mae",
        "tree_height_m_uncut_mae",
        "truncated_recall",
        "truncated_precision",
        "branch_diameter_rel_error",
        "crotch_mae_deg",
    ]
    print(summary[columns].to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print(whole_tree_summary(summary, digits=3))
    print(f"report: {args.out}/report.md")
    return 0
