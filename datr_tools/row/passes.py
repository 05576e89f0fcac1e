"""Reading a row pass: the frames of one robot pass along an orchard row, in time order.

A row pass is a folder (docs/formats.md, "Row pass")::

    PASS/pass.json               optional: {"format": "datr row pass", "version": 1, ...}
    PASS/frames/rgb_XXXX.png     colour, frames numbered in time order
    PASS/frames/depth_XXXX.png   16-bit depth (camera ``depth_scale`` metres per unit; 0 invalid)
    PASS/frames/camera_XXXX.json intrinsics and ``pose``: camera-to-world (OpenCV camera axes) from
                                 the robot's odometry, the world z axis up, metres

``datr synth --row-pass`` writes this layout (``DIR/pass``); frames exported from the ZED SDK
go into it as its colour image, its depth in millimetres and its positional-tracking pose in a
z-up world frame (``COORDINATE_SYSTEM.RIGHT_HANDED_Z_UP``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.io.images import read_depth
from datr_tools.io.json_files import read_json_object

PASS_FORMAT = "datr row pass"
FRAME_FILES = ("rgb", "depth", "camera")


@dataclass(frozen=True)
class RowPass:
    """A row pass, opened: its folder, name and frames (files not read yet).

    Attributes
    ----------
    folder : Path
    name : str
        The folder's name, or its parent's when the folder is called ``pass`` (as ``datr synth``
        writes it); tree ids start with it.
    frames : tuple of int
        Frame numbers in time order.
    cameras : tuple of Camera
        Each frame's camera, its pose camera-to-world (metres, world z up).
    """

    folder: Path
    name: str
    frames: tuple[int, ...]
    cameras: tuple[Camera, ...]

    def frame_path(self, frame: int, kind: str) -> Path:
        """The file of ``kind`` (``rgb``, ``depth``, ``camera``, ``labels``) of frame number ``frame``."""
        suffix = ".json" if kind == "camera" else ".png"
        return self.folder / "frames" / f"{kind}_{frame:04d}{suffix}"

    def depth_m(self, index: int) -> np.ndarray:
        """Depth (metres, NaN invalid) of the ``index``-th frame."""
        return read_depth(self.frame_path(self.frames[index], "depth"), depth_scale_m=self.cameras[index].depth_scale)

    def camera_centres_m(self) -> np.ndarray:
        """(F, 3) camera positions in the world frame, in time order."""
        return np.array([camera.pose[:3, 3] for camera in self.cameras])


def open_row_pass(path: str | Path) -> RowPass:
    """Open a row pass folder and check it: every frame has its three files, every camera a
    proper pose, the cameras move (a pass drives along the row).

    Raises
    ------
    DatrInputError
        Naming the folder or file and what is wrong.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise DatrInputError("row pass not found (a folder with frames/ inside)", folder)
    if (folder / "pass.json").exists():
        meta = read_json_object(folder / "pass.json", what="row pass description")
        if meta.get("format") != PASS_FORMAT:
            raise DatrInputError(f"'format' must be {PASS_FORMAT!r}, got {meta.get('format')!r}", folder / "pass.json")
    frames_dir = folder / "frames"
    if not frames_dir.is_dir():
        raise DatrInputError("not a row pass: no frames/ folder inside", folder)
    numbers = sorted(
        int(match.group(1)) for p in frames_dir.iterdir() if (match := re.fullmatch(r"rgb_(\d+)\.png", p.name))
    )
    if len(numbers) < 2:
        raise DatrInputError(f"a row pass needs at least 2 frames, found {len(numbers)} rgb_XXXX.png", frames_dir)
    name = folder.parent.name if folder.name == "pass" and folder.parent.name else folder.name
    row_pass = RowPass(folder, name, tuple(numbers), ())
    for frame in numbers:
        for kind in FRAME_FILES:
            if not row_pass.frame_path(frame, kind).is_file():
                raise DatrInputError(f"frame {frame} has no {kind} file", row_pass.frame_path(frame, kind))
    cameras = tuple(Camera.load(row_pass.frame_path(frame, "camera")) for frame in numbers)
    centres = np.array([camera.pose[:3, 3] for camera in cameras])
    if np.linalg.norm(centres[-1, :2] - centres[0, :2]) < 0.1:
        raise DatrInputError(
            "the camera poses do not move along the row (first and last frames less than 10 cm apart): "
            "a row pass needs the robot's odometry in camera_XXXX.json 'pose'",
            frames_dir,
        )
    return RowPass(folder, name, tuple(numbers), cameras)
