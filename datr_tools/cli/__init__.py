"""The ``datr`` command line: one sub-command per pipeline stage and one for the whole pipeline.

Each command lives in ``datr_tools/cli/<command>.py`` with a ``register(subparsers)``
function; heavy imports happen inside the handlers so that ``datr --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from datr_tools import __version__
from datr_tools.errors import DatrInputError

COMMAND_MODULES = (
    "datr_tools.cli.mmrecon",
    "datr_tools.cli.synth",
    "datr_tools.cli.mask",
    "datr_tools.cli.crown",
    "datr_tools.cli.reconstruct",
    "datr_tools.cli.run",
    "datr_tools.cli.row",
    "datr_tools.cli.evaluate",
    "datr_tools.cli.traits",
    "datr_tools.cli.scale",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="datr", description="DATR Tools: single-view 3D reconstruction and traits of dormant apple trees."
    )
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
        if (
            argv[k] in NEGATIVE_VALUE_OPTIONS
            and k + 1 < len(argv)
            and argv[k + 1].startswith("-")
            and not argv[k + 1].startswith("--")
        ):
            joined.append(f"{argv[k]}={argv[k + 1]}")
            k += 2
        else:
            joined.append(argv[k])
            k += 1
    return joined


# What each command's --out is: a folder that the command fills, or one file it writes.
# Checked before any computation (check_output_path), so that a bad --out fails at once.
OUT_KINDS = {
    "mask": "folder",
    "mask-eval": "folder",
    "reconstruct": "folder",
    "run": "folder",
    "row": "folder",
    "evaluate": "folder",
    "synth": "folder",
    "train": "folder",
    "crown-train": "folder",
    "mask-train": "file",
    "traits": "file",
    "scale": "file",
}


def check_output_path(out, kind: str, *, option: str = "--out") -> None:
    """Refuse an output path that cannot be written: a file where a folder is expected (or a
    folder where a file is), a path under a regular file, or a folder that cannot be written.
    ``option`` names the option in the message.

    Raises
    ------
    DatrInputError
        Naming the path and what is wrong with it.
    """
    import os

    given, out = Path(out), Path(out).absolute()
    if kind == "folder" and out.exists() and not out.is_dir():
        raise DatrInputError(
            f"{option} is a file; it must be a folder (the command writes several files into it)", given
        )
    if kind == "file" and out.is_dir():
        raise DatrInputError(f"{option} is a folder; it must be a file name (e.g. with its suffix)", given)
    existing = next(p for p in (out, *out.parents) if p.exists())
    if existing != out and not existing.is_dir():
        raise DatrInputError(f"{option} lies under {existing}, which is a regular file, not a folder", given)
    if not os.access(existing, os.W_OK):
        raise DatrInputError(f"{option} cannot be written: no write permission on {existing}", given)


def _output_folder(args: argparse.Namespace):
    """The folder a command writes into (its --out, or the folder of an --out file), if it exists."""

    out = getattr(args, "out", None)
    if not out:
        return None
    out = Path(out)
    folder = out if OUT_KINDS.get(args.command) == "folder" else out.parent
    return folder if folder.is_dir() else None


def save_traceback(args: argparse.Namespace, error: BaseException) -> Path:
    """Write the traceback of an unexpected error to a log (in the output folder when there is
    one, else the temporary folder) and return its path."""
    import datetime
    import os
    import tempfile
    import traceback

    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    text = f"datr {' '.join(getattr(args, '_argv', []))}\ndatr_tools {__version__}\n\n" + "".join(
        traceback.format_exception(type(error), error, error.__traceback__)
    )
    for folder in (_output_folder(args), Path(tempfile.gettempdir())):
        if folder is None:
            continue
        try:
            fd, name = tempfile.mkstemp(prefix=f"datr-{args.command}-error-{stamp}-", suffix=".log", dir=folder)
            with os.fdopen(fd, "w") as handle:
                handle.write(text)
            return Path(name)
        except OSError:
            continue
    return Path("(traceback could not be saved)")


def main(argv: list[str] | None = None) -> int:
    """Run one ``datr`` command; its exit status.

    Exit statuses: 0 done; 2 bad input or options (``datr <command>: error: <file>: <what is
    wrong>``); 1 an unexpected error (one line and the path of a saved traceback log); 130
    interrupted (Ctrl-C; what was finished is kept).
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(join_negative_values(argv))
    if not hasattr(args, "handler"):
        parser.print_help()
        return 2
    args._argv = argv
    try:
        if getattr(args, "out", None) and args.command in OUT_KINDS:
            check_output_path(args.out, OUT_KINDS[args.command])
        return int(args.handler(args) or 0)
    except DatrInputError as error:
        print(f"datr {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        folder, kind = getattr(args, "out", None), OUT_KINDS.get(args.command)
        what = "trees" if args.command in ("run", "row", "traits", "evaluate", "synth") else "outputs"
        kept = (
            f"; finished {what} kept in {folder}" if folder and (kind == "folder" or args.command == "traits") else ""
        )
        print(f"\ndatr {args.command}: interrupted{kept}", file=sys.stderr)
        return 130
    except MemoryError:
        print(
            f"datr {args.command}: error: out of memory; try a smaller input (fewer points or frames)", file=sys.stderr
        )
        return 1
    except OSError as error:
        if error.errno in (28, 122):  # ENOSPC, EDQUOT: no space left for the outputs
            where = f" ({error.filename})" if error.filename else ""
            print(
                f"datr {args.command}: error: no space left on the device{where}; free some space and run again",
                file=sys.stderr,
            )
            return 1
        return _unexpected(args, error)
    except Exception as error:  # a bug: one line and the saved traceback, never a wall of text
        return _unexpected(args, error)


def _unexpected(args: argparse.Namespace, error: BaseException) -> int:
    log = save_traceback(args, error)
    print(
        f"datr {args.command}: internal error: {type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}\n"
        f"  an unexpected error (please report it with the traceback saved in {log})",
        file=sys.stderr,
    )
    return 1
