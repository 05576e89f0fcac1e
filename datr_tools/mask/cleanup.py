"""Stage 5: clean-up that keeps 1-2 px branches.

No morphological opening (it would erase every branch thinner than its structuring element).
Instead:

1. edge peeling: stereo block matching "fattens" branches — background pixels next to a
   nearer edge get the edge's depth, so every earlier stage keeps them. A mask boundary pixel
   whose colour continues the background (within ``peel_colour_difference`` Lab units of an
   outside 8-neighbour: no image edge between them) is peeled, layer by layer, at most
   ``max_edge_bleed_px`` layers (in pixels of the full 1920x1200 sensor, scaled to the frame).
   A branch pixel differs from the background beside it, so even a 1 px branch stays;
2. the connected component holding the target trunk is the tree; other components are kept
   when they lie within ``max_gap_m`` of the tree (a branch broken by missing depth), grown
   repeatedly so that chains of fragments stay attached; everything else is dropped;
3. small enclosed holes (stereo dropouts inside the trunk) are filled.

Sizes are in metres at the tree's distance (or sensor pixels), so the same configuration
serves every resolution.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from datr_tools.config import Config
from datr_tools.mask.stage import StageResult


@dataclass(frozen=True)
class CleanupConfig(Config):
    """Parameters of the clean-up.

    Attributes
    ----------
    max_edge_bleed_px : float
        Most layers peeled off the mask boundary, in pixels of the full 1920x1200 sensor (the
        stereo matcher's edge fattening); 0 disables peeling.
    peel_colour_difference : float
        A boundary pixel is peeled when its Lab colour is within this of an outside neighbour's
        and that neighbour lies at least ``peel_far_ratio`` times farther (or has no depth).
    peel_far_ratio : float
    max_gap_m : float
        Components within this distance of the tree (metres at the tree's distance) are kept.
    max_hole_area_cm2 : float
        Enclosed background holes up to this area (cm² at the tree's distance) are filled.
    max_growth_rounds : int
        How many times the tree may absorb nearby components (chains of fragments).
    trunk_box_m : float
        The tree is the component with the most pixels in a square this big above the trunk base.
    enabled : bool
        False passes the mask through (for ablations).
    """

    max_edge_bleed_px: float = 6.0
    peel_colour_difference: float = 12.0
    peel_far_ratio: float = 1.3
    max_gap_m: float = 0.06
    max_hole_area_cm2: float = 4.0
    max_growth_rounds: int = 4
    trunk_box_m: float = 0.3
    enabled: bool = True


# The smallest cost per pixel of axis-wise travel in OpenCV's 3x3 L2 distance transform.
CHAMFER_AXIS_STEP = 0.955


def _chamfer_reach(max_gap_px: float) -> int:
    """Rows (or columns) a chamfer path no longer than ``max_gap_px`` can span, with a margin."""
    return int(max_gap_px / CHAMFER_AXIS_STEP) + 2


def _bounding_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(top, left, bottom, right) of a mask's pixels, exclusive ends; None when it is empty."""
    import cv2

    left, top, width, height = cv2.boundingRect(np.ascontiguousarray(mask, dtype=np.uint8))
    return None if width == 0 else (top, left, top + height, left + width)


def labels_within_gap(labels: np.ndarray, seeds: np.ndarray, max_gap_px: float) -> np.ndarray:
    """Which labels have a pixel within ``max_gap_px`` of a pixel whose label is a seed.

    Distances are OpenCV's 3x3 chamfer L2 transform.

    Parameters
    ----------
    labels : ndarray of int, shape (H, W)
        Labels 0..K-1 of the pixels.
    seeds : ndarray of bool, shape (K,)
    max_gap_px : float

    Returns
    -------
    ndarray of bool, shape (K,)
    """
    import cv2

    distance = cv2.distanceTransform((~seeds[labels]).view(np.uint8), cv2.DIST_L2, 3)
    return np.bincount(labels[distance <= max_gap_px], minlength=len(seeds)) > 0


def attached_components(
    mask: np.ndarray,
    seed_pixel: tuple[int, int],
    max_gap_px: float,
    max_rounds: int,
    seed_box_px: int,
) -> tuple[np.ndarray, dict]:
    """The tree's connected component and the components within a gap of it.

    The tree's component is the one with the most pixels in the ``seed_box_px`` square just
    above and around ``seed_pixel`` (the trunk base); the largest one when that box is empty.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    seed_pixel : (row, column)
        The trunk base.
    max_gap_px : float
        Largest gap (pixels) between the tree and a component that still belongs to it.
    max_rounds : int
        Growth rounds.

    Returns
    -------
    kept : ndarray of bool, shape (H, W)
    info : dict
        Components found, kept, and growth rounds used.
    """
    import cv2

    box = _bounding_box(mask)
    if box is None:
        return mask.copy(), {"components": 0, "kept_components": 0, "growth_rounds": 0}
    # Every component and every distance that matters lies inside the mask's bounding box.
    top, left, bottom, right = box
    crop = mask[top:bottom, left:right]
    count, labels, stats, _ = cv2.connectedComponentsWithStats(crop.astype(np.uint8), connectivity=8)
    row, col = seed_pixel[0] - top, seed_pixel[1] - left
    seed_window = labels[
        max(0, row - seed_box_px) : max(0, row + 1), max(0, col - seed_box_px // 2) : max(0, col + seed_box_px // 2 + 1)
    ]
    in_box = np.bincount(seed_window.ravel(), minlength=count)
    in_box[0] = 0
    keep = np.zeros(count, dtype=bool)
    keep[int(np.argmax(in_box)) if in_box.any() else int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) + 1] = True
    # Round k only needs the distances to the components added in round k - 1 (those within the
    # gap of earlier ones are kept already), and a path of length <= max_gap_px stays within
    # ``reach`` of them: each round works in their bounding box grown by it.
    reach = _chamfer_reach(max_gap_px)
    added = keep.copy()
    rounds = 0
    for rounds in range(1, max_rounds + 1):  # noqa: B007 - the last round's number is reported below
        labels_added = np.nonzero(added)[0]
        first_row = max(0, int(stats[labels_added, cv2.CC_STAT_TOP].min()) - reach)
        first_col = max(0, int(stats[labels_added, cv2.CC_STAT_LEFT].min()) - reach)
        end_row = int((stats[labels_added, cv2.CC_STAT_TOP] + stats[labels_added, cv2.CC_STAT_HEIGHT]).max()) + reach
        end_col = int((stats[labels_added, cv2.CC_STAT_LEFT] + stats[labels_added, cv2.CC_STAT_WIDTH]).max()) + reach
        region = labels[first_row:end_row, first_col:end_col]
        near = labels_within_gap(region, added, max_gap_px) & ~keep
        near[0] = False
        if not near.any():
            break
        keep |= near
        added = near
    keep[0] = False
    kept = np.zeros(mask.shape, dtype=bool)
    kept[top : top + crop.shape[0], left : left + crop.shape[1]] = keep[labels]
    return kept, {"components": int(count - 1), "kept_components": int(keep.sum()), "growth_rounds": rounds}


def fill_small_holes(mask: np.ndarray, max_hole_px: int) -> np.ndarray:
    """Fill background regions (4-connected) of at most ``max_hole_px`` that do not touch the border."""
    import cv2

    box = _bounding_box(mask)
    if box is None:
        return mask.copy()
    # Background beyond the mask's bounding box touches the border, and so does every region
    # reaching the box's edge: the holes lie inside the box.
    top, left, bottom, right = box
    crop = mask[top:bottom, left:right]
    _count, labels, stats, _ = cv2.connectedComponentsWithStats((~crop).view(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    small = stats[:, cv2.CC_STAT_AREA] <= max_hole_px
    small[0] = False
    small[border] = False
    filled = mask.copy()
    filled[top:bottom, left:right] |= small[labels]
    return filled


def peel_bleeding(
    mask: np.ndarray,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    layers: int,
    max_difference: float,
    far_ratio: float,
) -> np.ndarray:
    """Peel mask boundary pixels that continue the background's colour (see the module notes).

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    rgb : ndarray, shape (H, W, 3), uint8
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    layers : int
        Most boundary layers removed.
    max_difference : float
        Largest Lab colour difference to an outside 8-neighbour for a pixel to be peeled.
    far_ratio : float
        The outside neighbour must be at least this many times farther (or have no depth):
        only a depth edge onto a far background can have been fattened.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    import cv2

    mask = np.asarray(mask, dtype=bool)
    if layers <= 0 or not mask.any():
        return mask.copy()
    # Work inside the mask's bounding box (plus the pixels just outside it), padded by one so
    # that every neighbour exists.
    box = _bounding_box(mask)
    assert box is not None  # the mask has pixels (checked above)
    top, left, bottom, right = box
    top, left = max(top - 1, 0), max(left - 1, 0)
    bottom, right = min(bottom + 1, mask.shape[0]), min(right + 1, mask.shape[1])
    window = np.pad(mask[top:bottom, left:right], 1)
    in_image = np.pad(np.ones((bottom - top, right - left), bool), 1)
    # Lab is converted to float only where it is compared; beyond the image is no evidence of bleeding.
    lab = np.pad(
        cv2.cvtColor(np.ascontiguousarray(rgb[top:bottom, left:right]), cv2.COLOR_RGB2Lab), ((1, 1), (1, 1), (0, 0))
    )
    inside = depth_m[top:bottom, left:right]
    depth = np.pad(np.where(np.isfinite(inside), inside, np.inf).astype(np.float32), 1, constant_values=np.inf)
    boundary = window & ~cv2.erode(window.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    _peel_layers(window, in_image, lab, depth, np.flatnonzero(boundary), layers, max_difference, far_ratio)
    peeled = mask.copy()
    peeled[top:bottom, left:right] = window[1:-1, 1:-1]
    return peeled


def _peel_layers(
    window: np.ndarray,
    in_image: np.ndarray,
    lab: np.ndarray,
    depth: np.ndarray,
    at: np.ndarray,
    layers: int,
    max_difference: float,
    far_ratio: float,
) -> None:
    """Peel ``window`` (a padded box of the mask, changed in place, its ``depth`` too) layer by
    layer from the pixels ``at`` (flat indices): layer 1 tests the boundary; a pixel can only
    become peelable once a neighbour was peeled, so each later layer tests just the mask pixels
    beside the previous layer's peeled ones."""
    from datr_tools.mask.sky import lab_from_opencv

    width = window.shape[1]
    # Flat indices into the padded box: a neighbour is one addition away.
    steps = np.array(
        [dr * width + dc for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))]
    )
    window_flat, depth_flat, in_image_flat, lab_flat = (
        window.ravel(),
        depth.ravel(),
        in_image.ravel(),
        lab.reshape(-1, 3),
    )
    for _ in range(layers):
        colour, far_limit = lab_from_opencv(lab_flat[at]), far_ratio * depth_flat[at]
        peel = np.zeros(len(at), dtype=bool)
        for step in steps:
            beside = at + step
            # an outside neighbour of similar colour lying far behind (peeled pixels count as far)
            test = ~window_flat[beside] & in_image_flat[beside] & (depth_flat[beside] >= far_limit) & ~peel
            test[test] = ((colour[test] - lab_from_opencv(lab_flat[beside[test]])) ** 2).sum(
                axis=1
            ) <= max_difference**2
            peel |= test
        if not peel.any():
            return
        at = at[peel]
        window_flat[at] = False
        depth_flat[at] = np.inf
        next_to_peeled = np.zeros(window_flat.size, dtype=bool)
        next_to_peeled[(at[:, None] + steps).ravel()] = True
        at = np.flatnonzero(next_to_peeled & window_flat)


def clean_up(
    mask: np.ndarray,
    *,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    trunk_pixel: tuple[int, int],
    pixels_per_m: float,
    sensor_scale: float = 1.0,
    within: np.ndarray | None = None,
    config: CleanupConfig = CleanupConfig(),
    debug: bool = False,
) -> StageResult:
    """Keep the tree's connected components and fill small holes.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
        Mask after the previous stage.
    rgb : ndarray, shape (H, W, 3), uint8
        The colour image (for edge peeling).
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid (for edge peeling).
    trunk_pixel : (row, column)
        A pixel at the target trunk (from the neighbour stage).
    pixels_per_m : float
        Image scale at the tree's distance (fx / tree depth), to convert the metric sizes.
    sensor_scale : float
        Frame size relative to the 1920x1200 sensor (converts ``max_edge_bleed_px``).
    within : ndarray of bool, shape (H, W), optional
        Hole filling never adds pixels outside this mask (a frame's own prior mask).
    config : CleanupConfig
    debug : bool
        Also return the dropped components and the filled holes.

    Returns
    -------
    StageResult
    """
    mask = np.asarray(mask, dtype=bool)
    if not config.enabled:
        return StageResult("cleanup", mask, {"enabled": False})
    layers = int(round(config.max_edge_bleed_px * sensor_scale))
    peeled = peel_bleeding(mask, rgb, depth_m, layers, config.peel_colour_difference, config.peel_far_ratio)
    max_gap_px = config.max_gap_m * pixels_per_m
    max_hole_px = int(round(config.max_hole_area_cm2 * 1e-4 * pixels_per_m**2))
    attached, info = attached_components(
        peeled,
        trunk_pixel,
        max_gap_px,
        config.max_growth_rounds,
        seed_box_px=max(3, int(round(config.trunk_box_m * pixels_per_m))),
    )
    filled = fill_small_holes(attached, max_hole_px)
    if within is not None:
        filled &= within
    info = {
        "enabled": True,
        **info,
        "peel_layers": layers,
        "peeled_px": int((mask & ~peeled).sum()),
        "max_gap_px": float(max_gap_px),
        "max_hole_px": max_hole_px,
        "filled_px": int((filled & ~attached).sum()),
    }
    debug_images = (
        {"peeled": mask & ~peeled, "dropped": peeled & ~attached, "filled": filled & ~attached} if debug else None
    )
    return StageResult("cleanup", filled, info, debug_images)


def cleanup_stage(frame, mask: np.ndarray, config: CleanupConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`clean_up`
    around the target's trunk foot, within the frame's own mask when it has one."""
    target = frame.require("target", "cleanup").target
    result = clean_up(
        mask,
        rgb=frame.rgb,
        depth_m=frame.depth_m,
        trunk_pixel=(target.foot_row_px, target.column_px),
        pixels_per_m=frame.pixels_per_m,
        sensor_scale=frame.sensor_scale,
        within=frame.initial_mask if frame.prior else None,
        config=config,
        debug=frame.debug,
    )
    kept = drop_regions(result.mask, target.anchor_px, frame.measured.get("drop_px", ()))
    return replace(result, mask=kept, info={**result.info, "dropped_px": int((result.mask & ~kept).sum())})


def drop_regions(mask: np.ndarray, keep_px: tuple[int, int], drop_px: tuple[tuple[int, int], ...]) -> np.ndarray:
    """The mask without the regions a user clicked to drop.

    The mask is split between the target (``keep_px``, (row, column)) and each drop click ((x, y)
    pixels) by a watershed of its distance to the background (scikit-image): the split runs along
    the narrowest necks between them, where a neighbour's branch touches the tree. Clicks outside
    the mask drop nothing.

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    from scipy import ndimage
    from skimage.segmentation import watershed

    mask = np.asarray(mask, dtype=bool)
    drops = [(y, x) for x, y in drop_px if 0 <= y < mask.shape[0] and 0 <= x < mask.shape[1] and mask[y, x]]
    if not drops:
        return mask
    markers = np.zeros(mask.shape, np.int32)
    for row, col in drops:
        markers[row, col] = 2
    row, col = keep_px
    if mask[row, col]:
        markers[row, col] = 1
    regions = watershed(-ndimage.distance_transform_edt(mask), markers, mask=mask)
    return mask & (regions != 2)
