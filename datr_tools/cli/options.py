"""Command-line options generated from the configuration dataclasses.

Two kinds, both read with :func:`datr_tools.config.value_from_text` and checked as
:meth:`datr_tools.config.Config.from_dict` checks a ``config.json``:

- method options: one flat option per field of every registered reconstruction method's
  configuration (``--samples 2`` sets ``MMReconMethodConfig.samples``);
- stage options: one dotted option per field of a stage's configuration and its nested ones
  (``--mask.neighbours.max-depthless-reach-m 0.5``, ``--traits.skeleton.level-width-cm 3``).

Options that are not given are absent from the parsed arguments, so a value from
``--config FILE`` is only replaced by an option actually written.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from typing import Any

from datr_tools.config import Config, leaf_fields, value_from_text
from datr_tools.errors import DatrInputError

_METHOD_PREFIX = "method:"
_STAGE_PREFIX = "stage:"


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Help that adds ``(default: X)`` to an option with a real default (not None, not
    required, not a flag) whose help does not already state one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        no_default = action.default is None or action.default is False or action.default == argparse.SUPPRESS
        if not no_default and not action.required and action.option_strings and "default" not in text:
            text += " (default: %(default)s)"
        return text


def option_name(name: str) -> str:
    """``--name-with-dashes`` for a (dotted) field name; the dots stay."""
    return "--" + name.replace("_", "-")


def metavar(annotation: Any) -> str:
    """A short name of a field's type for ``--help`` (``FLOAT``, ``INT``, ``BOOL``, ``TEXT``, ``FLOAT,FLOAT``)."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        members = [m for m in typing.get_args(annotation) if m is not type(None)]
        return "|".join(metavar(m) for m in members) + "|none"
    if origin is tuple:
        parts = typing.get_args(annotation)
        if len(parts) == 2 and parts[1] is Ellipsis:
            return f"{metavar(parts[0])},..."
        return ",".join(metavar(m) for m in parts)
    return {bool: "BOOL", int: "INT", float: "FLOAT", str: "TEXT"}.get(annotation, "VALUE")


def method_fields() -> dict[str, list[tuple[str, Any, Any]]]:
    """Per field name, the (method, type, default) of every registered method that has it."""
    from datr_tools.recon import available_methods

    found: dict[str, list[tuple[str, Any, Any]]] = {}
    for method, entry in sorted(available_methods().items()):
        hints = typing.get_type_hints(entry.config_type)
        defaults = entry.config_type()
        for item in dataclasses.fields(typing.cast(Any, entry.config_type)):
            found.setdefault(item.name, []).append((method, hints[item.name], getattr(defaults, item.name)))
    return found


def add_method_arguments(parser: argparse.ArgumentParser, *, default: str | None) -> None:
    """``--method`` and one option per field of every registered method's configuration.

    ``default`` None leaves ``--method`` unset when not given (a ``--config`` file may name it).
    """
    from datr_tools.recon import available_methods

    parser.add_argument(
        "--method",
        default=default,
        choices=sorted(available_methods()),
        help="reconstruction method" + (f" (default: {default})" if default else ""),
    )
    group = parser.add_argument_group("method options (each applies to the methods named in its help)")
    for name, owners in method_fields().items():
        defaults = sorted({repr(value) for _, _, value in owners})
        methods = ", ".join(method for method, _, _ in owners)
        shown = (
            f"default {defaults[0]}"
            if len(defaults) == 1
            else "defaults " + "; ".join(f"{m}: {v!r}" for m, _, v in owners)
        )
        group.add_argument(
            option_name(name),
            dest=_METHOD_PREFIX + name,
            default=argparse.SUPPRESS,
            metavar=metavar(owners[0][1]),
            help=f"{methods}; {shown}",
        )


def method_config(method: str, args: argparse.Namespace, *, base: Config | None = None) -> Config:
    """The method's configuration (``base`` or its defaults) with the method options given."""
    from datr_tools.recon import get_method

    config_type = get_method(method).config_type
    config = base if base is not None else config_type()
    hints = typing.get_type_hints(config_type)
    values = {}
    for key, text in vars(args).items():
        if not key.startswith(_METHOD_PREFIX):
            continue
        name = key[len(_METHOD_PREFIX) :]
        if name not in hints:
            raise DatrInputError(f"{option_name(name)} is not an option of method {method!r}")
        values[name] = value_from_text(text, hints[name], key=option_name(name))
    return config.with_values(values)


def add_stage_arguments(
    parser: argparse.ArgumentParser, section: str, config_type: type, *, title: str, defaults: Config | None = None
) -> None:
    """One option ``--SECTION.FIELD`` per field of ``config_type`` and its nested configurations."""
    group = parser.add_argument_group(f"{title} ({config_type.__name__}; --{section}.FIELD)")
    shown = defaults if defaults is not None else config_type()
    for name, annotation, _ in leaf_fields(config_type):
        default = shown
        for part in name.split("."):
            default = getattr(default, part)
        group.add_argument(
            option_name(f"{section}.{name}"),
            dest=f"{_STAGE_PREFIX}{section}.{name}",
            default=argparse.SUPPRESS,
            metavar=metavar(annotation),
            help=f"default {default!r}",
        )


def stage_values(args: argparse.Namespace, section: str, config_type: type) -> dict[str, Any]:
    """The dotted field values given on the command line for ``section`` (typed)."""
    types_by_name = {name: annotation for name, annotation, _ in leaf_fields(config_type)}
    prefix = f"{_STAGE_PREFIX}{section}."
    return {
        key[len(prefix) :]: value_from_text(
            text, types_by_name[key[len(prefix) :]], key=option_name(key[len(_STAGE_PREFIX) :])
        )
        for key, text in vars(args).items()
        if key.startswith(prefix)
    }


def add_target_arguments(parser: argparse.ArgumentParser, *, per_tree: bool = False) -> None:
    """``--target-px`` and ``--drop-px``: the one-click correction of which tree is masked (pixels
    of the capture view; ``per_tree``: ``TREE_ID:X,Y`` for commands that run several trees)."""
    group = parser.add_argument_group("target (which tree the mask is of)")
    form = "TREE_ID:X,Y" if per_tree else "X,Y"
    group.add_argument(
        "--target-px",
        metavar=form,
        action="append" if per_tree else "store",
        help="a click on the target tree's trunk, x = column, y = row of the capture view "
        "(a target.json beside a capture does the same for batches)",
    )
    group.add_argument(
        "--drop-px",
        metavar=form,
        action="append",
        default=[],
        help="a click on a region of the mask to drop (repeatable)",
    )


def target_values(args: argparse.Namespace) -> dict[str, Any]:
    """The ``mask.target`` fields ``--target-px`` and ``--drop-px`` set (dotted names within MaskConfig)."""
    from datr_tools.io.targets import parse_pixel

    values: dict[str, Any] = {}
    if getattr(args, "target_px", None):
        values["target.click_px"] = parse_pixel(args.target_px, "--target-px")
    if getattr(args, "drop_px", None):
        values["target.drop_px"] = tuple(parse_pixel(p, "--drop-px") for p in args.drop_px)
    return values
