"""``datr reconstruct``: one tree's reconstruction with any registered method.

The options of every method's configuration dataclass become command-line options
(``--voxel-size-mm 4`` sets ``ZedPlanarConfig.voxel_size_mm``; :mod:`datr_tools.cli.options`),
so a method that registers itself gets its options here without touching this file.
"""

from __future__ import annotations

import argparse

from datr_tools.cli.options import add_method_arguments, method_config


def register(subparsers) -> None:
    from datr_tools.recon import DEFAULT_METHOD, available_methods

    methods = available_methods()
    parser = subparsers.add_parser(
        "reconstruct",
        help="reconstruct one tree with a registered method (masking, reconstruction, scale retrieval)",
        description=(
            "Mask a capture, reconstruct the tree with METHOD and make it metric (scale retrieval s = H_ZED / H_rec "
            "for methods whose scale is not trusted). Writes DIR/<tree_id>/reconstruction.ply (tree frame, metres), "
            "the mesh where the method makes one, reconstruction.json and the masking outputs. Methods: "
            + "; ".join(f"{name}: {entry.description}" for name, entry in sorted(methods.items()))
        ),
    )
    parser.add_argument(
        "capture",
        metavar="CAPTURE",
        help="a datr synth tree folder, a DATR frame folder (color/, point/) or an RGB frame",
    )
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument(
        "--uncertainty-out",
        default=None,
        metavar="DIR",
        help="with --samples K > 1: write the spread over the samples to DIR/uncertainty.json and DIR/point_spread.npy",
    )
    add_method_arguments(parser, default=DEFAULT_METHOD)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from datr_tools.pipeline import (
        PipelineConfig,
        StageError,
        reconstruct_tree,
        write_reconstruction,
        write_sample_uncertainty,
    )
    from datr_tools.recon import open_tree_captures

    config = PipelineConfig(method=args.method, recon=method_config(args.method, args))
    failures = 0
    for tree in open_tree_captures(args.capture):
        try:
            result = reconstruct_tree(tree, config)
        except StageError as error:
            raise error.error from None  # bad input prints as an error message (exit 2); a bug keeps its traceback
        paths = write_reconstruction(result, Path(args.out) / tree.tree_id)
        if args.uncertainty_out:
            write_sample_uncertainty(result, args.uncertainty_out)
        print(
            f"{tree.tree_id}: {len(result.points_tree_m)} points, scale {result.scale_factor:.4g} ({result.scale_source}), "
            f"{result.status} -> {paths['reconstruction']}"
        )
        failures += not result.status.is_ok
    return 1 if failures else 0
