"""The ground-aligned tree frame of a partial cloud: z up, trunk base at the origin.

Axes: z is the ground plane's upward normal; without a ground plane, world up through the
camera pose when the frame has one, else the axis of the trunk
(:func:`~datr_tools.skeleton.trunk_axis.trunk_axis`, started from the camera's -y: a frame of
DATR's release has neither ground nor pose). x is the camera's x axis (right, along the row)
projected across z; y = z × x points away from the camera. The origin is the trunk base: on the
ground plane, or without one at the foot of the tree's main structure (strays below it ignored),
below the trunk's axis. The trunk's axis is estimated from the lowest ``trunk_slice_m`` of tree
points: sideways, the median of their x; in depth, the median of their y pushed back by half the
slice's width, because the camera sees only the trunk's front surface.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datr_tools.camera import Camera, transform_points
from datr_tools.mask.ground import expected_up
from datr_tools.skeleton.trunk_axis import TrunkAxisConfig, trunk_axis, trunk_foot


@dataclass(frozen=True)
class TreeFrameConfig:
    """Parameters of the tree frame.

    Attributes
    ----------
    trunk_slice_m : float
        Height of the slice above the lowest tree point that locates the trunk.
    max_trunk_radius_m : float
        Upper bound on the trunk radius estimated from the slice width.
    trunk : TrunkAxisConfig
        The trunk's foot and axis (used without a ground plane).
    """

    trunk_slice_m: float = 0.3
    max_trunk_radius_m: float = 0.08
    trunk: TrunkAxisConfig = field(default_factory=TrunkAxisConfig)


def tree_frame_transform(points_camera_m: np.ndarray, camera: Camera, ground_plane: np.ndarray | None, *,
                         config: TreeFrameConfig = TreeFrameConfig()) -> tuple[np.ndarray, dict]:
    """The camera-to-tree transform of a partial tree cloud.

    Parameters
    ----------
    points_camera_m : ndarray, shape (N, 3)
        Tree points in the camera frame (metres).
    camera : Camera
    ground_plane : ndarray, shape (4,), or None
        (a, b, c, d) in the camera frame with an upward unit normal (from the ground stage).

    Returns
    -------
    camera_to_tree : ndarray, shape (4, 4)
        Rigid transform: ``p_tree = camera_to_tree @ [p_camera, 1]``.
    info : dict
        ``up_source``, ``trunk_radius_m`` and the base in the camera frame.
    """
    points = np.asarray(points_camera_m, dtype=np.float64)
    if ground_plane is not None:
        up = np.asarray(ground_plane[:3], dtype=np.float64)
        offset = float(ground_plane[3])
        up_source = "ground plane"
    else:
        up, up_source = expected_up(camera)
        offset = None
    up = up / np.linalg.norm(up)
    if len(points) >= 10:
        foot, above = trunk_foot(points, up, config.trunk)
        if offset is None and np.allclose(camera.pose, np.eye(4)):
            axis = trunk_axis(points[above], up, foot, config.trunk)
            if axis is not None:
                up, up_source = axis, "trunk axis (no ground plane, no camera pose)"
                foot, above = trunk_foot(points, up, config.trunk)
        points = points[above]
    x_axis = np.array([1.0, 0.0, 0.0]) - up[0] * up
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(up, x_axis)
    rotation = np.stack([x_axis, y_axis, up])
    info = {"up_source": up_source}
    if len(points) == 0:
        transform = np.eye(4)
        transform[:3, :3] = rotation
        return transform, {**info, "trunk_radius_m": None, "base_camera_m": None}

    local = points @ rotation.T
    heights = local[:, 2]
    lowest = float(heights.min())
    ground_height = -offset if offset is not None else lowest
    slice_points = local[heights <= lowest + config.trunk_slice_m]
    sideways = float(np.median(slice_points[:, 0]))
    radius = float(np.clip((np.quantile(slice_points[:, 0], 0.95) - np.quantile(slice_points[:, 0], 0.05)) / 2,
                           0.0, config.max_trunk_radius_m))
    depthwise = float(np.median(slice_points[:, 1])) + radius
    base_local = np.array([sideways, depthwise, ground_height])
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = -base_local
    base_camera = rotation.T @ base_local
    return transform, {**info, "trunk_radius_m": radius, "base_camera_m": base_camera.tolist()}


def to_tree_frame(points_camera_m: np.ndarray, camera_to_tree: np.ndarray) -> np.ndarray:
    """Points of the camera frame in the tree frame."""
    return transform_points(camera_to_tree, points_camera_m)
