"""The file layout of a ``datr synth`` tree folder, in one place for its writer and its readers.

``DIR/<tree_id>/frames/{rgb,depth,labels,camera,cloud}_XXXX.{png,json,ply}``: frame ``0000`` is the
capture view, the others the trajectory along the row (:mod:`datr_tools.synth.dataset` writes them).
"""

from __future__ import annotations

import re
from pathlib import Path

from datr_tools.errors import DatrInputError

FRAMES_FOLDER = "frames"
CAPTURE_VIEW = 0
SUFFIXES = {"rgb": ".png", "depth": ".png", "labels": ".png", "camera": ".json", "cloud": ".ply"}


def frame_file(folder: str | Path, kind: str, index: int) -> Path:
    """``folder/<kind>_XXXX.<suffix>``: one file of a frame (``kind`` a key of :data:`SUFFIXES`)."""
    return Path(folder) / f"{kind}_{index:04d}{SUFFIXES[kind]}"


def synth_frame_indices(tree_dir: str | Path) -> list[int]:
    """Frame numbers of a ``datr synth`` tree folder (from its ``frames/rgb_XXXX.png`` files)."""
    frames = Path(tree_dir) / FRAMES_FOLDER
    if not frames.is_dir():
        raise DatrInputError("not a datr synth tree folder (no frames/ inside)", tree_dir)
    indices = sorted(
        int(match.group(1))
        for path in frames.glob("rgb_*.png")
        if (match := re.fullmatch(r"rgb_(\d+)\.png", path.name))
    )
    if not indices:
        raise DatrInputError("no rgb_XXXX.png frames", frames)
    return indices


def synth_frame_paths(tree_dir: str | Path, frame: int) -> dict[str, Path]:
    """The files of frame ``frame`` of a ``datr synth`` tree: rgb, depth, camera and (if any) cloud."""
    frames = Path(tree_dir) / FRAMES_FOLDER
    if not frames.is_dir():
        raise DatrInputError("not a datr synth tree folder (no frames/ inside)", tree_dir)
    paths = {kind: frame_file(frames, kind, frame) for kind in ("rgb", "depth", "camera")}
    for key, path in paths.items():
        if not path.is_file():
            raise DatrInputError(f"frame {frame} has no {key} file", path)
    if frame_file(frames, "cloud", frame).is_file():
        paths["cloud"] = frame_file(frames, "cloud", frame)
    return paths
