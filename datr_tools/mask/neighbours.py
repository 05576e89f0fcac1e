"""Stage 4: neighbour removal by K-means clustering in image space (with depth).

Neighbouring trees of the same row stand at the same depth as the target, so the distance
filter keeps them, and their branches cross the target's in the image. The stage

1. works on a grid of about ``working_px_per_m`` pixels per metre at the tree's distance
   (a block is in the mask when any of its pixels is; its depth is the nearest one);
2. clusters the pixels with depth by K-means on (column, row, depth), all in metres at the
   tree's distance (:func:`datr_tools.mask.kmeans.kmeans`), started from a regular grid of
   ``cluster_spacing_m`` x ``cluster_spacing_m`` x ``cluster_depth_spacing_m`` cells, so K
   follows the size of the scene and the result is deterministic;
3. links clusters that touch in the image without a depth step larger than
   ``max_depth_step_m`` (branches crossing at different depths stay apart), or across a narrow
   gap filled by something nearer (an occluder), weighted by the distance between centroids;
4. gives every cluster to the trunk it reaches by the shortest path through the cluster graph
   (Dijkstra): the target stage's candidates (:mod:`datr_tools.mask.target`: the target, its
   neighbours' trunks, posts) seed it with their clusters in and above the ground band. The left
   and right image borders act as trunks too — for neighbours whose trunk is out of view —
   reached through ``border_seed_distance_m``. Clusters no trunk reaches are kept when the
   target trunk is the nearest sideways and within ``max_lateral_offset_m``;
5. keeps the target's clusters; pixels without depth follow the nearest pixel with depth when
   it lies within ``max_depthless_reach_m`` (farther ones are sky or beyond the stereo range).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.config import Config
from datr_tools.io.camera import Camera
from datr_tools.mask.kmeans import kmeans
from datr_tools.mask.stage import StageResult
from datr_tools.mask.target import TargetChoice


@dataclass(frozen=True)
class NeighbourFilterConfig(Config):
    """Parameters of the neighbour filter.

    Attributes
    ----------
    working_px_per_m : float
        Resolution of the clustering grid at the tree's distance (pixels per metre).
    cluster_spacing_m : float
        Spacing of the initial K-means centres across the image.
    cluster_depth_spacing_m : float
        Spacing of the initial centres in depth.
    kmeans_iterations : int
    max_depth_step_m : float
        Touching clusters are linked only where their pixels' depths differ by less than this.
    max_occlusion_gap_m : float
        Clusters also touch across a gap up to this wide when everything in the gap is nearer
        to the camera (a branch in front must not cut the trunk behind it in two); a branch
        crossing obliquely covers more than its diameter.
    border_seed_distance_m : float
        Path length from an out-of-view neighbour trunk to the image border.
    max_lateral_offset_m : float
        Clusters no trunk reaches are kept only within this sideways distance of the target trunk.
    max_depthless_reach_m : float
        Pixels without depth are kept only this close to a kept pixel with depth.
    seed_width_m : float
        A trunk's clusters are those within this width (metres at the tree's depth) around its
        column, from the top of its band down.
    remove_wires : bool
        Drop trellis wires first (:func:`wire_mask`): straight lines of thin pixels at least
        ``min_wire_length_m`` long and within ``max_wire_tilt_deg`` of the image rows; thin
        means at most ``max_wire_width_m`` wide, so trunks and branches crossing a wire stay;
        along a wire only runs at least ``min_wire_run_fraction`` x ``min_wire_length_m`` long go.
    enabled : bool
        False passes the mask through (for ablations).
    """

    working_px_per_m: float = 100.0
    cluster_spacing_m: float = 0.08
    cluster_depth_spacing_m: float = 0.06
    kmeans_iterations: int = 6
    max_depth_step_m: float = 0.06
    max_occlusion_gap_m: float = 0.08
    border_seed_distance_m: float = 1.0
    max_lateral_offset_m: float = 0.5
    max_depthless_reach_m: float = 0.01
    seed_width_m: float = 0.08
    remove_wires: bool = True
    min_wire_length_m: float = 0.8
    max_wire_tilt_deg: float = 4.0
    max_wire_width_m: float = 0.03
    min_wire_run_fraction: float = 0.1
    enabled: bool = True


def _pool(mask: np.ndarray, depth_m: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Block-pool a mask (any) and its depth (nearest valid masked depth)."""
    import cv2

    # Dilation / erosion anchored at a block's corner and read at the corners pools the blocks
    # (partial blocks at the far edges see only the image); cv2's morphology is several times
    # faster than numpy's strided reductions.
    kernel = np.ones((block, block), np.uint8)
    valid_depth = np.where(mask & np.isfinite(depth_m), depth_m, np.inf).astype(np.float32)
    small_depth = np.ascontiguousarray(
        cv2.erode(valid_depth, kernel, anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)[
            ::block, ::block
        ]
    )
    small_mask = cv2.dilate(
        np.ascontiguousarray(mask, dtype=bool).view(np.uint8),
        kernel,
        anchor=(0, 0),
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    )[::block, ::block].astype(bool)
    small_depth[~np.isfinite(small_depth)] = np.nan
    return small_mask, small_depth


def _grid_centres(features: np.ndarray, spacing: np.ndarray) -> np.ndarray:
    """Mean of the features in each occupied cell of a regular grid (the K-means start)."""
    cells = np.floor(features / spacing).astype(np.int64)
    cells -= cells.min(axis=0)
    # One integer per cell, in the cells' lexicographic order (a 1-D unique is several times faster).
    _, cell_index = np.unique(np.ravel_multi_index(cells.T, cells.max(axis=0) + 1), return_inverse=True)
    counts = np.bincount(cell_index)
    return np.stack(
        [np.bincount(cell_index, weights=features[:, k]) / counts for k in range(features.shape[1])], axis=1
    )


def wire_mask(
    mask: np.ndarray, metres_per_px: float, *, config: NeighbourFilterConfig = NeighbourFilterConfig()
) -> np.ndarray:
    """Pixels of trellis wires in a mask: thin, long, straight, nearly horizontal lines.

    Thin pixels (farther than ``max_wire_width_m`` / 2 from any thick structure's core) vote in
    a standard Hough transform restricted to lines within ``max_wire_tilt_deg`` of the image rows;
    lines with at least ``min_wire_length_m`` worth of votes are wires. Along each line only runs
    of thin pixels at least ``min_wire_run_fraction`` x ``min_wire_length_m`` long are dropped
    (short specks that happen to lie on the line stay).
    """
    import cv2

    width_px = config.max_wire_width_m / metres_per_px
    distance = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    thick = distance > max(1.0, width_px / 2)
    thin = mask & ~cv2.dilate(thick.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    length_px = max(3, int(round(config.min_wire_length_m / metres_per_px)))
    tilt = np.radians(config.max_wire_tilt_deg)
    lines = cv2.HoughLines(
        thin.astype(np.uint8) * 255,
        1,
        np.pi / 720,
        threshold=length_px,
        min_theta=np.pi / 2 - tilt,
        max_theta=np.pi / 2 + tilt,
    )
    if lines is None:
        return np.zeros(mask.shape, dtype=bool)
    along_lines = np.zeros(mask.shape, dtype=np.uint8)
    reach = 2 * max(mask.shape)
    for rho, theta in lines.reshape(-1, 2):
        x0, y0 = rho * np.cos(theta), rho * np.sin(theta)
        dx, dy = -np.sin(theta), np.cos(theta)
        cv2.line(
            along_lines,
            (int(round(x0 - reach * dx)), int(round(y0 - reach * dy))),
            (int(round(x0 + reach * dx)), int(round(y0 + reach * dy))),
            1,
            3,
        )
    candidate = (thin & along_lines.astype(bool)).astype(np.uint8)
    _count, labels, stats, _ = cv2.connectedComponentsWithStats(candidate, connectivity=8)
    long_runs = stats[:, cv2.CC_STAT_WIDTH] >= length_px * config.min_wire_run_fraction
    long_runs[0] = False
    return long_runs[labels]


def _offset_view(image: np.ndarray, dr: int, dc: int, span: tuple[int, int]) -> np.ndarray:
    """``image[r + dr, c + dc]`` over the pixels (r, c) whose partner at offset ``span`` exists.

    ``span`` = (rows, columns) with rows >= 0; the result has shape (H - rows, W - |columns|).
    """
    height, width = image.shape
    span_r, span_c = span
    first_col = max(0, -span_c) + dc
    return image[dr : dr + height - span_r, first_col : first_col + width - abs(span_c)]


def _cluster_graph(
    labels: np.ndarray,
    depth: np.ndarray,
    centres: np.ndarray,
    max_step: float,
    max_gap_px: int,
    removed: np.ndarray,
):
    """Sparse graph of clusters that touch without a depth step, weighted by centroid distance.

    Two pixels touch when they are 8-neighbours, or when they lie up to ``max_gap_px`` + 1 apart
    along a row, column or diagonal and every pixel between them is nearer to the camera (an
    occluder: a branch crossing in front must not cut the trunk behind it in two) or was
    ``removed`` (a trellis wire).
    """
    from scipy import sparse

    in_gap_depth = np.where(removed, -np.inf, np.where(np.isfinite(depth), depth, np.inf))
    height, width = labels.shape
    reach = max_gap_px + 2
    padded_gap_depth = np.pad(in_gap_depth, reach, constant_values=-np.inf)

    def touching(ur: int, uc: int) -> list[np.ndarray]:
        """Label pairs that touch along direction (ur, uc)."""
        pairs = []
        # farthest[r, c]: the largest gap depth between (r, c) and its partner, over the steps so far
        farthest = np.full(labels.shape, -np.inf)
        for step in range(1, max_gap_px + 2):
            span = (ur * step, uc * step)
            a, b = _offset_view(labels, 0, 0, span), _offset_view(labels, *span, span)
            da, db = _offset_view(depth, 0, 0, span), _offset_view(depth, *span, span)
            with np.errstate(invalid="ignore"):
                linked = (a >= 0) & (b >= 0) & (a != b) & (np.abs(da - db) <= max_step)
                if step > 1:
                    # every pixel between nearer than both ends: the farthest of them is
                    shift_r, shift_c = reach + ur * (step - 1), reach + uc * (step - 1)
                    np.maximum(
                        farthest, padded_gap_depth[shift_r : shift_r + height, shift_c : shift_c + width], out=farthest
                    )
                    linked &= _offset_view(farthest, 0, 0, span) < np.fmin(da, db) - max_step
            pairs.append(np.stack([a[linked], b[linked]], axis=1))
        return pairs

    directions = [touching(*d) for d in ((0, 1), (1, -1), (1, 0), (1, 1))]
    n = len(centres)
    # The distinct pairs as one integer each (a 1-D unique is several times faster than by rows).
    keys = np.unique(np.concatenate([pair[:, 0] * n + pair[:, 1] for direction in directions for pair in direction]))
    pairs = np.stack(np.divmod(keys, n), axis=1)
    weights = np.linalg.norm(centres[pairs[:, 0]] - centres[pairs[:, 1]], axis=1) + 1e-6
    graph = sparse.coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    return graph.maximum(graph.T)


def neighbour_filter(
    depth_m: np.ndarray,
    camera: Camera,
    mask: np.ndarray,
    tree_depth_m: float,
    target: TargetChoice,
    *,
    trust_depthless: bool = False,
    config: NeighbourFilterConfig = NeighbourFilterConfig(),
    debug: bool = False,
) -> StageResult:
    """Keep the target tree's K-means clusters; drop neighbouring trees (see the module notes).

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    camera : Camera
    mask : ndarray of bool, shape (H, W)
        Mask after the previous stage.
    tree_depth_m : float
        Depth of the target tree (metres).
    target : TargetChoice
        The target stage's candidates and choice: the trunks that own clusters.
    trust_depthless : bool
        Follow the nearest pixel with depth at any distance (the input is a prior mask that
        vouches for its pixels without depth), not only within ``max_depthless_reach_m``.
    config : NeighbourFilterConfig
    debug : bool
        Also return, on the working grid, the cluster labels (-1 outside the mask), each
        cluster's owner (0 unreached, 1 target, 2 neighbour trunk, 3 image border), the kept
        blocks and the wires.

    Returns
    -------
    StageResult
        ``info``: clusters, kept clusters, their owners.
    """
    mask = np.asarray(mask, dtype=bool)
    depth_m = np.asarray(depth_m, dtype=np.float32)
    pixels_per_m = camera.fx / tree_depth_m
    block = max(1, int(round(pixels_per_m / config.working_px_per_m)))
    info: dict = {"enabled": config.enabled}
    if not (config.enabled and mask.any()) or target.target is None:
        return StageResult("neighbours", mask, info)
    small_mask, small_depth = _pool(mask, depth_m, block)
    metres_per_cell = block / pixels_per_m
    wires = wire_mask(small_mask, metres_per_cell, config=config) if config.remove_wires else np.zeros_like(small_mask)
    small_mask &= ~wires
    clusters = _clusters(small_mask, small_depth, metres_per_cell, config)
    if clusters is None:
        return StageResult("neighbours", mask, {**info, "clusters": 0})
    label_image, centres = clusters
    graph = _cluster_graph(
        label_image,
        small_depth,
        centres,
        config.max_depth_step_m,
        int(round(config.max_occlusion_gap_m / metres_per_cell)),
        wires,
    )
    kinds = _owners(graph, label_image, target, block, pixels_per_m, config)
    keep_cluster = np.array([owner_kind == "target" for owner_kind in kinds], dtype=bool)
    unreached = np.array([owner_kind is None for owner_kind in kinds], dtype=bool)
    keep_cluster[unreached] = _kept_unreached(centres[unreached], target, metres_per_cell, block, camera.fx, config)
    kept_small = _kept_cells(label_image, keep_cluster, small_mask, metres_per_cell, trust_depthless, config)
    kept = np.repeat(np.repeat(kept_small, block, axis=0), block, axis=1)[: mask.shape[0], : mask.shape[1]]
    info.update(
        {
            "wire_px": int(wires.sum() * block * block),
            "clusters": len(centres),
            "kept_clusters": int(keep_cluster.sum()),
            "working_block_px": block,
            "unreached_clusters": int(unreached.sum()),
            "clusters_by_owner": {kind: kinds.count(kind) for kind in OWNER_KINDS},
        }
    )
    debug_images = _debug_images(label_image, kinds, kept_small, wires) if debug else None
    return StageResult("neighbours", mask & kept, info, debug_images)


OWNER_KINDS = ("target", "neighbour", "border")


def _clusters(small_mask: np.ndarray, small_depth: np.ndarray, metres_per_cell: float, config: NeighbourFilterConfig):
    """K-means clusters of the cells with depth: (label image, -1 off clusters; centres (K, 3) in
    metres), or None with fewer than two such cells."""
    rows, cols = np.nonzero(small_mask & np.isfinite(small_depth))
    if rows.size < 2:
        return None
    features = np.stack([cols * metres_per_cell, rows * metres_per_cell, small_depth[rows, cols]], axis=1)
    spacing = np.array([config.cluster_spacing_m, config.cluster_spacing_m, config.cluster_depth_spacing_m])
    centres, labels = kmeans(features.astype(np.float64), _grid_centres(features, spacing), config.kmeans_iterations)
    label_image = np.full(small_mask.shape, -1, dtype=np.int64)
    label_image[rows, cols] = labels
    return label_image, centres


def _owners(graph, label_image: np.ndarray, target: TargetChoice, block: int, pixels_per_m: float, config) -> list:
    """Each cluster's owner by the shortest path from the seeds: ``"target"``, ``"neighbour"``,
    ``"border"``, or None when nothing reaches it.

    Trunk seeds are the clusters in and above each candidate's ground band near its column;
    border seeds the clusters on the left and right image edges, ``border_seed_distance_m`` away.
    """
    from scipy.sparse.csgraph import dijkstra

    n_clusters = graph.shape[0]
    half = max(1, int(round(0.5 * config.seed_width_m * pixels_per_m / block)))
    groups: list[tuple[str, np.ndarray, float]] = []
    for index, candidate in enumerate(target.candidates):
        c = candidate.column_px // block
        seeds = label_image[candidate.top_row_px // block :, max(0, c - half) : c + half + 1]
        groups.append(("target" if index == target.index else "neighbour", np.unique(seeds[seeds >= 0]), 0.0))
    for edge in (label_image[:, 0], label_image[:, -1]):
        groups.append(("border", np.unique(edge[edge >= 0]), config.border_seed_distance_m))
    scores = np.stack(
        [
            dijkstra(graph, directed=False, indices=seeds, min_only=True) + extra
            if len(seeds)
            else np.full(n_clusters, np.inf)
            for _, seeds, extra in groups
        ]
    )
    reached = np.isfinite(scores.min(axis=0))
    owner = np.where(reached, np.argmin(scores, axis=0), -1)
    return [groups[g][0] if g >= 0 else None for g in owner]


def _kept_unreached(
    centres: np.ndarray, target: TargetChoice, metres_per_cell: float, block: int, fx: float, config
) -> np.ndarray:
    """Clusters no trunk reaches (``centres`` (K, 3) in metres of the working grid) are kept when the
    target is the trunk nearest them sideways and within ``max_lateral_offset_m`` of them."""
    assert target.target is not None, "a target is chosen before the neighbour stage"
    columns_px = centres[:, 0] / metres_per_cell * block
    trunks = np.array([candidate.column_px for candidate in target.candidates])
    nearest = trunks[np.argmin(np.abs(columns_px[:, None] - trunks[None]), axis=1)]
    lateral_m = np.abs(columns_px - target.target.column_px) * centres[:, 2] / fx
    return (nearest == target.target.column_px) & (lateral_m <= config.max_lateral_offset_m)


def _kept_cells(
    label_image: np.ndarray,
    keep_cluster: np.ndarray,
    small_mask: np.ndarray,
    metres_per_cell: float,
    trust_depthless: bool,
    config: NeighbourFilterConfig,
) -> np.ndarray:
    """The kept cells of the working grid: those of kept clusters, and a cell without depth where
    its nearest cell with depth is kept and lies within ``max_depthless_reach_m`` (any distance
    with ``trust_depthless``)."""
    import cv2

    has_depth = label_image >= 0
    kept = has_depth & keep_cluster[np.maximum(label_image, 0)]
    without_depth = small_mask & ~has_depth
    if without_depth.any():
        # cv2 numbers the zero pixels of its input 1..N in raster order, the order of np.nonzero
        gap, nearest = cv2.distanceTransformWithLabels(
            (~has_depth).astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
        )
        lookup = np.concatenate([[False], kept[has_depth]])
        within_reach = (gap * metres_per_cell <= config.max_depthless_reach_m) | trust_depthless
        kept[without_depth] = lookup[nearest[without_depth]] & within_reach[without_depth]
    return kept


def _debug_images(label_image, kinds, kept_small, wires) -> dict:
    """The working grid's clusters, their owners (0 unreached, 1 target, 2 neighbour trunk, 3 image
    border), the kept cells and the wires."""
    code = {None: 0, "target": 1, "neighbour": 2, "border": 3}
    owner_kind = np.array([code[kind] for kind in kinds])
    return {
        "cluster_labels": label_image,
        "cluster_owner": np.where(label_image >= 0, owner_kind[np.maximum(label_image, 0)], -1),
        "cluster_kept": kept_small,
        "wires": wires,
    }


def neighbours_stage(frame, mask: np.ndarray, config: NeighbourFilterConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`neighbour_filter`
    around the target stage's trunks."""
    result = neighbour_filter(
        frame.depth_m,
        frame.camera,
        mask,
        frame.tree_depth_m,
        frame.require("target", "neighbours"),
        trust_depthless=frame.prior,
        config=config,
        debug=frame.debug,
    )
    return result
