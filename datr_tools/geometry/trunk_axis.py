"""Where a tree stands in its cloud: the foot of its trunk and the trunk's axis.

Stereo clouds carry strays: clusters of wrong depth below and behind the trunk's foot and behind
thin branches. Taking the lowest point as the base lets one of them move the base (and with it
every height, the trunk diameter at 30 cm first). Here the base is the foot of the **main
structure** (:func:`trunk_foot`: clusters holding a share of the points; a single view's strays
are removed before, with the camera's help: :func:`datr_tools.traits.view.strays_behind`), and
the up direction can be refined to the axis of the trunk above it (:func:`trunk_axis`).
"""

from __future__ import annotations

from collections.abc import Callable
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


def slab_centres(
    points: np.ndarray,
    up: np.ndarray,
    *,
    start_m: float,
    length_m: float,
    step_m: float,
    reach_m: float,
    centre: np.ndarray | None = None,
    guide: Callable[[float], np.ndarray] | None = None,
    leash_m: float = np.inf,
    min_points: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """The centres of a trunk's slabs, slab by slab upward (the trunk followed up its points).

    Each slab is ``step_m`` thick along unit ``up``, from ``start_m`` (a height along ``up``) to
    ``start_m + length_m``; its centre is the median of its points within ``reach_m`` (across
    ``up``) of the centre of the slab below (the first slab: of ``centre``, or all its points
    when that is None), so that a branch leaving the trunk does not pull it. With a ``guide``
    (another estimate of the trunk's axis), a centre that lands farther than ``leash_m`` from
    ``guide(height)`` is taken again around the guide instead: a branch that pulls one slab's
    centre, or hides the trunk there, does not lead the next slabs away along it. Slabs with
    fewer than ``min_points`` such points are skipped.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
    up : ndarray, shape (3,)
        The direction the slabs are stacked along (normalised here).
    start_m, length_m, step_m, reach_m : float
        In the units of ``points``.
    centre : ndarray, shape (3,), optional
        Where the first slab's search is centred.
    guide : callable, optional
        ``guide(height)`` -> a point (3,) on the guiding axis; ``height`` is the slab's middle,
        measured from ``start_m``.
    leash_m : float
        See ``guide``.
    min_points : int

    Returns
    -------
    lows : ndarray, shape (K,)
        The bottoms of the slabs that gave a centre, measured from ``start_m`` (their middles
        lie ``step_m / 2`` higher).
    centres : ndarray, shape (K, 3)
        Their centres across ``up`` (the component along ``up`` is zero).
    """
    points = np.asarray(points, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    along = points @ up
    heights = along - start_m
    # one cut to the heights the slabs span, then each slab from it: fewer passes over a large cloud
    spanned = (heights >= -step_m) & (heights < length_m + step_m)
    heights, lateral = heights[spanned], points[spanned] - np.outer(along[spanned], up)
    found_lows, found_centres = [], []
    previous = None if centre is None else _across(np.asarray(centre, dtype=np.float64), up)
    for low in np.arange(0.0, length_m, step_m):
        slab = (heights >= low) & (heights < low + step_m)
        found = _slab_median(lateral, slab, previous, reach_m, min_points)
        if found is not None and guide is not None:
            guided = _across(np.asarray(guide(low + step_m / 2), dtype=np.float64), up)
            if np.linalg.norm(found - guided) > leash_m:
                found = _slab_median(lateral, slab, guided, reach_m, min_points)
        if found is None:
            continue
        previous = found
        found_lows.append(low)
        found_centres.append(found)
    return np.asarray(found_lows), np.asarray(found_centres).reshape(-1, 3)


def _slab_median(
    lateral: np.ndarray, slab: np.ndarray, search: np.ndarray | None, reach: float, min_points: int
) -> np.ndarray | None:
    """The median of the slab's points within ``reach`` of ``search`` (all of them without one),
    None with fewer than ``min_points``."""
    if search is not None:
        slab = slab & (np.linalg.norm(lateral - search, axis=1) <= reach)
    return np.median(lateral[slab], axis=0) if slab.sum() >= min_points else None


def _across(point: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The component of ``point`` across unit ``up``."""
    return point - (point @ up) * up


def trunk_axis(
    points: np.ndarray, up: np.ndarray, foot_height: float, config: TrunkAxisConfig = TrunkAxisConfig()
) -> np.ndarray | None:
    """Unit direction of the trunk's axis (pointing along ``up``), or None when too few slabs hold points.

    Slab by slab upward from the foot, the centre is the median of the slab's points within
    ``axis_radius_m`` of the centre below it (:func:`slab_centres`: a branch leaving the trunk
    does not pull it); a line through the centres is the axis.
    """
    lows, lateral = slab_centres(
        points,
        up,
        start_m=foot_height,
        length_m=config.axis_length_m,
        step_m=config.axis_step_m,
        reach_m=config.axis_radius_m,
    )
    if len(lows) < 3:
        return None
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    stacked = lateral + np.outer(foot_height + lows + config.axis_step_m / 2, up)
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
