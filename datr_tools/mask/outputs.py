"""The multi-modal inputs of reconstruction, made from a tree mask.

- masked RGB on white (the object-centric image) and as RGBA (alpha = mask);
- colourised depth: the masked depth through matplotlib's ``jet`` colour map, as in DATR's
  released ``*_colored_depth.png``: near = blue, far = red, linear in metres between the 1st
  and 99th percentile of the tree's depth (or a given range); mask pixels without depth take the
  depth of the nearest pixel with depth; the background is ``jet(0)`` (dark blue) with alpha 0;
- the partial cloud: the masked pixels with valid depth, unprojected (camera frame, metres).
"""

from __future__ import annotations

import numpy as np


def _alpha(mask: np.ndarray) -> np.ndarray:
    """(H, W) uint8: 255 on the mask, 0 elsewhere."""
    return np.ascontiguousarray(mask, dtype=bool).view(np.uint8) * np.uint8(255)


def masked_rgb_on_white(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8: the tree's colours, white elsewhere."""
    import cv2

    # OR with 255 off the mask, 0 on it: cv2's bitwise ops are ten times faster than np.where here.
    return cv2.bitwise_or(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.merge([cv2.bitwise_not(_alpha(mask))] * 3))


def masked_rgba(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H, W, 4) uint8: RGB with alpha 255 on the tree and 0 elsewhere (RGB kept everywhere)."""
    import cv2

    return cv2.merge([*cv2.split(np.ascontiguousarray(rgb, dtype=np.uint8)), _alpha(mask)])


def fill_depth_from_nearest(depth_m: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Depth on every mask pixel: pixels without depth take the nearest masked pixel with depth.

    Returns float32 (H, W), NaN outside the mask (and everywhere when no mask pixel has depth).
    """
    import cv2

    mask = np.asarray(mask, dtype=bool)
    with_depth = mask & np.isfinite(depth_m)
    filled = np.full(mask.shape, np.nan, dtype=np.float32)
    if not with_depth.any():
        return filled
    filled[with_depth] = depth_m[with_depth]
    missing = mask & ~with_depth
    if missing.any():
        _, nearest = cv2.distanceTransformWithLabels(
            (~with_depth).view(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL
        )
        # DIST_LABEL_PIXEL numbers the zero pixels 1..N in raster order, the order of np.nonzero.
        values = np.concatenate([[np.nan], depth_m[with_depth]]).astype(np.float32)
        filled[missing] = values[nearest[missing]]
    return filled


def colourise_depth(depth_m: np.ndarray, mask: np.ndarray, *, depth_range_m: tuple[float, float] | None = None):
    """The masked depth as a colour image (see the module notes for the colour map).

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    mask : ndarray of bool, shape (H, W)
    depth_range_m : (near, far), optional
        Depths mapped to the two ends of the colour map; the tree's 1st-99th percentile by default.

    Returns
    -------
    rgba : ndarray, shape (H, W, 4), uint8
        Colourised depth with alpha = mask.
    depth_range_m : (float, float)
        The range used.
    """
    import cv2
    from matplotlib import colormaps

    filled = fill_depth_from_nearest(depth_m, mask)
    inside = np.isfinite(filled)
    if depth_range_m is None:
        if inside.any():
            near, far = (float(v) for v in np.quantile(filled[inside], [0.01, 0.99]))
        else:
            near, far = 0.0, 1.0
    else:
        near, far = (float(v) for v in depth_range_m)
    far = max(far, near + 1e-3)
    table = (colormaps["jet"](np.linspace(0.0, 1.0, 256)) * 255).round().astype(np.uint8)
    index = np.zeros(mask.shape, dtype=np.uint8)
    index[inside] = np.clip(np.rint((filled[inside] - near) / (far - near) * 255), 0, 255).astype(np.uint8)
    # cv2.LUT looks up each channel in its own column of the table: an order faster than fancy indexing.
    rgba = cv2.LUT(cv2.merge([index] * 4), table.reshape(256, 1, 4))
    rgba[..., 3] = _alpha(inside)
    return rgba, (near, far)
