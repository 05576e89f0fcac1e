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

The shortest-path lengths also go to the learned refinement (:func:`ownership_grids`): how
much nearer the target trunk is than any other owner tells a sure cluster from a close call.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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


OWNERSHIP_SCALE_M = 1.0


def ownership_grids(label_image: np.ndarray, to_target_m: np.ndarray, to_other_m: np.ndarray) -> dict[str, np.ndarray]:
    """The refiner's view of cluster ownership, per working-grid cell (float32 images).

    Parameters
    ----------
    label_image : ndarray of int, shape (h, w)
        Cluster of each cell, -1 for cells without a cluster.
    to_target_m, to_other_m : ndarray, shape (K,)
        Shortest-path length of each cluster to the target trunk and to the nearest other owner
        (a neighbour trunk or an image border), inf where none reaches it.

    Returns
    -------
    dict
        ``target_margin``: (other - target) / ``OWNERSHIP_SCALE_M`` clipped to [-1, 1] (1 when only
        the target reaches the cluster, -1 when only another owner does, 0 without a cluster or
        an owner); ``target_path``: target path length / ``OWNERSHIP_SCALE_M`` clipped to [0, 2]
        (2 when the target does not reach it or the cell has no cluster).
    """
    with np.errstate(invalid="ignore"):
        margin = np.clip((to_other_m - to_target_m) / OWNERSHIP_SCALE_M, -1.0, 1.0)
    margin = np.where(np.isnan(margin), 0.0, margin)
    path = np.clip(to_target_m / OWNERSHIP_SCALE_M, 0.0, 2.0)
    has_cluster = label_image >= 0
    index = np.maximum(label_image, 0)
    return {
        "target_margin": np.where(has_cluster, margin[index], 0.0).astype(np.float32),
        "target_path": np.where(has_cluster, path[index], 2.0).astype(np.float32),
    }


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
        ``info``: clusters, kept clusters, their owners;
        ``products``: the :func:`ownership_grids` on the working grid (absent when the stage
        is disabled or finds too few pixels with depth).
    """
    import cv2
    from scipy.sparse.csgraph import dijkstra

    mask = np.asarray(mask, dtype=bool)
    depth_m = np.asarray(depth_m, dtype=np.float32)
    pixels_per_m = camera.fx / tree_depth_m
    block = max(1, int(round(pixels_per_m / config.working_px_per_m)))
    info: dict = {"enabled": config.enabled}
    if not (config.enabled and mask.any()) or target.target is None:
        return StageResult("neighbours", mask, info)
    target_column = target.target.column_px
    trunk_columns = [candidate.column_px for candidate in target.candidates]
    small_mask, small_depth = _pool(mask, depth_m, block)
    metres_per_cell = block / pixels_per_m
    wires = (
        wire_mask(small_mask, metres_per_cell, config=config)
        if config.remove_wires
        else np.zeros(small_mask.shape, bool)
    )
    small_mask &= ~wires
    rows, cols = np.nonzero(small_mask & np.isfinite(small_depth))
    if rows.size < 2:
        return StageResult("neighbours", mask, {**info, "clusters": 0})
    features = np.stack([cols * metres_per_cell, rows * metres_per_cell, small_depth[rows, cols]], axis=1).astype(
        np.float64
    )
    spacing = np.array([config.cluster_spacing_m, config.cluster_spacing_m, config.cluster_depth_spacing_m])
    start = _grid_centres(features, spacing)
    centres, labels = kmeans(features, start, config.kmeans_iterations)
    n_clusters = len(centres)
    label_image = np.full(small_mask.shape, -1, dtype=np.int64)
    label_image[rows, cols] = labels
    max_gap_px = int(round(config.max_occlusion_gap_m / metres_per_cell))
    graph = _cluster_graph(label_image, small_depth, centres, config.max_depth_step_m, max_gap_px, wires)

    # Trunk seeds: clusters of the lowest band near each trunk column; border seeds: clusters on
    # the left/right image edge. Each group gets its own shortest-path distances.
    groups: list[tuple[str, np.ndarray]] = []
    score_rows = []
    trunk_half_width = max(1, int(round(0.5 * config.seed_width_m * pixels_per_m / block)))
    for index, candidate in enumerate(target.candidates):
        c = candidate.column_px // block
        seeds = label_image[candidate.top_row_px // block :, max(0, c - trunk_half_width) : c + trunk_half_width + 1]
        seeds = np.unique(seeds[seeds >= 0])
        groups.append(("target" if index == target.index else "neighbour", seeds))
        score_rows.append(
            dijkstra(graph, directed=False, indices=seeds, min_only=True) if len(seeds) else np.full(n_clusters, np.inf)
        )
    for edge in (label_image[:, 0], label_image[:, -1]):
        seeds = np.unique(edge[edge >= 0])
        groups.append(("border", seeds))
        score_rows.append(
            dijkstra(graph, directed=False, indices=seeds, min_only=True) + config.border_seed_distance_m
            if len(seeds)
            else np.full(n_clusters, np.inf)
        )
    scores = np.stack(score_rows)
    is_target = np.array([kind == "target" for kind, _ in groups])
    products = ownership_grids(label_image, scores[is_target].min(axis=0), scores[~is_target].min(axis=0))
    reached = np.isfinite(scores.min(axis=0))
    owner = np.where(reached, np.argmin(scores, axis=0), -1)
    keep_cluster = np.zeros(n_clusters, dtype=bool)
    keep_cluster[reached] = [groups[g][0] == "target" for g in owner[reached]]

    unreached = ~reached
    if unreached.any():
        centre_cols = centres[unreached, 0] / metres_per_cell * block
        nearest_trunk = np.array(trunk_columns)[
            np.argmin(np.abs(centre_cols[:, None] - np.array(trunk_columns)[None]), axis=1)
        ]
        lateral = np.abs(centre_cols - target_column) * centres[unreached, 2] / camera.fx
        keep_cluster[unreached] = (nearest_trunk == target_column) & (lateral <= config.max_lateral_offset_m)

    kept_small = np.zeros(small_mask.shape, dtype=bool)
    kept_small[rows, cols] = keep_cluster[labels]
    has_depth_small = np.zeros(small_mask.shape, dtype=bool)
    has_depth_small[rows, cols] = True
    without_depth = small_mask & ~has_depth_small
    if without_depth.any():
        # A block without depth follows the nearest block with depth (cv2 numbers the zero pixels
        # of its input 1..N in raster order, the order of np.nonzero).
        gap, nearest = cv2.distanceTransformWithLabels(
            (~has_depth_small).astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
        )
        lookup = np.concatenate([[False], keep_cluster[labels]])
        within_reach = (gap * metres_per_cell <= config.max_depthless_reach_m) | trust_depthless
        kept_small[without_depth] = lookup[nearest[without_depth]] & within_reach[without_depth]
    height, width = mask.shape
    kept = np.repeat(np.repeat(kept_small, block, axis=0), block, axis=1)[:height, :width]
    info.update(
        {
            "wire_px": int(wires.sum() * block * block),
            "clusters": int(n_clusters),
            "kept_clusters": int(keep_cluster.sum()),
            "working_block_px": block,
            "unreached_clusters": int(unreached.sum()),
            "clusters_by_owner": {
                kind: int(sum(1 for g in owner[reached] if groups[g][0] == kind))
                for kind in ("target", "neighbour", "border")
            },
        }
    )
    if debug:
        owner_kind = np.array(
            [{"target": 1, "neighbour": 2, "border": 3}[groups[g][0]] if g >= 0 else 0 for g in owner]
        )
        owner_image = np.where(label_image >= 0, owner_kind[np.maximum(label_image, 0)], -1)
        debug_images = {
            "cluster_labels": label_image,
            "cluster_owner": owner_image,
            "cluster_kept": kept_small,
            "wires": wires,
        }
    else:
        debug_images = None
    return StageResult("neighbours", mask & kept, info, debug_images, products)


def neighbours_stage(frame, mask: np.ndarray, config: NeighbourFilterConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`neighbour_filter`
    around the target stage's trunks; ``products``: ``ownership`` (:func:`ownership_grids`, for the refiner)."""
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
    return replace(result, products={"ownership": result.products} if result.products else {})
