"""Where the capture view's frame cuts a tree, and the part of a skeleton the frame holds.

The crown prior works in the **crown frame**: the tree frame (metres, z up, trunk base at the
origin) turned about z so that +y is the camera's horizontal viewing direction (x to the
camera's right). Azimuths of branches are measured in it, so that "towards the camera" means
the same on a synthetic tree (world frame, robot at -y) and on a field frame (tree frame found
from the ground plane and the trunk, whatever its azimuth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera, transform_points
from datr_tools.skeleton.graph import TreeSkeleton


@dataclass(frozen=True)
class FrameCut:
    """The capture camera seen from the tree frame.

    Attributes
    ----------
    camera : Camera
        Intrinsics and image size of the capture view, its ``pose`` the camera-to-tree
        transform (4x4, OpenCV camera axes).
    """

    camera: Camera

    @classmethod
    def from_camera_to_tree(cls, camera: Camera, camera_to_tree: np.ndarray) -> FrameCut:
        """The cut of ``camera``'s image (its pose ignored) placed by ``camera_to_tree`` (4x4)."""
        return cls(camera.with_pose(np.asarray(camera_to_tree, dtype=np.float64)))

    def pixels(self, points_tree_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, v) pixel coordinates, shape (N, 2), and depth (m), shape (N,), of tree-frame points."""
        return self.camera.project(points_tree_m, world=True)

    def inside(self, points_tree_m: np.ndarray, *, margin_px: float = 0.0) -> np.ndarray:
        """Which points (N, 3) the image holds (in front of the camera, ``margin_px`` inside
        every edge); bool, shape (N,)."""
        uv, depth = self.pixels(points_tree_m)
        width, height = self.camera.width, self.camera.height
        with np.errstate(invalid="ignore"):
            return (
                (depth > 0)
                & (uv[:, 0] >= margin_px)
                & (uv[:, 0] <= width - 1 - margin_px)
                & (uv[:, 1] >= margin_px)
                & (uv[:, 1] <= height - 1 - margin_px)
            )

    @property
    def forward_xy(self) -> np.ndarray:
        """The camera's horizontal viewing direction in the tree frame, unit, shape (2,)."""
        forward = self.camera.pose[:3, 2]
        norm = np.linalg.norm(forward[:2])
        if norm < 1e-6:
            raise DatrInputError("the capture camera looks straight up or down: no crown frame")
        return forward[:2] / norm

    @property
    def to_crown(self) -> np.ndarray:
        """Rotation (3, 3) from the tree frame to the crown frame (+y the horizontal view, z up)."""
        fy = np.array([*self.forward_xy, 0.0])
        fx = np.cross(fy, [0.0, 0.0, 1.0])
        return np.stack([fx, fy, [0.0, 0.0, 1.0]])

    def camera_in_crown(self) -> np.ndarray:
        """The camera centre in the crown frame (m), shape (3,)."""
        return self.to_crown @ self.camera.pose[:3, 3]


def clip_to_frame(skeleton: TreeSkeleton, cut: FrameCut) -> TreeSkeleton:
    """The part of a skeleton the frame holds: what one view of the whole tree would see.

    Every branch is kept from its base up to its first node outside the image; a branch whose
    attachment is not kept is dropped with its children. Occlusion is not modelled (the crown
    prior learns the gaps of a real extraction from its noise, :mod:`datr_tools.crown.tokens`).

    Parameters
    ----------
    skeleton : TreeSkeleton
        A whole tree in the tree frame (metres).
    cut : FrameCut

    Returns
    -------
    TreeSkeleton
        The kept nodes, in their order, with parents re-indexed.

    Raises
    ------
    DatrInputError
        When the frame does not hold the trunk's base.
    """
    inside = cut.inside(skeleton.positions_m)
    if not inside[0]:
        raise DatrInputError("the frame does not hold the trunk's base: nothing of the tree is seen")
    keep = inside.copy()
    # parents precede children: a node is kept when it is inside and its parent is kept, so each
    # branch keeps a prefix and a branch whose attachment is out goes with all its children
    for node in range(1, skeleton.n_nodes):
        keep[node] = keep[node] and keep[skeleton.parents[node]]
    index = np.cumsum(keep) - 1
    parents = np.where(skeleton.parents[keep] >= 0, index[np.maximum(skeleton.parents[keep], 0)], -1)
    return TreeSkeleton(
        skeleton.positions_m[keep],
        skeleton.radii_m[keep],
        parents,
        skeleton.branch_ids[keep],
        skeleton.orders[keep],
    )


def to_crown_frame(cut: FrameCut, points_tree_m: np.ndarray) -> np.ndarray:
    """Tree-frame points (N, 3) in the crown frame (same origin, turned about z)."""
    transform = np.eye(4)
    transform[:3, :3] = cut.to_crown
    return transform_points(transform, points_tree_m)
