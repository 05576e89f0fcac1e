"""``datr run``: the whole pipeline on field frames or synthetic trees, to a trait spreadsheet."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    from datr_tools.cli.reconstruct import add_method_arguments
    from datr_tools.pipeline import DEFAULT_METHOD

    parser = subparsers.add_parser(
        "run",
        help="the whole pipeline: masking, reconstruction, scale retrieval, traits, spreadsheet and figures",
        description=(
            "Run masking -> reconstruction -> scale retrieval -> trait extraction on every tree of the CAPTUREs and write "
            "DIR/traits.xlsx and DIR/traits.csv (one row per tree with a status column; per-branch table; variables; run), "
            "and per tree DIR/<tree_id>/: reconstruction.ply (tree frame, metres; mesh where the method makes one), "
            "qsm/ (cylinder model PLY/OBJ/GLB, skeleton JSON/PLY), traits.json, mask/ and summary.png. A tree that fails "
            "is reported in the status column and the others go on."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("captures", nargs="+", metavar="CAPTURE",
                        help="datr synth tree folders, DATR frame folders (color/ + point/) or RGB frames of them")
    parser.add_argument("--out", required=True, help="output folder")
    add_method_arguments(parser, default=DEFAULT_METHOD)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from datr_tools.cli.reconstruct import method_config_from_args
    from datr_tools.pipeline import PipelineConfig, run_trees

    config = PipelineConfig(method=args.method, recon=method_config_from_args(args.method, args))
    outcomes = run_trees(args.captures, args.out, config, progress=not args.no_progress)
    width = max(len(o.tree_id) for o in outcomes)
    for outcome in outcomes:
        traits = None if outcome.result is None or outcome.result.extraction is None else outcome.result.extraction.traits
        summary = ""
        if traits is not None:
            assert traits.quality is not None  # measured traits carry their quality
            summary = (f"trunk {traits.trunk_diameter_cm:.2f} ± {traits.quality.trunk_uncertainty_cm:.2f} cm, "
                       f"{traits.branch_count} branches, height {traits.tree_height_m:.2f} m  ")
        print(f"{outcome.tree_id:<{width}}  {summary}[{outcome.status}]")
    failed = sum(o.status.startswith("failed") for o in outcomes)
    warned = sum(o.status.startswith("warn") for o in outcomes)
    print(f"{len(outcomes) - failed} of {len(outcomes)} trees measured ({warned} with warnings); spreadsheet: {args.out}/traits.xlsx")
    return 1 if failed == len(outcomes) else 0
