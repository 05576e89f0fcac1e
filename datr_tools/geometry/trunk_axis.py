"""Where a tree stands in its cloud: the foot of its trunk and the trunk's axis.

Stereo clouds carry strays: clusters of wrong depth below and behind the trunk's foot and behind
thin branches. Taking the lowest point as the base lets one of them move the base (and with it
every height, the trunk diameter at 30 cm first). Here the base is the foot of the **main
structure** (:func:`trunk_foot`: clusters holding a share of the points; a single view's strays
are removed before, with the camera's help: :func:`datr_tools.traits.view.strays_behind`), and
the up direction can be refined to the axis of the trunk above it (:func:`trunk_axis`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from datr_tools.config import Config
from datr_tools.geometry.neighbours import components


@dataclass(frozen=True)
class TrunkAxisConfig(Config):
    """Options of the trunk foot and axis.

    Attributes
    ----------
    gap_m : float
        Points closer than this are one cluster.
    min_fraction : float
        Clusters with at least this share of the points (and the largest) are the main structure.
    axis_length_m : float
        The trunk axis is fitted to the lowest this many metres above the foot ...
    axis_step_m : float
        ... through the centres of slabs this thick, each the median of the points within
        ``axis_radius_m`` of the centre below it.
    axis_radius_m : float
        See ``axis_step_m``.
    max_refine_deg : float
        A trunk axis farther than this from the first guess of up is not used.
    """

    gap_m: float = 0.03
    min_fraction: float = 0.02
    axis_length_m: float = 0.5
    axis_step_m: float = 0.05
    axis_radius_m: float = 0.08
    max_refine_deg: float = 30.0


def clusters(points: np.ndarray, config: TrunkAxisConfig = TrunkAxisConfig()) -> np.ndarray:
    """Cluster label (N,) of each point: points linked by gaps under ``gap_m`` (every pair that
    close, not only nearest neighbours, so that a dense cloud links across a gap as a sparse one
    does), found on cells of a third of the gap."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 2:
        return np.zeros(len(points), np.int64)
    cell = config.gap_m / 3
    keys, inverse = np.unique(np.floor(points / cell).astype(np.int64), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    centres = (keys + 0.5) * cell
    # cell centres within the gap plus a cell diagonal hold points within about the gap
    pairs = cKDTree(centres).query_pairs(config.gap_m + cell * np.sqrt(3) / 2, output_type="ndarray")
    graph = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(keys), len(keys)))
    return components(graph)[inverse]


def main_structure(points: np.ndarray, config: TrunkAxisConfig = TrunkAxisConfig()) -> np.ndarray:
    """Boolean (N,): the points of the clusters (:func:`clusters`) that make up the tree — those
    holding at least ``min_fraction`` of the points, and the largest — strays left out."""
    labels = clusters(points, config)
    counts = np.bincount(labels) if len(labels) else np.zeros(1, int)
    keep = (counts >= config.min_fraction * len(labels)) | (counts == counts.max())
    return keep[labels]


def trunk_foot(
    points: np.ndarray, up: np.ndarray, config: TrunkAxisConfig = TrunkAxisConfig()
) -> tuple[float, np.ndarray]:
    """Height (along ``up``) of the trunk's foot and the points kept: the main structure's lowest
    point, and whatever is not below it (points below the foot of a tree are strays).

    Returns
    -------
    foot_height : float
        In the units of ``points``, along unit ``up``.
    keep : ndarray of bool, shape (N,)
    """
    points = np.asarray(points, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    heights = points @ up
    foot = float(heights[main_structure(points, config)].min())
    return foot, heights >= foot


def trunk_axis(
    points: np.ndarray, up: np.ndarray, foot_height: float, config: TrunkAxisConfig = TrunkAxisConfig()
) -> np.ndarray | None:
    """Unit direction of the trunk's axis (pointing along ``up``), or None when too few slabs hold points.

    Slab by slab upward from the foot, the centre is the median of the slab's points within
    ``axis_radius_m`` of the centre below it (so that a branch leaving the trunk does not pull
    it); a line through the centres is the axis.
    """
    points = np.asarray(points, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    heights = points @ up - foot_height
    lateral = points - np.outer(points @ up, up)
    centres, centre = [], None
    for low in np.arange(0.0, config.axis_length_m, config.axis_step_m):
        slab = (heights >= low) & (heights < low + config.axis_step_m)
        if centre is not None:
            slab &= np.linalg.norm(lateral - centre, axis=1) <= config.axis_radius_m
        if slab.sum() < 5:
            continue
        centre = np.median(lateral[slab], axis=0)
        centres.append(centre + (foot_height + low + config.axis_step_m / 2) * up)
    if len(centres) < 3:
        return None
    stacked = np.asarray(centres)
    direction = np.linalg.svd(stacked - stacked.mean(axis=0), full_matrices=False)[2][0]
    direction = direction if direction @ up > 0 else -direction
    if np.degrees(np.arccos(np.clip(direction @ up, -1, 1))) > config.max_refine_deg:
        return None
    return direction


def strays_behind(
    points_camera_m: np.ndarray,
    camera,
    *,
    sensor_scale: float = 1.0,
    jump_m: float = 0.05,
    block_px: float = 16.0,
    min_behind: float = 0.7,
    median_step_m: float = 0.10,
    config: TrunkAxisConfig = TrunkAxisConfig(),
) -> np.ndarray:
    """Boolean (N,): the points of the smaller clusters that lie behind the tree along the camera's rays.

    A stereo match that fails on a thin branch or at a trunk's foot puts a patch of pixels at the
    depth of what lies behind: in the image the patch is part of the tree, in 3-D it floats 10-45
    cm behind it, a cluster of its own (and, at the foot, below it). The local front of the tree
    is, at each pixel, the nearest of the median depths of the blocks (``block_px`` full-sensor
    pixels) around it; the clusters other than the largest (:func:`clusters`) whose points lie,
    for at least ``min_behind`` of them, more than ``jump_m`` behind it, and by ``median_step_m``
    at their median, are strays. Pieces of the tree that a nearer branch hides in part lie behind
    the front only near that branch, and not by much: they are kept.

    Parameters
    ----------
    points_camera_m : ndarray, shape (N, 3)
        The view's points in its camera frame (metres, OpenCV axes).
    camera : datr_tools.io.camera.Camera
        The view's intrinsics.
    sensor_scale : float
        The image's size relative to the full sensor (the block's unit).
    """
    import cv2

    points = np.asarray(points_camera_m, dtype=np.float64)
    labels = clusters(points, config)
    others = labels != np.argmax(np.bincount(labels)) if len(labels) else np.zeros(0, bool)
    if not others.any():
        return np.zeros(len(points), bool)
    z = points[:, 2]
    inside = z > 0
    cols, rows = np.full(len(points), -1), np.full(len(points), -1)
    cols[inside] = np.rint(camera.fx * points[inside, 0] / z[inside] + camera.cx).astype(np.int64)
    rows[inside] = np.rint(camera.fy * points[inside, 1] / z[inside] + camera.cy).astype(np.int64)
    inside &= (cols >= 0) & (cols < camera.width) & (rows >= 0) & (rows < camera.height)
    block = max(2, int(round(block_px * sensor_scale)))
    shape = (-(-camera.height // block), -(-camera.width // block))
    # median depth of each block: the points sorted by block then depth, the middle one of each
    key = (rows[inside] // block) * shape[1] + cols[inside] // block
    order = np.lexsort((z[inside], key))
    sorted_key = key[order]
    starts = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    ends = np.r_[starts[1:], len(sorted_key)]
    medians = np.full(shape[0] * shape[1], 1e6, np.float32)
    medians[sorted_key[starts]] = z[inside][order][(starts + ends - 1) // 2]
    front = cv2.erode(medians.reshape(shape), np.ones((3, 3), np.uint8))
    step = np.zeros(len(points))
    candidate = inside & others
    step[candidate] = z[candidate] - front[rows[candidate] // block, cols[candidate] // block]
    # whole clusters: a patch of wrong depth lies far behind the front all over; a piece of the tree
    # that a nearer branch hides in part lies behind it only near that branch, and not by much
    counts = np.bincount(labels, minlength=labels.max() + 1)
    share = np.bincount(labels, weights=step > jump_m, minlength=labels.max() + 1) / counts
    order = np.lexsort((step, labels))
    starts = np.searchsorted(labels[order], np.arange(labels.max() + 1))
    median_step = step[order][np.minimum(starts + counts // 2, len(order) - 1)]
    return others & (share[labels] >= min_behind) & (median_step[labels] >= median_step_m)
