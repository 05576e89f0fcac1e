"""Finding the trees along a row pass: trunk detections per frame, merged along the row.

In each frame, the pixels with depth at the row's distance and in a band of heights above the
ground plane (the ground stage's RANSAC plane, :func:`datr_tools.mask.ground.fit_ground_plane`)
hold the trunks' lowest part; their trunks are found as the masking stage finds them (peaks of
vertical structures through the band, :func:`datr_tools.mask.target.find_candidates`). A
detection wider than ``max_trunk_width_m`` is a trellis post and dropped. Each detection is put
in the world frame with the frame's pose and given its distance along the row (from the first
camera position, along the direction the robot drove); detections closer than
``merge_distance_m`` along the row are one tree. A tree's capture view is its frame with the
trunk nearest the image's middle column; a tree that would come to the middle column only
before the first frame or after the last is reported as cut by the pass, and not measured.
"""

from __future__ import annotations

import itertools
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.io.targets import TargetHint, read_target_hint, write_target_hint
from datr_tools.mask.ground import fit_ground_plane
from datr_tools.mask.target import (
    TargetConfig,
    TrunkCandidate,
    band_pixels,
    find_candidates,
    measure_candidate,
    post_likeness,
)
from datr_tools.row.passes import RowPass

FOUND = "found"
CUT_AT_START = "cut: start of the pass"
CUT_AT_END = "cut: end of the pass"


@dataclass(frozen=True)
class TreeFindingConfig(Config):
    """Options of tree finding along a pass.

    Attributes
    ----------
    band_m : tuple of float
        Heights above the ground plane (metres) of the trunk band looked at.
    depth_range_m : tuple of float
        Depths of the row in front of the camera (the row behind lies farther).
    max_trunk_width_m : float
        A detection wider than this is a trellis post (10 cm), not a trunk.
    merge_distance_m : float
        Detections this close along the row are one trunk (trees stand 0.6 m apart or more).
    min_detections : int
        A trunk seen in fewer frames is not a tree (a speck, a stake).
    max_centre_offset : float
        A tree seen nearest the middle column in the pass's first (last) frame, farther from it
        than this fraction of the image width and on the side the pass did not reach, was cut by
        the pass: reported, not measured.
    central_fraction : float
        Its position is the median over the frames that show it within this fraction of the
        width of the middle column (the least distorted); its uncertainty their spread.
    max_trunk_offset_m : float
        A tree whose measured trunk base (from its reconstruction) stands farther than this from
        the trunk found along the row gets the warning ``trunk_mismatch``: its traits may be
        another structure's (a post, a neighbour).
    """

    band_m: tuple[float, float] = (0.12, 0.45)
    depth_range_m: tuple[float, float] = (0.5, 2.6)
    max_trunk_width_m: float = 0.085
    merge_distance_m: float = 0.25
    min_detections: int = 3
    max_centre_offset: float = 0.08
    central_fraction: float = 0.25
    max_trunk_offset_m: float = 0.15

    def __post_init__(self):
        check_range(self, "max_trunk_width_m", low=0.0, low_open=True)
        check_range(self, "merge_distance_m", low=0.0, low_open=True)
        check_range(self, "min_detections", low=1)
        check_range(self, "max_centre_offset", low=0.0, high=0.5)
        check_range(self, "central_fraction", low=0.0, high=0.5, low_open=True)
        check_range(self, "max_trunk_offset_m", low=0.0, low_open=True)
        for name in ("band_m", "depth_range_m"):
            low, high = getattr(self, name)
            if not 0 <= low < high:
                raise DatrInputError(f"TreeFindingConfig '{name}' must be (low, high) with 0 <= low < high")


@dataclass(frozen=True)
class TrunkDetection:
    """A trunk seen in one frame.

    Attributes
    ----------
    frame_index : int
        Index of the frame in the pass (time order).
    column_px : int
        The trunk's column in the image.
    row_px : int
        The row of its middle in the ground band.
    centre_offset : float
        Its distance from the middle column, as a fraction of the image width.
    world_xy_m : ndarray, shape (2,)
        The trunk band's centre in the world frame.
    width_m : float
        The band's visible width.
    """

    frame_index: int
    column_px: int
    row_px: int
    centre_offset: float
    world_xy_m: np.ndarray
    width_m: float


@dataclass(frozen=True)
class FoundTree:
    """A tree found along a pass.

    Attributes
    ----------
    tree_id : str
        ``<pass name>_t<NNN>``, numbered along the row (cut trees included).
    position_m : float
        Trunk distance along the row from the pass's first camera position.
    position_sd_m : float
        Spread (standard deviation) of that distance over the central detections.
    status : str
        ``"found"``, ``"cut: start of the pass"`` or ``"cut: end of the pass"``.
    capture_frame : int
        Frame number of its capture view (trunk nearest the middle column).
    centre_offset : float
        The trunk's distance from the middle column in that view (fraction of the width).
    capture_px : (int, int)
        Where the trunk stands in that view, (x, y) pixels (the middle of its ground band): the
        capture's ``target.json`` tells the masking to expect the target there.
    trajectory_frames : tuple of int
        Frame numbers around the capture view, in time order (for multi-frame methods).
    detections : int
        Frames it was detected in.
    world_xy_m : tuple of float
        The trunk's position in the world frame (median of the central detections).
    """

    tree_id: str
    position_m: float
    position_sd_m: float
    status: str
    capture_frame: int
    centre_offset: float
    capture_px: tuple[int, int]
    trajectory_frames: tuple[int, ...]
    detections: int
    world_xy_m: tuple[float, float]

    def to_dict(self) -> dict:
        return {
            "tree_id": self.tree_id,
            "position_m": self.position_m,
            "position_sd_m": self.position_sd_m,
            "status": self.status,
            "capture_frame": self.capture_frame,
            "centre_offset": self.centre_offset,
            "capture_px": list(self.capture_px),
            "trajectory_frames": list(self.trajectory_frames),
            "detections": self.detections,
            "world_xy_m": list(self.world_xy_m),
        }


def detect_trunks(
    depth_m: np.ndarray, camera: Camera, *, frame_index: int = 0, config: TreeFindingConfig = TreeFindingConfig()
) -> list[TrunkDetection]:
    """The trunks in one frame (see the module docstring).

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Depth in metres, NaN where invalid.
    camera : Camera
        Intrinsics and camera-to-world pose.
    """
    plane, _ = fit_ground_plane(depth_m, camera)
    if plane is None:
        return []
    finder = TargetConfig(band_m=config.band_m, depth_range_m=config.depth_range_m)
    _, heights = band_pixels(depth_m, camera, plane, config=finder)
    middle = (camera.width - 1) / 2
    detections = []
    for found in find_candidates(depth_m, camera, plane, config=finder):
        candidate = measure_candidate(found, depth_m, heights, camera, config=finder)
        if post_likeness(candidate, max_trunk_width_m=config.max_trunk_width_m) >= 0.5:
            continue  # a trellis post
        points = _band_points(candidate, depth_m, camera)
        detections.append(
            TrunkDetection(
                frame_index,
                candidate.column_px,
                candidate.anchor_px[0],
                abs(candidate.column_px - middle) / camera.width,
                np.median(points[:, :2], axis=0),
                candidate.width_m,
            )
        )
    return detections


def _band_points(candidate: TrunkCandidate, depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    """World points (N, 3) of a candidate in the band: its rows, its width around its column, its depth."""
    half = max(1, int(round(0.5 * candidate.width_m * camera.fx / candidate.depth_m)))
    window = np.zeros(depth_m.shape, bool)
    window[
        candidate.top_row_px : candidate.base_row_px + 1,
        max(0, candidate.column_px - half) : candidate.column_px + half + 1,
    ] = True
    with np.errstate(invalid="ignore"):
        window &= np.abs(depth_m - candidate.depth_m) <= 0.1
    points, _ = camera.unproject(depth_m, window, world=True)
    return points


def driving_direction(row_pass: RowPass) -> np.ndarray:
    """Unit horizontal (x, y) direction from the first camera position to the last."""
    centres = row_pass.camera_centres_m()
    direction = centres[-1, :2] - centres[0, :2]
    return direction / np.linalg.norm(direction)


def find_trees(
    row_pass: RowPass,
    *,
    trajectory_frames: int = 0,
    config: TreeFindingConfig = TreeFindingConfig(),
    progress=None,
) -> list[FoundTree]:
    """The trees along ``row_pass``, in row order (see the module docstring).

    Parameters
    ----------
    row_pass : RowPass
    trajectory_frames : int
        Frames around each capture view to give a tree (as many before as after, in time order).
    config : TreeFindingConfig
    progress : callable, optional
        Called with the frame index after each frame.

    Returns
    -------
    list of FoundTree

    Examples
    --------
    A virtual row of two trees filmed at a tenth of the ZED X Mini's resolution (a second or
    so), its trees found near their true positions (m along the row):

    >>> import json
    >>> import tempfile
    >>> from pathlib import Path
    >>> from datr_tools.row.passes import open_row_pass
    >>> from datr_tools.synth.row_pass import small_row_pass
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     row = small_row_pass(Path(folder) / "row", 2, resolution_scale=0.1)
    ...     truth = json.loads((row / "row.json").read_text())["trees"]
    ...     row_pass = open_row_pass(row / "pass")
    ...     trees = find_trees(row_pass, trajectory_frames=2)
    >>> len(row_pass.frames), [round(tree["position_m"], 2) for tree in truth]
    (9, [0.25, 1.34])
    >>> for tree in trees:
    ...     print(tree.tree_id, tree.status, round(tree.position_m, 2), tree.capture_frame, tree.trajectory_frames)
    row_t000 found 0.24 2 (1, 3)
    row_t001 found 1.33 8 (6, 7)
    """
    detections: list[TrunkDetection] = []
    for index, camera in enumerate(row_pass.cameras):
        detections += detect_trunks(row_pass.depth_m(index), camera, frame_index=index, config=config)
        if progress is not None:
            progress(index)
    if not detections:
        return []
    direction = driving_direction(row_pass)
    start = row_pass.camera_centres_m()[0, :2]
    along = np.array([(d.world_xy_m - start) @ direction for d in detections])
    order = np.argsort(along, kind="stable")
    groups, current = [], [order[0]]
    for previous, index in itertools.pairwise(order):
        if along[index] - along[previous] > config.merge_distance_m:
            groups.append(current)
            current = []
        current.append(index)
    groups.append(current)
    camera_along = (row_pass.camera_centres_m()[:, :2] - start) @ direction
    trees = []
    for number, group in enumerate(g for g in groups if len(g) >= config.min_detections):
        seen = [detections[i] for i in group]
        offsets = np.array([d.centre_offset for d in seen])
        best = seen[int(np.argmin(offsets))]
        central = offsets <= config.central_fraction
        chosen = np.asarray(group)[central] if central.any() else np.asarray(group)
        positions = along[chosen]
        position = float(np.median(positions))
        world = np.median([detections[i].world_xy_m for i in chosen], axis=0)
        # cut: the trunk is off the middle column even in the pass's first or last frame, on
        # the side the pass did not reach
        status = FOUND
        if best.centre_offset > config.max_centre_offset:
            if best.frame_index == 0 and position < camera_along[0]:
                status = CUT_AT_START
            elif best.frame_index == len(row_pass.frames) - 1 and position > camera_along[-1]:
                status = CUT_AT_END
        trees.append(
            FoundTree(
                tree_id=f"{row_pass.name}_t{number:03d}",
                position_m=position,
                position_sd_m=float(np.std(positions)),
                status=status,
                capture_frame=row_pass.frames[best.frame_index],
                centre_offset=float(best.centre_offset),
                capture_px=(best.column_px, best.row_px),
                trajectory_frames=_around(row_pass.frames, best.frame_index, trajectory_frames),
                detections=len(seen),
                world_xy_m=(float(world[0]), float(world[1])),
            )
        )
    return trees


def _around(frames: tuple[int, ...], index: int, count: int) -> tuple[int, ...]:
    """``count`` frame numbers around ``frames[index]`` (it excluded), as many before as after
    where the pass allows, in time order."""
    before = list(range(index - 1, -1, -1))
    after = list(range(index + 1, len(frames)))
    chosen: list[int] = []
    while len(chosen) < count and (before or after):
        for side in (before, after):
            if side and len(chosen) < count:
                chosen.append(side.pop(0))
    return tuple(frames[k] for k in sorted(chosen))


def write_tree_capture(row_pass: RowPass, tree: FoundTree, folder: str | Path) -> Path:
    """Write ``tree``'s capture as a ``datr synth`` tree folder (``folder/frames/``: its capture
    view as frame 0000, its trajectory frames as 0001... in time order) that ``datr run`` reads.
    Files are hard-linked where the file system allows (else copied); ``target.json`` says where
    the target stands in the capture view (:mod:`datr_tools.io.targets`). Written under a hidden
    name, then renamed. Returns ``folder``."""
    folder = Path(folder)
    partial = folder.with_name(f".{folder.name}.partial")
    shutil.rmtree(partial, ignore_errors=True)
    (partial / "frames").mkdir(parents=True)
    for new, frame in enumerate((tree.capture_frame, *tree.trajectory_frames)):
        for kind in ("rgb", "depth", "camera"):
            source = row_pass.frame_path(frame, kind)
            target = partial / "frames" / f"{kind}_{new:04d}{source.suffix}"
            try:
                os.link(source, target)
            except OSError:
                shutil.copy2(source, target)
    earlier = read_target_hint(folder) if folder.is_dir() else None  # a user's click on this tree is kept
    hint = TargetHint(expected_px=tree.capture_px)
    if earlier is not None:
        hint = replace(hint, target_px=earlier.target_px, drop_px=earlier.drop_px)
    write_target_hint(partial, hint)
    shutil.rmtree(folder, ignore_errors=True)
    partial.rename(folder)
    return folder
