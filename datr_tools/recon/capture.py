"""What a reconstruction method receives: one tree's capture view and, where there is one, the
robot trajectory around it (:class:`TreeCapture`), opened from the layouts ``datr run`` accepts.

Layouts:

- a ``datr synth`` tree folder ``<tree_id>/frames/{rgb,depth,camera}_XXXX`` (+ the frame's ZED
  cloud): frame ``0000`` is the capture view, the others are the trajectory along the row;
- a DATR release folder ``<name>/color/<frame>.png`` (RGBA, tree mask in alpha) with
  ``<name>/point/<frame>.ply`` (ZED cloud, camera frame; millimetres in DATR's release): one
  tree per colour frame, no trajectory;
- one DATR colour frame ``.../color/<frame>.png`` itself.

Frames are read with :func:`datr_tools.io.frames.load_capture`; trajectory frames only when a
method asks for them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from datr_tools.errors import DatrInputError
from datr_tools.io.frames import Capture, load_capture
from datr_tools.io.synth_layout import CAPTURE_VIEW, FRAMES_FOLDER, frame_file, synth_frame_indices
from datr_tools.io.targets import read_target_hint


@dataclass(frozen=True)
class FrameFiles:
    """The files of one frame; :meth:`load` reads them into a :class:`Capture`.

    ``target_folder`` (with ``target_frame`` in a folder of several frames) is where its
    ``target.json`` would be (:mod:`datr_tools.io.targets`): capture views only.
    """

    rgb: Path
    depth: Path | None = None
    camera: Path | None = None
    cloud: Path | None = None
    target_folder: Path | None = None
    target_frame: str | None = None

    def load(self) -> Capture:
        capture = load_capture(self.rgb, depth=self.depth, camera=self.camera, cloud=self.cloud)
        return replace(capture, target_hint=self.target_hint())

    def target_hint(self):
        """The frame's ``target.json`` entry (a :class:`~datr_tools.io.targets.TargetHint`), or None."""
        return None if self.target_folder is None else read_target_hint(self.target_folder, frame=self.target_frame)


@dataclass(frozen=True)
class TreeCapture:
    """One tree as a reconstruction method sees it.

    Attributes
    ----------
    tree_id : str
        The tree's id (folder name of a synthetic tree; ``<folder>`` or ``<folder>_<frame>`` for
        DATR release frames).
    view : Capture
        The capture view (the frame the traits come from).
    trajectory : tuple of FrameFiles
        Further frames of the same tree with camera poses (``datr synth`` trajectories), in
        order; empty for a single field frame.
    source : Path
        The folder or file it was opened from.
    """

    tree_id: str
    view: Capture
    trajectory: tuple[FrameFiles, ...] = ()
    source: Path | None = None

    @property
    def camera(self):
        """The capture view's camera (its pose maps the camera frame to the world frame)."""
        return self.view.camera


def _synth_frame(frames: Path, index: int) -> FrameFiles:
    def optional(kind: str) -> Path | None:
        path = frame_file(frames, kind, index)
        return path if path.exists() else None

    return FrameFiles(
        rgb=frame_file(frames, "rgb", index),
        depth=optional("depth"),
        camera=optional("camera"),
        cloud=optional("cloud"),
    )


def _datr_frame(rgb: Path) -> FrameFiles:
    """A DATR frame ``<tree>/color/<frame>.png`` with its cloud ``<tree>/point/<frame>.ply``; its
    ``target.json`` in the tree folder (an entry keyed by the frame's name, or the whole file;
    beside the image for a frame outside that layout)."""
    cloud = rgb.parent.parent / "point" / f"{rgb.stem}.ply"
    folder = rgb.parent.parent if rgb.parent.name == "color" else rgb.parent
    return FrameFiles(rgb=rgb, cloud=cloud if cloud.exists() else None, target_folder=folder, target_frame=rgb.stem)


def capture_sources(path: str | Path) -> list[tuple[str, Path, FrameFiles, tuple[FrameFiles, ...]]]:
    """The trees in ``path`` as (tree_id, source, capture-view files, trajectory files), unread.

    Raises
    ------
    DatrInputError
        When ``path`` is none of the layouts of the module docstring.
    """
    path = Path(path)
    if path.is_dir() and (path / FRAMES_FOLDER).is_dir():
        frames = path / FRAMES_FOLDER
        indices = synth_frame_indices(path)
        if CAPTURE_VIEW not in indices:
            raise DatrInputError(
                f"synthetic tree folder has no capture view {frame_file(FRAMES_FOLDER, 'rgb', 0)}", path
            )
        trajectory = tuple(_synth_frame(frames, i) for i in indices if i != CAPTURE_VIEW)
        view = replace(_synth_frame(frames, CAPTURE_VIEW), target_folder=path)
        return [(path.name, path, view, trajectory)]
    if path.is_dir() and (path / "color").is_dir():
        colours = sorted((path / "color").glob("*.png"))
        if not colours:
            raise DatrInputError("DATR frame folder has no color/*.png", path)
        name = lambda rgb: path.name if len(colours) == 1 else f"{path.name}_{rgb.stem}"
        return [(name(rgb), rgb, _datr_frame(rgb), ()) for rgb in colours]
    if path.is_file() and path.suffix.lower() in (".png", ".jpg", ".jpeg"):
        return [(path.stem, path, _datr_frame(path), ())]
    if not path.exists():
        raise DatrInputError("capture not found", path)
    raise DatrInputError(
        "not a capture: expected a datr synth tree folder (frames/), a DATR frame folder (color/, point/) or an RGB frame",
        path,
    )


def open_tree_captures(path: str | Path) -> list[TreeCapture]:
    """Open every tree of ``path`` (see the module docstring), reading the capture views."""
    return [
        TreeCapture(tree_id, view.load(), trajectory, source)
        for tree_id, source, view, trajectory in capture_sources(path)
    ]
