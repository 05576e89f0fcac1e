"""Stage 1: distance filter on metric depth.

Pixels whose depth lies beyond the tree (the far row, the orchard behind) are dropped. The
threshold is the depth of the central tree plus a margin: the tree's depth is the peak of the
depth histogram of the central image columns (where the target tree stands), so it adapts to
the robot's distance from the row. Pixels without valid depth are kept by default: ZED depth
is missing on thin branches and in the sky, and the sky stage decides those pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.mask.stage import StageResult


@dataclass(frozen=True)
class DistanceFilterConfig(Config):
    """Parameters of the distance filter.

    Attributes
    ----------
    max_depth_m : float or None
        Keep pixels nearer than this. None: the central tree's depth plus ``tree_depth_margin_m``.
    min_depth_m : float
        Drop pixels nearer than this (spurious stereo matches right in front of the lens).
    tree_depth_margin_m : float
        How far behind the central tree's depth peak the tree may still reach.
    central_band_fraction : float
        Width of the central column band (fraction of the image width) whose depths give the
        tree's depth.
    histogram_bin_m : float
        Bin width of the depth histogram.
    keep_invalid_depth : bool
        Keep pixels without valid depth (True), or drop them.
    enabled : bool
        False passes the mask through (for ablations).
    """

    max_depth_m: float | None = None
    min_depth_m: float = 0.3
    tree_depth_margin_m: float = 0.8
    central_band_fraction: float = 0.3
    histogram_bin_m: float = 0.05
    keep_invalid_depth: bool = True
    enabled: bool = True

    def __post_init__(self):
        check_range(self, "max_depth_m", low=0, low_open=True)
        check_range(self, "min_depth_m", low=0)
        check_range(self, "tree_depth_margin_m", low=0)
        check_range(self, "central_band_fraction", low=0, high=1, low_open=True)
        check_range(self, "histogram_bin_m", low=0, low_open=True)


def central_tree_depth(depth_m: np.ndarray, mask: np.ndarray, *, config: DistanceFilterConfig) -> float:
    """Depth of the central tree: the peak of the depth histogram in the central column band.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    mask : ndarray of bool, shape (H, W)
        Pixels that may belong to the tree.

    Returns
    -------
    float
        Depth in metres (the centre of the fullest histogram bin, refined by the median of the
        depths within one bin of it).
    """
    width = depth_m.shape[1]
    half_band = max(1, int(round(width * config.central_band_fraction / 2)))
    centre = width // 2
    band = depth_m[:, centre - half_band : centre + half_band]
    band_mask = mask[:, centre - half_band : centre + half_band]
    values = band[band_mask & np.isfinite(band) & (band >= config.min_depth_m)]
    if values.size == 0:
        raise DatrInputError("no valid depth in the central image columns: cannot place the tree")
    edges = np.arange(values.min(), values.max() + 2 * config.histogram_bin_m, config.histogram_bin_m)
    counts, edges = np.histogram(values, bins=edges)
    peak = int(np.argmax(counts))
    near_peak = values[(values >= edges[max(peak - 1, 0)]) & (values < edges[min(peak + 2, len(edges) - 1)])]
    return float(np.median(near_peak))


def distance_filter(
    depth_m: np.ndarray, mask: np.ndarray, *, config: DistanceFilterConfig = DistanceFilterConfig(), debug: bool = False
) -> StageResult:
    """Drop pixels beyond the tree's depth (and nearer than ``min_depth_m``).

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Metric depth in metres, NaN where invalid.
    mask : ndarray of bool, shape (H, W)
        Input mask (all True for a raw frame, or a prior mask).
    config : DistanceFilterConfig
    debug : bool
        Also return the depth band image.

    Returns
    -------
    StageResult
        ``info``: ``tree_depth_m`` (None when a fixed threshold was given and no tree depth was
        needed), ``max_depth_m`` and ``min_depth_m`` used.
    """
    depth_m = np.asarray(depth_m, dtype=np.float32)
    mask = np.asarray(mask, dtype=bool)
    tree_depth = central_tree_depth(depth_m, mask, config=config)
    if not config.enabled:
        return StageResult("distance", mask, {"enabled": False, "tree_depth_m": tree_depth})
    max_depth = config.max_depth_m if config.max_depth_m is not None else tree_depth + config.tree_depth_margin_m
    valid = np.isfinite(depth_m)
    with np.errstate(invalid="ignore"):
        in_range = (depth_m >= config.min_depth_m) & (depth_m <= max_depth)
    keep = in_range | (~valid if config.keep_invalid_depth else False)
    info = {
        "enabled": True,
        "tree_depth_m": tree_depth,
        "max_depth_m": float(max_depth),
        "min_depth_m": config.min_depth_m,
        "threshold_source": "given" if config.max_depth_m is not None else "central tree depth + margin",
    }
    debug_images = {"in_range": in_range, "invalid_depth": ~valid} if debug else None
    return StageResult("distance", mask & keep, info, debug_images)


def distance_stage(frame, mask: np.ndarray, config: DistanceFilterConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`distance_filter`
    on the frame's depth; ``products``: ``tree_depth_m`` (the central tree's depth, metres)."""
    result = distance_filter(frame.depth_m, mask, config=config, debug=frame.debug)
    return replace(result, products={"tree_depth_m": result.info["tree_depth_m"]})
