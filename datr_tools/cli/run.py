"""``datr run``: the whole pipeline on field frames or synthetic trees, to a trait spreadsheet.

Its configuration is :class:`datr_tools.pipeline.PipelineConfig`: the defaults, then a run's
``config.json`` given with ``--config``, then the options written on the command line (method
options and one ``--mask.*``, ``--scale.*``, ``--traits.*`` option per field).
"""

from __future__ import annotations

import argparse
import sys

from datr_tools.cli.options import (
    add_method_arguments,
    add_stage_arguments,
    add_target_arguments,
    method_config,
    stage_values,
    target_values,
)

STAGE_SECTIONS = (
    ("mask", "masking options"),
    ("scale", "scale retrieval options (methods that are not metric)"),
    ("traits", "trait extraction options"),
    ("crown", "crown prior options (where the frame cuts the tree and the method's --infer-crown is on)"),
)


def register(subparsers) -> None:
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.recon import DEFAULT_METHOD

    parser = subparsers.add_parser(
        "run",
        usage="datr run CAPTURE [CAPTURE ...] --out DIR [--config CONFIG_JSON] [--method METHOD] [options]",
        help="the whole pipeline: masking, reconstruction, scale retrieval, traits, spreadsheet and figures",
        description=(
            "Run masking -> reconstruction -> scale retrieval -> trait extraction on every tree of the CAPTUREs and write "
            "DIR/traits.xlsx and DIR/traits.csv (one row per tree with a status column; per-branch table; variables; run), "
            "and per tree DIR/<tree_id>/: reconstruction.ply (tree frame, metres; mesh where the method makes one), "
            "qsm/ (cylinder model PLY/OBJ/GLB, skeleton JSON/PLY), traits.json, mask/ and summary.png. A tree that fails "
            "is reported in the status column and the others go on."
        ),
    )
    parser.add_argument(
        "captures",
        nargs="+",
        metavar="CAPTURE",
        help="datr synth tree folders, DATR frame folders (color/ + point/) or RGB frames of them",
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument(
        "--config",
        metavar="CONFIG_JSON",
        help="start from this configuration (the config.json of an earlier run reproduces it)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--force",
        action="store_true",
        help="recompute every tree (default: a tree already complete in DIR with the same configuration is kept)",
    )
    add_method_arguments(parser, default=None)
    add_target_arguments(parser)
    parser.set_defaults(handler=run)
    defaults = PipelineConfig()
    for section, title in STAGE_SECTIONS:
        add_stage_arguments(
            parser, section, type(getattr(defaults, section)), title=title, defaults=getattr(defaults, section)
        )
    parser.epilog = f"--method defaults to the --config file's method, else {DEFAULT_METHOD}."


def pipeline_config(args: argparse.Namespace, *, with_target: bool = True):
    """The run's :class:`~datr_tools.pipeline.PipelineConfig`: defaults, ``--config``, then the
    options given (with ``with_target``, ``--target-px`` and ``--drop-px`` of one capture)."""
    from dataclasses import replace

    from datr_tools.errors import DatrInputError
    from datr_tools.io.json_files import read_json_object
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.recon import DEFAULT_METHOD

    config = PipelineConfig()
    if args.config:
        config = PipelineConfig.from_dict(
            read_json_object(args.config, what="pipeline configuration"), source=args.config
        )
        if args.method and args.method != config.method:
            raise DatrInputError(
                f"--method {args.method} differs from the configuration's method {config.method!r}; "
                "edit the file or leave out --method",
                args.config,
            )
    method = args.method or (config.method if args.config else DEFAULT_METHOD)
    recon = method_config(method, args, base=config.recon if args.config else None)
    changes = {
        section: getattr(config, section).with_values(stage_values(args, section, type(getattr(config, section))))
        for section, _ in STAGE_SECTIONS
    }
    if with_target:
        changes["mask"] = changes["mask"].with_values(target_values(args))
    return replace(config, method=method, recon=recon, **changes)


def run(args: argparse.Namespace) -> int:
    from datr_tools.pipeline import run_trees

    config = pipeline_config(args)
    if config.mask.target.click_px is not None or config.mask.target.drop_px:
        _check_one_capture(args.captures)
    outcomes = run_trees(args.captures, args.out, config, progress=not args.no_progress, resume=not args.force)
    width = max(len(o.tree_id) for o in outcomes)
    for outcome in outcomes:
        traits = (
            None if outcome.result is None or outcome.result.extraction is None else outcome.result.extraction.traits
        )
        summary = ""
        if traits is not None:
            assert traits.quality is not None  # measured traits carry their quality
            summary = (
                f"trunk {traits.trunk_diameter_cm:.2f} ± {traits.quality.trunk_uncertainty_cm:.2f} cm, "
                f"{traits.branch_count} branches, height {traits.tree_height_m:.2f} m  "
            )
        kept = " (kept from an earlier run; --force recomputes)" if "kept" in outcome.outputs else ""
        print(f"{outcome.tree_id:<{width}}  {summary}[{outcome.status}]{kept}")
    failed = sum(o.status.failed for o in outcomes)
    warned = sum(o.status.is_warning for o in outcomes)
    print(
        f"{len(outcomes) - failed} of {len(outcomes)} trees measured ({warned} with warnings); spreadsheet: {args.out}/traits.xlsx"
    )
    for outcome in outcomes:
        if outcome.status.failed:
            print(
                f"datr run: error: {outcome.source}: {outcome.status.stage}: {'; '.join(outcome.status.reasons)} "
                f"(tree {outcome.tree_id})",
                file=sys.stderr,
            )
    return 2 if failed == len(outcomes) else 0


def _check_one_capture(captures: list[str]) -> None:
    """A click names a pixel of one capture view: refuse it for a batch."""
    from datr_tools.errors import DatrInputError
    from datr_tools.recon.capture import capture_sources

    trees = [tree for capture in captures for tree in capture_sources(capture)]
    if len(trees) > 1:
        raise DatrInputError(
            f"--target-px and --drop-px name pixels of one capture, and {len(trees)} trees were given: "
            "put a target.json beside each capture instead (docs/masking.md)"
        )
