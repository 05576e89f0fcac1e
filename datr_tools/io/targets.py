"""``target.json``: which tree a capture is of, saved beside it (a user's click, a row pass's finding).

A capture folder (a ``datr synth`` tree folder, a DATR frame folder) may hold a ``target.json``::

    {"target_px": [x, y]}                     a click on the target's trunk: it decides
    {"target_px": [x, y], "drop_px": [[x, y]]} ... and regions of the mask to drop
    {"expected_px": [x, y]}                   where the target is expected (a row pass's finding)

with pixel coordinates (x = column, y = row) of the capture view. A folder of several DATR
frames keys the entries by frame name: ``{"frame_00001": {"target_px": [x, y]}}``. The masking
stage uses a hint unless the configuration already holds a click (``--target-px`` wins).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from datr_tools.errors import DatrInputError

TARGET_FILE = "target.json"
KEYS = ("target_px", "drop_px", "expected_px")

Pixel = tuple[int, int]


@dataclass(frozen=True)
class TargetHint:
    """A capture's ``target.json`` entry.

    Attributes
    ----------
    target_px : (int, int) or None
        A click on the target's trunk, (x, y) pixels.
    drop_px : tuple of (int, int)
        Clicks on regions of the mask to drop.
    expected_px : (int, int) or None
        Where the target is expected, (x, y) pixels.
    source : Path or None
        The file it was read from.
    """

    target_px: Pixel | None = None
    drop_px: tuple[Pixel, ...] = ()
    expected_px: Pixel | None = None
    source: Path | None = None

    def to_dict(self) -> dict:
        data: dict[str, Any] = {}
        if self.target_px is not None:
            data["target_px"] = list(self.target_px)
        if self.drop_px:
            data["drop_px"] = [list(p) for p in self.drop_px]
        if self.expected_px is not None:
            data["expected_px"] = list(self.expected_px)
        return data


def parse_pixel(value: Any, what: str, path: Path | None = None) -> Pixel:
    """(x, y) non-negative integer pixels from ``[x, y]`` or ``"x,y"``; a clear error otherwise."""
    if isinstance(value, str):
        value = value.replace(" ", "").split(",")
    try:
        x, y = (int(v) for v in value)
        exact = all(float(v) == int(v) for v in value)
    except (TypeError, ValueError):
        raise DatrInputError(f"{what} must be two pixel coordinates x,y, got {value!r}", path) from None
    if not exact or x < 0 or y < 0:
        raise DatrInputError(f"{what} must be non-negative whole pixels x,y, got {value!r}", path)
    return x, y


def hint_from_dict(data: Mapping[str, Any], path: Path | None = None) -> TargetHint:
    """A :class:`TargetHint` from one entry (unknown keys refused, naming the file)."""
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise DatrInputError(f"unknown key(s) {', '.join(unknown)} in a target entry (known: {', '.join(KEYS)})", path)
    drops = data.get("drop_px", [])
    if not isinstance(drops, list):
        raise DatrInputError("drop_px must be a list of [x, y] pixels", path)
    return TargetHint(
        target_px=None if data.get("target_px") is None else parse_pixel(data["target_px"], "target_px", path),
        drop_px=tuple(parse_pixel(p, "drop_px", path) for p in drops),
        expected_px=None if data.get("expected_px") is None else parse_pixel(data["expected_px"], "expected_px", path),
        source=path,
    )


def read_target_hint(folder: str | Path, *, frame: str | None = None) -> TargetHint | None:
    """The hint of a capture folder's ``target.json`` (None without one, or without an entry for ``frame``).

    Parameters
    ----------
    folder : path
        The capture folder.
    frame : str, optional
        The frame's name, for a folder of several frames (entries keyed by frame name).
    """
    from datr_tools.io.json_files import read_json_object

    path = Path(folder) / TARGET_FILE
    if not path.is_file():
        return None
    data = read_json_object(path, what="target file")
    if frame is None or set(data) <= set(KEYS) or not all(isinstance(v, Mapping) for v in data.values()):
        return hint_from_dict(data, path)  # one capture's entry (unknown keys refused)
    entries = {name: hint_from_dict(entry, path) for name, entry in data.items()}  # every entry checked
    return entries.get(frame)


def write_target_hint(folder: str | Path, hint: TargetHint, *, frame: str | None = None) -> Path:
    """Write (or update, for one frame of several) a capture folder's ``target.json``; returns its path."""
    from datr_tools.io.atomic import write_json_atomic
    from datr_tools.io.json_files import read_json_object

    path = Path(folder) / TARGET_FILE
    if frame is None:
        write_json_atomic(path, hint.to_dict())
        return path
    data = read_json_object(path, what="target file") if path.is_file() else {}
    if set(data) and set(data) <= set(KEYS):
        raise DatrInputError("holds one capture's target; cannot add a frame's entry", path)
    write_json_atomic(path, {**data, frame: hint.to_dict()})
    return path
