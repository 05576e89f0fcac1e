"""The ``datr`` command line: one sub-command per pipeline stage and one for the whole pipeline.

Each stage keeps its own sub-commands in ``datr_tools/<stage>/cli.py`` with a
``register(subparsers)`` function; heavy imports happen inside the handlers so that
``datr --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from datr_tools import __version__
from datr_tools.errors import DatrInputError

COMMAND_MODULES = (
    "datr_tools.recon.mmrecon.cli",
    "datr_tools.synth.cli",
    "datr_tools.mask.cli",
    "datr_tools.recon.cli",
    "datr_tools.pipeline_cli",
    "datr_tools.evaluate.cli",
    "datr_tools.traits.cli",
    "datr_tools.scale.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="datr", description="DATR Tools: single-view 3D reconstruction and traits of dormant apple trees.")
    parser.add_argument("--version", action="version", version=f"datr_tools {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except DatrInputError as error:
        print(f"datr {args.command}: error: {error}", file=sys.stderr)
        return 2
