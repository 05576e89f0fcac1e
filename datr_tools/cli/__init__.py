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
    "datr_tools.cli.mmrecon",
    "datr_tools.cli.synth",
    "datr_tools.cli.mask",
    "datr_tools.cli.reconstruct",
    "datr_tools.cli.run",
    "datr_tools.cli.evaluate",
    "datr_tools.cli.traits",
    "datr_tools.cli.scale",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="datr", description="DATR Tools: single-view 3D reconstruction and traits of dormant apple trees.")
    parser.add_argument("--version", action="version", version=f"datr_tools {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(subparsers)
    return parser


# Options whose values may start with "-" (an axis such as -y): argparse would read "--up -y" as
# two options, so such a value is joined to its option before parsing ("--up=-y").
NEGATIVE_VALUE_OPTIONS = ("--up", "--reference-up")


def join_negative_values(argv: list[str]) -> list[str]:
    """``argv`` with ``OPTION -VALUE`` written ``OPTION=-VALUE`` for the options of ``NEGATIVE_VALUE_OPTIONS``."""
    joined, k = [], 0
    while k < len(argv):
        if argv[k] in NEGATIVE_VALUE_OPTIONS and k + 1 < len(argv) and argv[k + 1].startswith("-") and not argv[k + 1].startswith("--"):
            joined.append(f"{argv[k]}={argv[k + 1]}")
            k += 2
        else:
            joined.append(argv[k])
            k += 1
    return joined


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    if not hasattr(args, "handler"):
        parser.print_help()
        return 2
    try:
        return int(args.handler(args) or 0)
    except DatrInputError as error:
        print(f"datr {args.command}: error: {error}", file=sys.stderr)
        return 2
