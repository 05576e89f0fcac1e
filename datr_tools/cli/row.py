"""``datr row``: every tree of robot passes along orchard rows, found and run on Dask, to a row spreadsheet.

The pipeline's configuration is built as for ``datr run`` (defaults, ``--config``, method and
stage options); the row's own options choose the cluster and the frames each tree gets.
"""

from __future__ import annotations

import argparse

from datr_tools.cli.options import add_method_arguments, add_stage_arguments, add_target_arguments
from datr_tools.cli.run import STAGE_SECTIONS, pipeline_config


def register(subparsers) -> None:
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.recon import DEFAULT_METHOD
    from datr_tools.row.config import RowRunConfig

    parser = subparsers.add_parser(
        "row",
        usage="datr row PASS [PASS ...] --out OUT [--method METHOD] [--scheduler ADDRESS] [--workers N] [options]",
        help="find every tree along robot passes of orchard rows and run the pipeline on each (Dask)",
        description=(
            "Find the trees along each PASS (a folder of frames in time order with their odometry poses; "
            "`datr synth --row-pass` writes one), give each its capture view (trunk nearest the image centre), "
            "run the whole pipeline on every tree as a dask.distributed task (a local cluster, or the scheduler at "
            "--scheduler) and write OUT/row_traits.csv and OUT/row_traits.xlsx (one row per tree: tree_id, "
            "position_m, status, every trait and quality flag; sheets trees, summary, branches), OUT/row_plot.png "
            "and each tree's outputs as `datr run` writes them. Trees cut by the start or end of a pass are "
            "reported, not measured. A rerun keeps every finished tree."
        ),
    )
    parser.add_argument("passes", nargs="+", metavar="PASS", help="row pass folders (frames/ inside)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--config", metavar="CONFIG_JSON", help="the pipeline configuration to start from")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="address of a running Dask scheduler (tcp://host:8786); default: a local cluster on this machine",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=RowRunConfig().workers,
        help=f"worker processes of the local cluster, one thread each (default {RowRunConfig().workers})",
    )
    parser.add_argument(
        "--memory-per-worker-gb",
        type=float,
        default=RowRunConfig().memory_per_worker_gb,
        help=f"memory limit of each local worker (default {RowRunConfig().memory_per_worker_gb:g} GB)",
    )
    parser.add_argument(
        "--trajectory-frames",
        type=int,
        default=-1,
        help="frames around each capture view given to a tree (default: 20 for zed-planar, none otherwise)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--force", action="store_true", help="recompute every tree (default: finished trees are kept)")
    add_method_arguments(parser, default=None)
    add_target_arguments(parser, per_tree=True)
    defaults = PipelineConfig()
    for section, title in STAGE_SECTIONS:
        add_stage_arguments(
            parser, section, type(getattr(defaults, section)), title=title, defaults=getattr(defaults, section)
        )
    parser.epilog = f"--method defaults to the --config file's method, else {DEFAULT_METHOD}."
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import sys

    from datr_tools.errors import DatrInputError
    from datr_tools.row.config import RowRunConfig
    from datr_tools.row.run import row_state, run_row

    if args.workers < 1:
        raise DatrInputError(f"--workers must be at least 1, got {args.workers}")
    config = RowRunConfig(
        trajectory_frames=args.trajectory_frames,
        workers=args.workers,
        memory_per_worker_gb=args.memory_per_worker_gb,
    )
    result = run_row(
        args.passes,
        args.out,
        pipeline_config(args, with_target=False),
        config,
        corrections=row_corrections(args.target_px or [], args.drop_px),
        scheduler=args.scheduler,
        progress=not args.no_progress,
        resume=not args.force,
        on_dashboard=lambda link: print(f"datr row: Dask dashboard {link or 'not available'}", flush=True),
    )
    trees = result.trees
    states = trees["status"].map(row_state)
    for (_, tree), state in zip(trees.iterrows(), states, strict=True):
        traits = ""
        if state in ("ok", "warn"):
            traits = (
                f"trunk {tree['trunk_diameter_cm']:.2f} ± {tree['trunk_diameter_uncertainty_cm']:.2f} cm, "
                f"{int(tree['branch_count'])} branches, height {tree['tree_height_m']:.2f} m  "
            )
        print(f"{tree['tree_id']}  at {tree['position_m']:6.2f} m  {traits}[{tree['status']}]")
    measured = int(states.isin(("ok", "warn")).sum())
    failed = states == "failed"
    print(
        f"{len(trees)} trees found, {measured} measured, {int((states == 'cut').sum())} cut by the pass, "
        f"{int(failed.sum())} failed; {len(result.computed)} computed in {result.seconds:.0f} s; "
        f"spreadsheet: {args.out}/row_traits.xlsx"
    )
    for _, tree in trees[failed].iterrows():
        print(f"datr row: error: tree {tree['tree_id']}: {tree['status']}", file=sys.stderr)
    return 2 if measured == 0 and failed.any() else 0


def row_corrections(targets: list[str], drops: list[str]) -> dict:
    """``--target-px TREE_ID:X,Y`` and ``--drop-px TREE_ID:X,Y`` as tree id -> TargetHint."""
    from datr_tools.errors import DatrInputError
    from datr_tools.io.targets import TargetHint, parse_pixel

    def split(text: str, option: str) -> tuple[str, tuple[int, int]]:
        tree_id, separator, pixel = text.rpartition(":")
        if not separator or not tree_id:
            raise DatrInputError(f"{option} must be TREE_ID:X,Y (a tree id of the row table), got {text!r}")
        return tree_id, parse_pixel(pixel, option)

    clicks = dict(split(text, "--target-px") for text in targets)
    dropped: dict[str, list[tuple[int, int]]] = {}
    for text in drops:
        tree_id, pixel = split(text, "--drop-px")
        dropped.setdefault(tree_id, []).append(pixel)
    return {
        tree_id: TargetHint(target_px=clicks.get(tree_id), drop_px=tuple(dropped.get(tree_id, ())))
        for tree_id in sorted(set(clicks) | set(dropped))
    }
