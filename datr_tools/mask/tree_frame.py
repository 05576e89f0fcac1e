"""The ground-aligned tree frame of a partial cloud: z up, trunk base at the origin.

Axes: z is the ground plane's upward normal; without a ground plane, world up through the
camera pose when the frame has one, else the axis of the trunk
(:func:`~datr_tools.geometry.trunk_axis.trunk_axis`, started from the camera's -y: a frame of
DATR's release has neither ground nor pose). x is the camera's x axis (right, along the row)
projected across z; y = z × x points away from the camera. The origin is the trunk base: on the
ground plane, or without one at the foot of the tree's main structure (the view's strays, patches
of wrong depth behind the tree, left out: :func:`~datr_tools.geometry.trunk_axis.strays_behind`),
below the trunk's axis. The trunk's axis is estimated from the lowest ``trunk_slice_m`` of tree
points: sideways, the median of their x; in depth, the median of their y pushed back by half the
slice's width, because the camera sees only the trunk's front surface.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datr_tools.config import Config
from datr_tools.geometry.trunk_axis import TrunkAxisConfig, strays_behind, trunk_axis, trunk_foot
from datr_tools.io.camera import Camera, sensor_scale, transform_points
from datr_tools.mask.ground import expected_up


@dataclass(frozen=True)
class TreeFrameConfig(Config):
    """Parameters of the tree frame.

    Attributes
    ----------
    trunk_slice_m : float
        Height of the slice above the lowest tree point that locates the trunk.
    max_trunk_radius_m : float
        Upper bound on the trunk radius estimated from the slice width.
    foot_window_px : float
        Points projecting within this many full-sensor pixels of the trunk's lowest pixel (and
        not above it by more) seed the trunk ...
    trunk_reach_m : float
        ... whose foot and axis are found among the points this close to the seed's vertical.
    foot_depth_tolerance_m : float
        With the trunk's depth known, only points this close to it seed the foot.
    foot_height_m : float
        When no point at the trunk's depth projects near the trunk's lowest pixel, those at most
        this much above the lowest one at that depth seed the foot.
    trunk : TrunkAxisConfig
        The trunk's foot and axis (used without a ground plane).
    """

    trunk_slice_m: float = 0.3
    max_trunk_radius_m: float = 0.08
    foot_window_px: float = 60.0
    trunk_reach_m: float = 0.15
    foot_depth_tolerance_m: float = 0.15
    foot_height_m: float = 0.05
    trunk: TrunkAxisConfig = field(default_factory=TrunkAxisConfig)


def _trunk_region(
    points: np.ndarray,
    camera: Camera,
    trunk_pixel: tuple[int, int] | None,
    up: np.ndarray,
    config: TreeFrameConfig,
    *,
    foot_is_lowest: bool = True,
    trunk_depth_m: float | None = None,
) -> np.ndarray:
    """Boolean (N,): the points within ``trunk_reach_m`` of the line along ``up`` through the
    trunk's foot as the image shows it (the points projecting near the trunk's lowest pixels;
    unless ``foot_is_lowest``, not much lower: other structures reach below it); every point
    without a ``trunk_pixel``.

    With ``trunk_depth_m`` (camera depth, m) only the points within ``foot_depth_tolerance_m``
    of it seed the foot; when none of them projects near the lowest pixel (a branch hanging in
    front of the foot reaches lower in the image than the trunk), the lowest of them in the
    trunk's columns do."""
    if trunk_pixel is None:
        return np.ones(len(points), bool)
    rows, cols = trunk_pixel
    scale = sensor_scale(camera.shape)
    uv, z = camera.project(points, world=False)
    window = config.foot_window_px * scale
    in_columns = (np.abs(uv[:, 0] - cols) <= window) & (z > 0)
    if trunk_depth_m is not None:
        in_columns &= np.abs(z - trunk_depth_m) <= config.foot_depth_tolerance_m
    near_foot = in_columns & (uv[:, 1] >= rows - window)
    if not foot_is_lowest:
        near_foot &= uv[:, 1] <= rows + window / 4
    if near_foot.sum() < 5 and trunk_depth_m is not None and in_columns.sum() >= 5:
        heights = points @ up
        near_foot = in_columns & (heights <= heights[in_columns].min() + config.foot_height_m)
    if near_foot.sum() < 5:
        return np.ones(len(points), bool)
    seed = np.median(points[near_foot], axis=0)
    lateral = points - seed - np.outer((points - seed) @ up, up)
    return np.linalg.norm(lateral, axis=1) <= config.trunk_reach_m


def tree_frame_transform(
    points_camera_m: np.ndarray,
    camera: Camera,
    ground_plane: np.ndarray | None,
    *,
    trunk_pixel: tuple[int, int] | None = None,
    second_trunk_pixel: tuple[int, int] | None = None,
    trunk_depth_m: float | None = None,
    config: TreeFrameConfig = TreeFrameConfig(),
) -> tuple[np.ndarray, dict]:
    """The camera-to-tree transform of a partial tree cloud.

    Parameters
    ----------
    points_camera_m : ndarray, shape (N, 3)
        Tree points in the camera frame (metres).
    camera : Camera
    ground_plane : ndarray, shape (4,), or None
        (a, b, c, d) in the camera frame with an upward unit normal (from the ground stage).
    trunk_pixel : (row, column), optional
        The trunk's lowest pixel in the image (from the neighbour stage): the foot and axis are
        then looked for among the points near the trunk, so that a drooping branch or a lone
        twig lower in the frame is not taken for the foot.
    second_trunk_pixel : (row, column), optional
        Another guess at the trunk's lowest pixel (the bottom of the trunk's own vertical run,
        for a frame with one tree), tried when no trunk axis is found from ``trunk_pixel``
        (only without ground plane and pose): a seed on a branch drooping to the ground beside the
        trunk gives no straight vertical structure.
    trunk_depth_m : float, optional
        The trunk's distance from the camera (m, from the target stage): points nearer or farther
        (a branch hanging in front of the foot) do not seed the foot.

    Returns
    -------
    camera_to_tree : ndarray, shape (4, 4)
        Rigid transform: ``p_tree = camera_to_tree @ [p_camera, 1]``.
    info : dict
        ``up_source``, ``trunk_radius_m`` and the base in the camera frame.
    """
    points = np.asarray(points_camera_m, dtype=np.float64)
    if ground_plane is not None:
        up, up_source, offset = np.asarray(ground_plane[:3], dtype=np.float64), "ground plane", float(ground_plane[3])
    else:
        (up, up_source), offset = expected_up(camera), None
    up = up / np.linalg.norm(up)
    if len(points) >= 10:
        points = points[~strays_behind(points, camera, sensor_scale=sensor_scale(camera.shape), config=config.trunk)]
        seeds = [(trunk_pixel, True)] + (
            [(second_trunk_pixel, False)] if second_trunk_pixel not in (None, trunk_pixel) else []
        )
        up, up_source, trunk, foot = _trunk_of(
            points, camera, seeds, up, up_source, offset is not None, config, trunk_depth_m
        )
        points = points[(points @ up >= foot) & trunk]
    return _frame_at_base(points, up, up_source, offset, config)


def _trunk_of(points, camera, seeds, up, up_source, has_plane: bool, config: TreeFrameConfig, trunk_depth_m=None):
    """(up, its source, the trunk's points (bool (N,)), the foot's height) from the first seed
    pixel that gives a trunk: with a ground plane or a camera pose the up direction is known and
    the first seed is taken; otherwise the trunk's axis refines it, and a seed on a branch drooping
    beside the trunk (no straight vertical structure) gives way to the next."""
    found = None
    for pixel, is_lowest in seeds:
        trunk = _trunk_region(points, camera, pixel, up, config, foot_is_lowest=is_lowest, trunk_depth_m=trunk_depth_m)
        foot, _ = trunk_foot(points[trunk], up, config.trunk)
        if has_plane or not np.allclose(camera.pose, np.eye(4)):
            return up, up_source, trunk, foot
        axis = trunk_axis(points[trunk & (points @ up >= foot)], up, foot, config.trunk)
        if axis is not None:
            trunk = _trunk_region(
                points, camera, pixel, axis, config, foot_is_lowest=is_lowest, trunk_depth_m=trunk_depth_m
            )
            return (
                axis,
                "trunk axis (no ground plane, no camera pose)",
                trunk,
                trunk_foot(points[trunk], axis, config.trunk)[0],
            )
        found = found or (up, up_source, trunk, foot)
    assert found is not None  # seeds holds trunk_pixel at least
    return found


def _frame_at_base(
    points, up, up_source: str, offset: float | None, config: TreeFrameConfig
) -> tuple[np.ndarray, dict]:
    """The transform to the frame with z = ``up`` and the origin under the trunk's axis (see the module notes)."""
    x_axis = np.array([1.0, 0.0, 0.0]) - up[0] * up
    x_axis /= np.linalg.norm(x_axis)
    rotation = np.stack([x_axis, np.cross(up, x_axis), up])
    transform = np.eye(4)
    transform[:3, :3] = rotation
    info = {"up_source": up_source}
    if len(points) == 0:
        return transform, {**info, "trunk_radius_m": None, "base_camera_m": None}
    local = points @ rotation.T
    heights = local[:, 2]
    lowest = float(heights.min())
    slice_points = local[heights <= lowest + config.trunk_slice_m]
    radius = float(
        np.clip(
            (np.quantile(slice_points[:, 0], 0.95) - np.quantile(slice_points[:, 0], 0.05)) / 2,
            0.0,
            config.max_trunk_radius_m,
        )
    )
    base_local = np.array(
        [
            float(np.median(slice_points[:, 0])),
            float(np.median(slice_points[:, 1])) + radius,
            -offset if offset is not None else lowest,
        ]
    )
    transform[:3, 3] = -base_local
    return transform, {**info, "trunk_radius_m": radius, "base_camera_m": (rotation.T @ base_local).tolist()}


def to_tree_frame(points_camera_m: np.ndarray, camera_to_tree: np.ndarray) -> np.ndarray:
    """Points of the camera frame in the tree frame."""
    return transform_points(camera_to_tree, points_camera_m)
