"""Camera intrinsics of frames that come without a camera file.

A frame without one gets the nominal ZED X Mini 4 mm intrinsics (:func:`nominal_camera`) when its
size is a ZED X Mini size; when it also has a ZED cloud and an alpha mask, the intrinsics are read
from the cloud's pixel lattice (:func:`lattice_intrinsics`: exact for a back-projected depth map, as
DATR's released clouds are) or, for a cloud that is not on a lattice, fitted so that it projects
onto the mask (:func:`fit_intrinsics_to_mask`), because DATR's released clouds do not follow the
nominal focal length and principal point.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import ZED_X_MINI_SENSOR_PX, Camera, sensor_scale, zed_x_mini_4mm


@dataclass(frozen=True)
class IntrinsicsFit:
    """Intrinsics fitted so that a cloud projects onto a mask (:func:`fit_intrinsics_to_mask`).

    Attributes
    ----------
    camera : Camera
        The fitted camera (square pixels not assumed: fx and fy are fitted separately).
    inside_fraction : float
        Fraction of the projected points that fall inside the mask.
    mask_coverage : float
        Fraction of mask pixels within 1 px of a projected point.
    """

    camera: Camera
    inside_fraction: float
    mask_coverage: float


def is_zed_frame_size(width: int, height: int) -> bool:
    """True when (width, height) is the ZED X Mini sensor (either orientation) at some scale."""
    long_side, short_side = max(width, height), min(width, height)
    return abs(long_side / short_side - ZED_X_MINI_SENSOR_PX[0] / ZED_X_MINI_SENSOR_PX[1]) <= 0.01


def nominal_camera(width: int, height: int, *, source: str | Path | None = None) -> Camera:
    """Nominal ZED X Mini 4 mm intrinsics for an image of this size (any scale, either orientation).

    Raises
    ------
    DatrInputError
        When the size is not a ZED X Mini frame size, so that no nominal intrinsics apply.
    """
    if not is_zed_frame_size(width, height):
        raise DatrInputError(
            f"the frame has no camera intrinsics and its size {width}x{height} is not a ZED X Mini size "
            f"({ZED_X_MINI_SENSOR_PX[0]}x{ZED_X_MINI_SENSOR_PX[1]} at any scale); give a camera JSON",
            source,
        )
    portrait = height > width
    camera = zed_x_mini_4mm(portrait=portrait)
    return camera if camera.shape == (height, width) else camera.scaled(sensor_scale((height, width)))


def _chamfer_2d(
    params: np.ndarray, points_xy: np.ndarray, mask_distance: np.ndarray, mask: np.ndarray, cap_px: float
) -> float:
    from scipy import ndimage

    fx, fy, cx, cy = params
    height, width = mask.shape
    cols = np.rint(fx * points_xy[:, 0] + cx).astype(np.int64)
    rows = np.rint(fy * points_xy[:, 1] + cy).astype(np.int64)
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    if not inside.any():
        return 2 * cap_px
    to_mask = np.full(cols.shape, cap_px)
    to_mask[inside] = np.minimum(mask_distance[rows[inside], cols[inside]], cap_px)
    occupied = np.ones(mask.shape, dtype=bool)
    occupied[rows[inside], cols[inside]] = False
    to_points = np.minimum(ndimage.distance_transform_edt(occupied)[mask], cap_px)
    return float(to_mask.mean() + to_points.mean())


def fit_intrinsics_to_mask(
    points_m: np.ndarray,
    mask: np.ndarray,
    *,
    initial: Camera | None = None,
    working_scale: float = 0.5,
    max_points: int = 30000,
    seed: int = 0,
) -> IntrinsicsFit:
    """Fit pinhole intrinsics so that a camera-frame cloud projects onto a mask of the same view.

    The cost is a symmetric 2D chamfer distance (capped at 50 px) between the projected points
    and the mask pixels, minimised by Nelder-Mead over (fx, fy, cx, cy) at ``working_scale``,
    starting from the focal length and principal point that best correlate the projected points
    with the mask (a coarse search at quarter resolution).

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Camera-frame cloud in metres (OpenCV axes).
    mask : ndarray of bool, shape (H, W)
        The object the cloud belongs to, in the image whose intrinsics are wanted.
    initial : Camera, optional
        Starting camera (its baseline, depth scale and pose are kept); the nominal ZED X Mini
        camera for the mask's size by default.

    Returns
    -------
    IntrinsicsFit
    """
    import cv2
    from scipy import ndimage, optimize

    mask = np.asarray(mask, dtype=bool)
    height, width = mask.shape
    if initial is None:
        initial = nominal_camera(width, height)
    points = np.asarray(points_m, dtype=np.float64)
    points = points[np.isfinite(points).all(axis=1) & (points[:, 2] > 0)]
    if points.shape[0] < 100 or mask.sum() < 100:
        raise DatrInputError("too few cloud points or mask pixels to fit intrinsics")
    sample = points
    if points.shape[0] > max_points:
        sample = points[np.random.default_rng(seed).choice(points.shape[0], max_points, replace=False)]
    xy = sample[:, :2] / sample[:, 2:3]
    focal, cx, cy = _correlated_start(xy, mask, initial)
    size = (int(round(width * working_scale)), int(round(height * working_scale)))
    work = cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    result = optimize.minimize(
        _chamfer_2d,
        np.array([focal, focal, cx, cy]) * working_scale,
        args=(xy, ndimage.distance_transform_edt(~work), work, 50.0),
        method="Nelder-Mead",
        options={"xatol": 0.25, "fatol": 1e-3, "maxfev": 400},
    )
    fx, fy, cx, cy = result.x / working_scale
    camera = replace(initial, fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy), width=width, height=height)
    return _fit_quality(camera, points, mask)


def _correlated_start(xy: np.ndarray, mask: np.ndarray, initial: Camera) -> tuple[float, float, float]:
    """(focal, cx, cy) that best correlate the projected points with the mask: focal lengths within
    20 % of ``initial``'s, each placed by an FFT correlation at quarter resolution."""
    from scipy.signal import fftconvolve

    coarse = 0.25
    target = np.asarray(mask, dtype=np.float32)[:: int(1 / coarse), :: int(1 / coarse)] * 2 - 1
    best = (-np.inf, initial.fx, initial.cx, initial.cy)
    for focal in initial.fx * np.linspace(0.8, 1.2, 21):
        u, v = focal * xy[:, 0] * coarse, focal * xy[:, 1] * coarse
        u0, v0 = np.floor(u.min()), np.floor(v.min())
        occupancy = np.zeros((int(v.max() - v0) + 2, int(u.max() - u0) + 2), dtype=np.float32)
        occupancy[(v - v0).astype(int), (u - u0).astype(int)] = 1
        rows_o, cols_o = occupancy.shape
        padded = np.pad(target, ((rows_o, rows_o), (cols_o, cols_o)))
        correlation = fftconvolve(padded, occupancy[::-1, ::-1], mode="valid")
        i, j = np.unravel_index(np.argmax(correlation), correlation.shape)
        score = correlation[i, j] / occupancy.sum()
        if score > best[0]:
            best = (score, focal, (j - cols_o - u0) / coarse, (i - rows_o - v0) / coarse)
    return best[1], best[2], best[3]


def _fit_quality(camera: Camera, points: np.ndarray, mask: np.ndarray) -> IntrinsicsFit:
    """How well the cloud projects onto the mask through ``camera``: the share of points inside
    the mask, and of mask pixels within 1 px of a point."""
    import cv2

    height, width = mask.shape
    uv, _ = camera.project(points, world=False)
    cols, rows = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    inside_fraction = float(np.mean(inside & mask[np.clip(rows, 0, height - 1), np.clip(cols, 0, width - 1)]))
    occupied = np.zeros(mask.shape, dtype=np.uint8)
    occupied[rows[inside], cols[inside]] = 1
    coverage = float(cv2.dilate(occupied, np.ones((3, 3), np.uint8)).astype(bool)[mask].mean())
    return IntrinsicsFit(camera=camera, inside_fraction=inside_fraction, mask_coverage=coverage)


# More pixel columns (or rows) than any depth camera's image: ratios with more distinct values
# than this are not a back-projected depth map.
MAX_LATTICE_VALUES = 8192


def lattice_axis(ratios: np.ndarray, tolerance_px: float) -> tuple[float, float] | None:
    """Focal length f and offset o with ``f * ratios + o`` integers (within ``tolerance_px``), when
    the ratios x/z (or y/z) of a back-projected depth map lie on a regular lattice; else None.
    ``o`` is determined up to an integer (the first lattice column is at o = -f * min(ratios))."""
    if len(ratios) > 4 * MAX_LATTICE_VALUES:
        # an evenly spread sample with more distinct values than any image has columns or rows
        # rules out a lattice without sorting every point (a TLS scan has tens of millions)
        sample = ratios[:: len(ratios) // (4 * MAX_LATTICE_VALUES)]
        if len(np.unique(np.round(sample, 12))) > MAX_LATTICE_VALUES:
            return None
    values = np.unique(np.round(ratios, 12))
    if len(values) < 20:
        return None
    gaps = np.diff(values)
    step = float(np.min(gaps[gaps > 1e-9]))
    index = np.round((values - values[0]) / step)
    if np.abs((values - values[0]) / step - index).max() > 0.05:
        return None
    # least squares over every lattice value: the step to ~1e-9 of a pixel
    design = np.stack([np.ones_like(index), index], axis=1)
    (start, step), *_ = np.linalg.lstsq(design, values, rcond=None)
    focal = 1.0 / step
    if np.abs(values - design @ np.array([start, step])).max() * focal > tolerance_px:
        return None
    return float(focal), float(-focal * start)


def lattice_intrinsics(
    points_m: np.ndarray, mask: np.ndarray, *, initial: Camera | None = None, tolerance_px: float = 0.01
) -> IntrinsicsFit | None:
    """The exact intrinsics of a cloud that is a back-projected depth map (as ZED clouds are).

    Such a cloud's points satisfy u = fx x / z + cx, v = fy y / z + cy for integer pixels (u, v),
    so the distinct values of x / z are spaced by exactly 1 / fx (and y / z by 1 / fy): both focal
    lengths and the sub-pixel parts of the principal point follow from the spacing; the whole
    pixels of the principal point are the shift that puts the most points inside ``mask``.

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Camera-frame cloud (metres or any unit: only ratios are used), OpenCV axes, z > 0.
    mask : ndarray of bool, shape (H, W)
        The image region the cloud belongs to (DATR's alpha mask).
    initial : Camera, optional
        Camera whose baseline, depth scale and pose are kept (nominal ZED X Mini by default).
    tolerance_px : float
        Largest distance from the lattice, in pixels, of any point.

    Returns
    -------
    IntrinsicsFit or None
        None when the cloud is not on a pixel lattice (filtered, resampled or noisy in x and y).
    """
    mask = np.asarray(mask, dtype=bool)
    height, width = mask.shape
    points = np.asarray(points_m, dtype=np.float64)
    points = points[np.isfinite(points).all(axis=1) & (points[:, 2] > 0)]
    if len(points) < 100 or mask.sum() < 100:
        return None
    ratios = points[:, :2] / points[:, 2:3]
    x_axis, y_axis = (lattice_axis(ratios[:, k], tolerance_px) for k in (0, 1))
    if x_axis is None or y_axis is None:
        return None
    axes = [x_axis, y_axis]
    (fx, offset_x), (fy, offset_y) = axes
    pixels = [np.rint(f * ratios[:, k] + offset).astype(np.int64) for k, (f, offset) in enumerate(axes)]
    # whole-pixel shifts: the column (row) histogram of the points against the mask's
    shifts = []
    for k, size in ((0, width), (1, height)):
        counts = np.bincount(pixels[k] - pixels[k].min())
        profile = mask.sum(axis=k).astype(np.float64)
        if len(counts) > size:
            return None
        score = np.correlate(profile, counts.astype(np.float64), mode="valid")
        shifts.append(int(np.argmax(score)) - int(pixels[k].min()))

    def inside_of(shift_x: int, shift_y: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        cols, rows = pixels[0] + shift_x, pixels[1] + shift_y
        inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
        fraction = float(np.mean(inside & mask[np.clip(rows, 0, height - 1), np.clip(cols, 0, width - 1)]))
        return fraction, cols, rows, inside

    # the profiles leave a pixel or two open (a mask is wider than its valid depth): the 2-D test decides
    candidates = [(shifts[0] + dx, shifts[1] + dy) for dx in range(-2, 3) for dy in range(-2, 3)]
    inside_fraction, cols, rows, inside = max((inside_of(*shift) for shift in candidates), key=lambda found: found[0])
    shifts = [int(cols[0] - pixels[0][0]), int(rows[0] - pixels[1][0])]
    base = (
        initial if initial is not None else nominal_camera(width, height) if is_zed_frame_size(width, height) else None
    )
    if base is None:
        base = Camera(fx=fx, fy=fy, cx=0.0, cy=0.0, width=width, height=height)
    camera = replace(base, fx=fx, fy=fy, cx=offset_x + shifts[0], cy=offset_y + shifts[1], width=width, height=height)
    occupied = np.zeros(mask.shape, dtype=bool)
    occupied[rows[inside], cols[inside]] = True
    return IntrinsicsFit(camera=camera, inside_fraction=inside_fraction, mask_coverage=float(occupied[mask].mean()))
