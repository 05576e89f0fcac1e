"""MM-Recon's inputs in the canonical frame: image crops, anchors, and (for training) targets.

Canonical frame: the camera frame divided by the median depth of the partial cloud, so that
it is scale-free and derived from the observation only (never from the ground truth).
Projection is scale-invariant, so canonical points project with the crop's intrinsics.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.recon.mmrecon.config import MMReconConfig


@dataclass(frozen=True)
class ModelInputs:
    """One view, ready for the network.

    Attributes
    ----------
    rgb, depth_color : ndarray, shape (H, W, 3), float32 in [0, 1]
        Masked RGB (black background) and colourised masked depth (the masking stage's
        :func:`~datr_tools.mask.outputs.colourise_depth`, made on the crop), cropped around the
        mask and resized.
    mask : ndarray, shape (H, W), bool
        The mask in the crop.
    intrinsics : ndarray, shape (4,), float32
        (fx, fy, cx, cy) of the crop in pixels.
    anchors : ndarray, shape (A, 3), float32
        Voxel-downsampled partial cloud, canonical frame (empty for ``rgb-only`` until lifted).
    depth_scale_m : float
        Metres per canonical unit (the partial cloud's median depth; 1 for ``rgb-only``).
    depth_ratio : ndarray, shape (H, W), float32
        Observed depth / ``depth_scale_m`` in the crop (0 where unknown); the RGB-only depth
        head's training target.
    """

    rgb: np.ndarray
    depth_color: np.ndarray
    mask: np.ndarray
    intrinsics: np.ndarray
    anchors: np.ndarray
    depth_scale_m: float
    depth_ratio: np.ndarray


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """One point per occupied voxel (the mean of its points), shape (M, 3), float32."""
    points = np.asarray(points, np.float64)
    if len(points) == 0:
        return np.zeros((0, 3), np.float32)
    keys = np.floor(points / voxel).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse, points)
    return (sums / counts[:, None]).astype(np.float32)


def _crop_box(mask: np.ndarray, aspect_hw: float, margin: float = 0.04) -> tuple[float, float, float, float]:
    rows, cols = np.nonzero(mask)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    h, w = (r1 - r0) * (1 + 2 * margin), (c1 - c0) * (1 + 2 * margin)
    h, w = max(h, w * aspect_hw), max(w, h / aspect_hw)
    return (r0 + r1) / 2 - h / 2, (c0 + c1) / 2 - w / 2, h, w


def _resample(image: np.ndarray, box, size_hw, interpolation) -> np.ndarray:
    top, left, h, w = box
    out_h, out_w = size_hw
    affine = np.array([[out_w / w, 0, -left * out_w / w], [0, out_h / h, -top * out_h / h]], np.float64)
    # on one thread: OpenCV's multi-threaded nearest-neighbour warp of a float image picks other
    # source pixels with another thread count, and the model's input (so the traits) would
    # depend on the machine's cores; the crop is small, one thread costs nothing
    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return cv2.warpAffine(
            image, affine, (out_w, out_h), flags=interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
    finally:
        cv2.setNumThreads(previous)


def prepare_inputs(
    rgb: np.ndarray,
    mask: np.ndarray,
    camera: Camera,
    partial_points: np.ndarray | None,
    config: MMReconConfig,
    *,
    depth_m: np.ndarray | None = None,
) -> ModelInputs:
    """Crop, resize and canonicalise one view.

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
        The frame's RGB at the camera's resolution (pixels outside ``mask`` are blacked out here).
    mask : ndarray, shape (H, W), bool
    camera : Camera
        Intrinsics of the images.
    partial_points : ndarray, shape (N, 3), or None
        Partial cloud in the camera frame, metres (ignored by ``rgb-only``).
    config : MMReconConfig
    depth_m : ndarray, shape (H, W), optional
        Metric depth (0 or NaN invalid): the colourised-depth input of ``mm-recon`` (required
        there) and the training target of the RGB-only depth head.
    """
    mask = np.asarray(mask, bool)
    if mask.shape != camera.shape or rgb.shape[:2] != camera.shape:
        raise DatrInputError(
            f"images of shape {rgb.shape[:2]} / mask {mask.shape} do not match the camera {camera.shape}"
        )
    if mask.sum() < 50:
        raise DatrInputError("the tree mask is (nearly) empty: nothing to reconstruct")
    size = (config.image_height_px, config.image_width_px)
    box = _crop_box(mask, size[0] / size[1])
    top, left, h, w = box
    sy, sx = size[0] / h, size[1] / w
    intrinsics = np.array(
        [camera.fx * sx, camera.fy * sy, (camera.cx + 0.5 - left) * sx - 0.5, (camera.cy + 0.5 - top) * sy - 0.5],
        np.float32,
    )
    black = np.where(mask[..., None], np.asarray(rgb, np.uint8)[..., :3], 0).astype(np.uint8)
    rgb_c = _resample(black, box, size, cv2.INTER_AREA).astype(np.float32) / 255
    mask_c = _resample(mask.astype(np.uint8) * 255, box, size, cv2.INTER_AREA) > 40
    if config.uses_depth and depth_m is None:
        raise DatrInputError("mm-recon needs the frame's depth (for its colourised-depth input)")

    scale, anchors = 1.0, np.zeros((0, 3), np.float32)
    if config.uses_depth:
        points = np.asarray(partial_points, np.float64)
        points = points[np.isfinite(points).all(1) & (points[:, 2] > 0)]
        if len(points) < 50:
            raise DatrInputError(f"the partial cloud has {len(points)} valid points: too few to reconstruct")
        scale = float(np.median(points[:, 2]))
        anchors = voxel_downsample(points / scale, config.voxel_canon)
    elif depth_m is not None:
        valid = (np.asarray(depth_m) > 0) & mask
        scale = float(np.median(np.asarray(depth_m)[valid])) if valid.any() else 1.0
    ratio = np.zeros(size, np.float32)
    if depth_m is not None:
        depth = np.nan_to_num(np.asarray(depth_m, np.float32), nan=0.0, posinf=0.0, neginf=0.0)
        nearest = _resample(np.where(mask, depth, 0).astype(np.float32), box, size, cv2.INTER_NEAREST)
        ratio = np.where(mask_c & (nearest > 0), nearest / scale, 0).astype(np.float32)
    return ModelInputs(rgb_c, colourised_crop(ratio, mask_c), mask_c, intrinsics, anchors, scale, ratio)


def colourised_crop(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The colourised-depth input from a crop's depth (any unit: the colour map spans the tree's
    1st-99th depth percentiles), (H, W, 3) float32 in [0, 1], black outside the mask."""
    from datr_tools.mask.outputs import colourise_depth

    if not (mask & (depth > 0)).any():
        return np.zeros((*depth.shape, 3), np.float32)
    rgba, _ = colourise_depth(np.where(depth > 0, depth, np.nan), mask)
    return np.where(mask[..., None], rgba[..., :3], 0).astype(np.float32) / 255


def lift_mask_pixels(mask: np.ndarray, depth_ratio: np.ndarray, intrinsics: np.ndarray, voxel: float) -> np.ndarray:
    """Mask pixels of a crop lifted to canonical points with a (predicted) depth ratio, voxel-downsampled."""
    rows, cols = np.nonzero(mask)
    z = depth_ratio[rows, cols]
    fx, fy, cx, cy = intrinsics
    points = np.stack([(cols - cx) / fx * z, (rows - cy) / fy * z, z], 1)
    return voxel_downsample(points[z > 0], voxel)


@dataclass(frozen=True)
class AnchorTargets:
    """Ground truth each anchor should add: CSR lists of target offsets (canonical frame).

    Attributes
    ----------
    counts : ndarray, shape (A,), int64
        Points the anchor should add (capped at ``slots_per_anchor``).
    starts : ndarray, shape (A + 1,), int64
        ``offsets[starts[a]:starts[a+1]]`` are anchor ``a``'s targets.
    offsets : ndarray, shape (T, 3), float32
        Target minus anchor.
    """

    counts: np.ndarray
    starts: np.ndarray
    offsets: np.ndarray


def assign_targets(anchors: np.ndarray, targets: np.ndarray, config: MMReconConfig) -> AnchorTargets:
    """Give every target point to its nearest anchor (within ``max_offset_canon``)."""
    if len(anchors) == 0:
        raise DatrInputError("no anchors to assign targets to")
    targets = voxel_downsample(targets, config.voxel_canon) if len(targets) else np.zeros((0, 3), np.float32)
    dist, nearest = cKDTree(anchors).query(targets) if len(targets) else (np.zeros(0), np.zeros(0, int))
    keep = dist < config.max_offset_canon
    nearest, targets = nearest[keep], targets[keep]
    order = np.argsort(nearest, kind="stable")
    per_anchor = np.bincount(nearest, minlength=len(anchors))
    starts = np.concatenate([[0], np.cumsum(per_anchor)])
    offsets = (targets[order] - anchors[nearest[order]]).astype(np.float32)
    return AnchorTargets(np.minimum(per_anchor, config.slots_per_anchor), starts, offsets)
