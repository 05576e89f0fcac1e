"""Where a tree stands in its cloud: the foot of its trunk, the trunk's axis, which end is the base.

Stereo clouds carry strays: small clusters of wrong depth below and behind the trunk's foot and
behind thin branches. Taking the lowest point as the base lets one of them move the base (and
with it every height, the trunk diameter at 30 cm first). Here the base is the foot of the
**main structure** — the clusters (points chained by gaps under ``gap_m``) that hold at least
``min_fraction`` of the points, or the largest — and the up direction can be refined to the
axis of the trunk above it. Which end of an axis is the base is judged from the crown: branches
spread wide at the top, the trunk stands alone at the bottom.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.spatial import cKDTree

from datr_tools.skeleton.neighbours import components


@dataclass(frozen=True)
class TrunkAxisConfig:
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
    end_fraction : float
        Share of the tree's height at each end compared to tell the base from the crown.
    """

    gap_m: float = 0.03
    min_fraction: float = 0.02
    axis_length_m: float = 0.5
    axis_step_m: float = 0.05
    axis_radius_m: float = 0.08
    max_refine_deg: float = 30.0
    end_fraction: float = 0.2


def main_structure(points: np.ndarray, config: TrunkAxisConfig = TrunkAxisConfig()) -> np.ndarray:
    """Boolean (N,): the points of the clusters that make up the tree, strays left out.

    Clusters are the points linked by gaps under ``gap_m`` (every pair that close, not only
    nearest neighbours, so that a dense cloud links across a gap as a sparse one does), found
    on cells of a third of the gap; a cluster's size is its share of the points.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 3:
        return np.ones(len(points), bool)
    cell = config.gap_m / 3
    keys, inverse = np.unique(np.floor(points / cell).astype(np.int64), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    centres = (keys + 0.5) * cell
    # cell centres within the gap plus a cell diagonal hold points within about the gap
    pairs = cKDTree(centres).query_pairs(config.gap_m + cell * np.sqrt(3) / 2, output_type="ndarray")
    graph = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(keys), len(keys)))
    labels = components(graph)[inverse]
    counts = np.bincount(labels)
    keep = (counts >= config.min_fraction * len(points)) | (counts == counts.max())
    return keep[labels]


def trunk_foot(points: np.ndarray, up: np.ndarray, config: TrunkAxisConfig = TrunkAxisConfig()) -> tuple[float, np.ndarray]:
    """Height (along ``up``) of the trunk's foot and the points kept: the main structure and
    whatever is not below its foot (points below the foot of a tree are strays).

    Returns
    -------
    foot_height : float
        The lowest height of the main structure, in the units of ``points`` along unit ``up``.
    keep : ndarray of bool, shape (N,)
    """
    points = np.asarray(points, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    heights = points @ up
    main = main_structure(points, config)
    foot = float(heights[main].min())
    return foot, heights >= foot


def trunk_axis(points: np.ndarray, up: np.ndarray, foot_height: float, config: TrunkAxisConfig = TrunkAxisConfig()) -> np.ndarray | None:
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
    centres = np.asarray(centres)
    direction = np.linalg.svd(centres - centres.mean(axis=0), full_matrices=False)[2][0]
    direction = direction if direction @ up > 0 else -direction
    if np.degrees(np.arccos(np.clip(direction @ up, -1, 1))) > config.max_refine_deg:
        return None
    return direction


def base_end_evidence(points: np.ndarray, axis: np.ndarray, config: TrunkAxisConfig = TrunkAxisConfig()) -> tuple[float, str]:
    """How strongly the low end of ``axis`` looks like the tree's base rather than its crown.

    Compares the lateral spread (90th percentile of the distance from the end's own median
    line) of the main structure's points in the lowest and the highest ``end_fraction`` of its
    height: the crown spreads, the trunk does not.

    Returns
    -------
    score : float
        log2(spread at the high end / spread at the low end): positive when the low end is the
        base; |score| < 1 is weak evidence.
    description : str
    """
    points = np.asarray(points, dtype=np.float64)
    axis = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    points = points[main_structure(points, config)]
    heights = points @ axis
    low, high = heights.min(), heights.max()
    span = config.end_fraction * (high - low)
    spreads = []
    for end in (heights <= low + span, heights >= high - span):
        lateral = points[end] - np.outer(heights[end], axis)
        spreads.append(float(np.percentile(np.linalg.norm(lateral - np.median(lateral, axis=0), axis=1), 90)) if end.sum() >= 5 else 0.0)
    score = float(np.log2(max(spreads[1], 1e-4) / max(spreads[0], 1e-4)))
    return score, f"spread {100 * spreads[0]:.0f} cm at the low end, {100 * spreads[1]:.0f} cm at the high end"
