"""``datr reconstruct``: one tree's reconstruction with any registered method.

The options of every method's configuration dataclass become command-line options
(``--voxel-size-mm 4`` sets ``ZedPlanarConfig.voxel_size_mm``), so a method that registers
itself gets its options here without touching this file.
"""

from __future__ import annotations

import argparse
import dataclasses


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def method_options() -> dict[str, list[tuple[str, dataclasses.Field]]]:
    """Per configuration field name, the (method, field) pairs that have it."""
    from datr_tools.recon import available_methods

    options: dict[str, list] = {}
    for name, entry in sorted(available_methods().items()):
        for item in dataclasses.fields(entry.config_type):
            options.setdefault(item.name, []).append((name, item))
    return options


def register(subparsers) -> None:
    from datr_tools.pipeline import DEFAULT_METHOD
    from datr_tools.recon import available_methods

    methods = available_methods()
    parser = subparsers.add_parser(
        "reconstruct",
        help="reconstruct one tree with a registered method (masking, reconstruction, scale retrieval)",
        description=("Mask a capture, reconstruct the tree with METHOD and make it metric (scale retrieval s = H_ZED / H_rec "
                     "for methods whose scale is not trusted). Writes DIR/<tree_id>/reconstruction.ply (tree frame, metres), "
                     "the mesh where the method makes one, reconstruction.json and the masking outputs. Methods: "
                     + "; ".join(f"{name}: {entry.description}" for name, entry in sorted(methods.items()))),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("capture", metavar="CAPTURE", help="a datr synth tree folder, a DATR frame folder (color/, point/) or an RGB frame")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--uncertainty-out", default=None, metavar="DIR",
                        help="with --samples K > 1: write the spread over the samples to DIR/uncertainty.json and DIR/point_spread.npy")
    add_method_arguments(parser, default=DEFAULT_METHOD)
    parser.set_defaults(handler=run)


def add_method_arguments(parser: argparse.ArgumentParser, *, default: str) -> None:
    """``--method`` and one option per field of every registered method's configuration."""
    from datr_tools.recon import available_methods

    parser.add_argument("--method", default=default, choices=sorted(available_methods()), help="reconstruction method")
    group = parser.add_argument_group("method options (each applies to the methods named in its help)")
    for field_name, owners in method_options().items():
        helps = "; ".join(f"{m}: default {f.default!r}" for m, f in owners if f.default is not dataclasses.MISSING)
        group.add_argument(_option(field_name), dest=f"method_{field_name}", default=None, metavar="VALUE", help=helps or None)


def _parse_value(text: str, default, option: str):
    from datr_tools.errors import DatrInputError

    if isinstance(default, bool):
        if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise DatrInputError(f"{option} takes true or false, got {text!r}")
        return text.lower() in ("true", "1", "yes")
    try:
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            return float(text)
        if isinstance(default, tuple):
            return tuple(type(default[0])(v) if default else v for v in text.split(","))
    except ValueError:
        raise DatrInputError(f"{option} takes a {type(default).__name__}, got {text!r}") from None
    return text


def method_config_from_args(method: str, args: argparse.Namespace):
    """The method's configuration with the options given on the command line."""
    from datr_tools.errors import DatrInputError
    from datr_tools.recon import get_method

    config_type = get_method(method).config_type
    defaults = config_type()
    own = {item.name for item in dataclasses.fields(config_type)}
    values = {}
    for key, text in vars(args).items():
        if not key.startswith("method_") or text is None:
            continue
        name = key[len("method_"):]
        if name not in own:
            raise DatrInputError(f"{_option(name)} is not an option of method {method!r}")
        values[name] = _parse_value(text, getattr(defaults, name), _option(name))
    return dataclasses.replace(defaults, **values)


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

    config = PipelineConfig(method=args.method, recon=method_config_from_args(args.method, args))
    failures = 0
    for tree in open_tree_captures(args.capture):
        try:
            result = reconstruct_tree(tree, config)
        except StageError as error:
            raise error.error from None  # bad input prints as an error message (exit 2); a bug keeps its traceback
        paths = write_reconstruction(result, Path(args.out) / tree.tree_id)
        if args.uncertainty_out:
            write_sample_uncertainty(result, args.uncertainty_out)
        print(f"{tree.tree_id}: {len(result.points_tree_m)} points, scale {result.scale_factor:.4g} ({result.scale_source}), "
              f"{result.status} -> {paths['reconstruction']}")
        failures += result.status != "ok"
    return 1 if failures else 0
