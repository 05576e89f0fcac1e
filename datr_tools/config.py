"""The one configuration mechanism: frozen dataclasses read from and written to plain dicts.

Every stage's configuration is a frozen dataclass deriving from :class:`Config`. A
configuration is read from a dict (a ``config.json``) with :meth:`Config.from_dict`: missing
keys keep their defaults, nested configurations come from nested objects, and an unknown key or
a value of the wrong type is refused with a :class:`~datr_tools.errors.DatrInputError` naming the
dotted key (``mask.sky.colour_tol``). :meth:`Config.with_values` changes fields by dotted name
with the same checks, and :func:`value_from_text` reads a command-line value for a field.

Types understood: ``bool``, ``int``, ``float`` (an int is accepted), ``str``, fixed and
variable-length tuples of these (from JSON lists), ``X | None``, nested configurations and
``Any`` (passed through).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from datr_tools.errors import DatrInputError

ConfigT = TypeVar("ConfigT", bound="Config")


class Config:
    """Base class of the configuration dataclasses (strict dict round trip, dotted changes)."""

    def to_dict(self) -> dict:
        """The configuration as JSON-ready values (nested configurations as dicts)."""
        return dataclasses.asdict(typing.cast(Any, self))

    @classmethod
    def from_dict(cls: type[ConfigT], data: Mapping[str, Any], *, source: str | Path | None = None) -> ConfigT:
        """Read a configuration from (part of) a dict; missing keys keep their defaults.

        Parameters
        ----------
        data : mapping
            Field names to values, nested configurations as nested mappings.
        source : str or Path, optional
            The file the dict was read from, named in errors.

        Raises
        ------
        DatrInputError
            An unknown key or a value of the wrong type, naming its dotted key.
        """
        return _merge(cls(), data, prefix="", owner=cls.__name__, source=source)

    def with_values(self: ConfigT, values: Mapping[str, Any], *, source: str | Path | None = None) -> ConfigT:
        """A copy with fields changed by dotted name, e.g. ``{"neighbours.max_depthless_reach_m": 0.5}``.

        Values are checked as :meth:`from_dict` checks them.
        """
        nested: dict[str, Any] = {}
        for name, value in values.items():
            node = nested
            *parents, leaf = name.split(".")
            for part in parents:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise DatrInputError(f"{type(self).__name__}: '{name}' sets a field inside a value", source)
            node[leaf] = value
        return _merge(self, nested, prefix="", owner=type(self).__name__, source=source)


def _hints(kind: type) -> dict[str, Any]:
    return typing.get_type_hints(kind)


def _merge(
    config: ConfigT, values: Mapping[str, Any], *, prefix: str, owner: str, source: str | Path | None
) -> ConfigT:
    """``config`` with the fields of ``values`` replaced (nested mappings change nested
    configurations); ``owner`` names the top-level configuration in errors."""
    if not isinstance(values, Mapping):
        raise DatrInputError(f"{owner} must be read from an object, got {values!r}", source)
    hints = _hints(type(config))
    names = {f.name for f in dataclasses.fields(typing.cast(Any, config))}
    unknown = sorted(set(values) - names)
    if unknown:
        raise DatrInputError(
            f"{owner}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(repr(prefix + key) for key in unknown)}",
            source,
        )
    changes = {}
    for name, value in values.items():
        current = getattr(config, name)
        key = prefix + name
        if isinstance(current, Config) and isinstance(value, Mapping):
            changes[name] = _merge(current, value, prefix=key + ".", owner=owner, source=source)
        else:
            changes[name] = coerce(value, hints[name], key=key, owner=owner, source=source)
    try:
        return dataclasses.replace(typing.cast(Any, config), **changes)
    except RangeError as error:
        raise DatrInputError(f"{owner} '{prefix}{error.field}' {error.rule}, got {error.value!r}", source) from None


class RangeError(DatrInputError):
    """A configuration value outside its physical range (raised by :func:`check_range`)."""

    def __init__(self, owner: str, field: str, rule: str, value: Any):
        self.field, self.rule, self.value = field, rule, value
        super().__init__(f"{owner} '{field}' {rule}, got {value!r}")


def cpu_threads() -> int:
    """CPU threads a computation may use: ``OMP_NUM_THREADS`` where it is set (Dask workers,
    batch schedulers and users set it to share a machine), else every CPU of the machine."""
    import os

    try:
        return max(1, int(os.environ["OMP_NUM_THREADS"]))
    except (KeyError, ValueError):
        return os.cpu_count() or 1


def check_range(
    config: Any,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> None:
    """Refuse a field of ``config`` outside ``[low, high]`` (``low_open``/``high_open``: that end
    excluded) or not finite; None (an optional field left unset) passes. For ``__post_init__``
    checks: read through :meth:`Config.from_dict` the error names the dotted key and the file.

    Raises
    ------
    RangeError
        A :class:`~datr_tools.errors.DatrInputError` ``<Config> '<field>' must be ..., got <value>``.
    """
    value = getattr(config, name)
    values = value if isinstance(value, tuple) else (value,)
    if value is None:
        return
    parts = []
    if low is not None:
        parts.append(f"{'greater than' if low_open else 'at least'} {low:g}")
    if high is not None:
        parts.append(f"{'less than' if high_open else 'at most'} {high:g}")
    rule = "must be a finite number" + (" " + " and ".join(parts) if parts else "")
    for item in values:
        if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
            raise RangeError(type(config).__name__, name, rule, value)
        if low is not None and (item <= low if low_open else item < low):
            raise RangeError(type(config).__name__, name, rule, value)
        if high is not None and (item >= high if high_open else item > high):
            raise RangeError(type(config).__name__, name, rule, value)


def coerce(
    value: Any, annotation: Any, *, key: str, owner: str = "configuration", source: str | Path | None = None
) -> Any:
    """``value`` checked against a field's type (numbers become floats where floats are expected).

    Raises
    ------
    DatrInputError
        ``<owner> '<key>' must be <type>, got <value>``.
    """

    def refuse() -> typing.NoReturn:
        raise DatrInputError(f"{owner} '{key}' must be {_type_name(annotation)}, got {value!r}", source)

    if annotation is Any:
        return value
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        members = typing.get_args(annotation)
        if value is None:
            if type(None) in members:
                return None
            refuse()
        for member in members:
            if member is type(None):
                continue
            try:
                return coerce(value, member, key=key, owner=owner, source=source)
            except DatrInputError:
                continue
        refuse()
    if isinstance(annotation, type) and issubclass(annotation, Config):
        if isinstance(value, annotation):
            return value
        if not isinstance(value, Mapping):
            refuse()
        return _merge(annotation(), value, prefix=key + ".", owner=owner, source=source)
    if annotation is bool:
        if isinstance(value, bool):
            return value
        refuse()
    if annotation is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        refuse()
    if annotation is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        refuse()
    if annotation is str:
        if isinstance(value, str):
            return value
        refuse()
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            refuse()
        members = typing.get_args(annotation)
        if len(members) == 2 and members[1] is Ellipsis:
            members = (members[0],) * len(value)
        if len(members) != len(value):
            refuse()
        try:
            return tuple(
                coerce(item, member, key=key, owner=owner, source=source)
                for item, member in zip(value, members, strict=True)
            )
        except DatrInputError:
            refuse()
    raise TypeError(f"{owner} '{key}': configuration fields of type {annotation!r} are not supported")


def _type_name(annotation: Any) -> str:
    if annotation is type(None):
        return "null"
    if isinstance(annotation, type):
        return (
            "an object"
            if issubclass(annotation, Config)
            else {"bool": "true or false", "int": "an integer", "float": "a number", "str": "text"}.get(
                annotation.__name__, annotation.__name__
            )
        )
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(member) for member in typing.get_args(annotation))
    if origin is tuple:
        members = typing.get_args(annotation)
        if len(members) == 2 and members[1] is Ellipsis:
            return f"a list of {_type_name(members[0])}s"
        return f"a list of {len(members)} ({', '.join(_type_name(m) for m in members)})"
    return str(annotation)


_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def value_from_text(text: str, annotation: Any, *, key: str, owner: str = "option") -> Any:
    """A field's value from command-line text: ``true``/``false`` for booleans, numbers,
    comma-separated or JSON lists for tuples, ``none`` for an optional field, text as given."""
    members = (
        typing.get_args(annotation)
        if typing.get_origin(annotation) in (typing.Union, types.UnionType)
        else (annotation,)
    )
    if type(None) in members and text.strip().lower() in ("none", "null"):
        return None
    if str in members:
        return text
    if bool in members:
        lowered = text.strip().lower()
        if lowered in _TRUE + _FALSE:
            return lowered in _TRUE
    try:
        value = json.loads(text)
    except ValueError:
        value = [part.strip() for part in text.split(",")] if "," in text else text
        if isinstance(value, list):
            with contextlib.suppress(ValueError):
                value = [json.loads(part) for part in value]
    return coerce(value, annotation, key=key, owner=owner)


def leaf_fields(kind: type, *, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """Every non-configuration field of a configuration class and its nested ones, as
    ``(dotted name, type, default)``, in declaration order."""
    found: list[tuple[str, Any, Any]] = []
    defaults = kind()
    hints = _hints(kind)
    for item in dataclasses.fields(kind):
        annotation = hints[item.name]
        if isinstance(annotation, type) and issubclass(annotation, Config):
            found += leaf_fields(annotation, prefix=f"{prefix}{item.name}.")
        else:
            found.append((prefix + item.name, annotation, getattr(defaults, item.name)))
    return found
