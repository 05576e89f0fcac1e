"""Stage 3: ground filter — Z-filtering of the unprojected cloud above a RANSAC ground plane.

The ground plane is fitted by RANSAC (open3d ``segment_plane``) to the unprojected depth of the
lower image, accepting only planes whose normal lies within ``max_tilt_deg`` of the expected
up direction (the camera's -y axis, or the world z axis seen through the camera pose when the
frame has one), then refitted by least squares to its inliers until they no longer change.
Pixels whose point lies less than ``min_height_m`` above the plane are dropped.

open3d's RANSAC runs on several threads and, even seeded, does not draw the same hypotheses
twice: the refit makes the plane (and the mask) the same on every run, and better than the best
three-point hypothesis.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from datr_tools.config import Config
from datr_tools.io.camera import Camera, sensor_scale
from datr_tools.mask.stage import StageResult

WIDE_REFIT_FACTOR = 3.0


@dataclass(frozen=True)
class GroundFilterConfig(Config):
    """Parameters of the ground filter.

    Attributes
    ----------
    min_height_m : float
        Pixels less than this above the ground plane (or below it) are ground.
    ransac_distance_m : float
        RANSAC inlier distance to the plane.
    ransac_iterations : int
    max_tilt_deg : float
        Largest angle between the plane normal and the expected up direction.
    search_rows_fraction : float
        The plane is fitted to the lower part of the image (this fraction of the rows).
    max_ground_depth_m : float
        Only points nearer than this are used for the fit (far stereo depth is too noisy).
    sample_stride_sensor_px : float
        Fit on every n-th pixel in both directions, n in pixels of the 1920x1200 sensor (scaled
        with the frame: every 4th pixel of a 960x600 frame), so that the fit sees as many
        samples at any resolution.
    max_attempts : int
        Planes tried (each rejected plane's inliers are removed before the next).
    min_inliers : int
        A plane needs at least this many inlier samples.
    seed : int
        Seed of open3d's RANSAC (its multi-threaded draws still vary: the least-squares refit
        makes the result repeatable).
    max_refits : int
        Least-squares refits to the inliers at most (they stop when the inliers stop changing).
    enabled : bool
        False passes the mask through (for ablations, or frames without ground).
    """

    min_height_m: float = 0.03
    ransac_distance_m: float = 0.03
    ransac_iterations: int = 300
    max_tilt_deg: float = 35.0
    search_rows_fraction: float = 0.5
    max_ground_depth_m: float = 8.0
    sample_stride_sensor_px: float = 8.0
    max_attempts: int = 3
    min_inliers: int = 200
    seed: int = 0
    max_refits: int = 10
    enabled: bool = True


def expected_up(camera: Camera) -> tuple[np.ndarray, str]:
    """Expected up direction in the camera frame: world +z through the pose, else camera -y."""
    if not np.allclose(camera.pose, np.eye(4)):
        return camera.pose[:3, :3].T @ np.array([0.0, 0.0, 1.0]), "camera pose (world z)"
    return np.array([0.0, -1.0, 0.0]), "camera -y (level camera assumed)"


def _distances(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Unsigned distances (metres) of points (N, 3) to a plane (a, b, c, d) with a unit normal."""
    return np.abs(points @ plane[:3] + plane[3])


def _tilt_deg(normal: np.ndarray, up: np.ndarray) -> float:
    """Angle (degrees) between two unit vectors."""
    return float(np.degrees(np.arccos(np.clip(normal @ up, -1, 1))))


def refit_plane(points: np.ndarray, plane: np.ndarray, distance_m: float, max_refits: int) -> tuple[np.ndarray, int]:
    """Least-squares refit of a plane to the points near it: first within ``WIDE_REFIT_FACTOR``
    times ``distance_m``, then within ``distance_m``, each repeated until the inliers stop changing.

    The wide band makes two nearby starting planes (RANSAC's varying draws) gather the same
    points, so the result does not depend on which one came out.

    Parameters
    ----------
    points : ndarray, shape (N, 3), float, metres
    plane : ndarray, shape (4,)
        (a, b, c, d) with a unit normal; the refitted normal keeps its orientation.
    distance_m : float
    max_refits : int
        Refits per band at most.

    Returns
    -------
    plane : ndarray, shape (4,)
    inliers : int
        Points within ``distance_m`` of the returned plane.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    for band in (WIDE_REFIT_FACTOR * distance_m, distance_m):
        inliers = _distances(points, plane) <= band
        for _ in range(max_refits):
            if inliers.sum() < 3:
                break
            # Centre and scatter by matrix products over all points: selecting the inliers costs more.
            weights = inliers.astype(np.float64)
            count = weights.sum()
            centre = weights @ points / count
            scatter = points.T @ (points * weights[:, None]) - count * np.outer(centre, centre)
            normal = np.linalg.eigh(scatter)[1][:, 0]  # the scatter's least direction
            normal = normal if normal @ plane[:3] >= 0 else -normal
            plane = np.concatenate([normal, [-normal @ centre]])
            refitted = _distances(points, plane) <= band
            if np.array_equal(refitted, inliers):
                break
            inliers = refitted
    return plane, int((_distances(points, plane) <= distance_m).sum())


def fit_ground_plane(depth_m: np.ndarray, camera: Camera, *, config: GroundFilterConfig = GroundFilterConfig()):
    """Fit the ground plane to the unprojected depth of the lower image.

    Returns
    -------
    plane : ndarray, shape (4,), or None
        (a, b, c, d) in the camera frame with (a, b, c) the unit normal pointing up:
        height of a point p above the ground is ``plane[:3] @ p + plane[3]``. None when no
        plane with an upward normal and enough inliers exists.
    info : dict
        Inlier count, tilt from the expected up direction, attempts, the prior used.
    """
    import open3d as o3d

    up, up_source = expected_up(camera)
    height, _width = depth_m.shape
    stride = max(1, int(round(config.sample_stride_sensor_px * sensor_scale(depth_m.shape))))
    first_row = int(height * (1 - config.search_rows_fraction))
    sample = np.zeros(depth_m.shape, dtype=bool)
    sample[first_row::stride, ::stride] = True
    with np.errstate(invalid="ignore"):
        sample &= np.isfinite(depth_m) & (depth_m <= config.max_ground_depth_m)
    points, _ = camera.unproject(depth_m, sample)
    info = {"up_prior": up_source, "samples": int(len(points)), "attempts": 0}
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    o3d.utility.random.seed(int(config.seed))
    for attempt in range(config.max_attempts):
        if len(cloud.points) < max(config.min_inliers, 3):
            break
        info["attempts"] = attempt + 1
        model, inliers = cloud.segment_plane(config.ransac_distance_m, 3, int(config.ransac_iterations))
        if len(inliers) < config.min_inliers:
            break
        plane = np.asarray(model, dtype=np.float64)
        plane /= np.linalg.norm(plane[:3])
        if plane[:3] @ up < 0:
            plane = -plane
        if _tilt_deg(plane[:3], up) <= config.max_tilt_deg:
            plane, inlier_count = refit_plane(
                np.asarray(cloud.points), plane, config.ransac_distance_m, config.max_refits
            )
            info.update(
                {
                    "inliers": inlier_count,
                    "ransac_inliers": len(inliers),
                    "tilt_from_prior_deg": _tilt_deg(plane[:3], up),
                }
            )
            return plane, info
        cloud = cloud.select_by_index(inliers, invert=True)
    info["inliers"] = 0
    return None, info


def height_above_plane(depth_m: np.ndarray, camera: Camera, plane: np.ndarray) -> np.ndarray:
    """Height (m) above ``plane`` of every pixel's point; NaN where depth is invalid.

    With p = z * ray(u, v), the height a·x + b·y + c·z + d is z * (a (u-cx)/fx + b (v-cy)/fy + c) + d.
    """
    height, width = depth_m.shape
    along_u = plane[0] * (np.arange(width) - camera.cx) / camera.fx
    along_v = plane[1] * (np.arange(height) - camera.cy) / camera.fy + plane[2]
    return (depth_m * (along_v[:, None] + along_u[None, :]) + plane[3]).astype(np.float32)


def ground_filter(
    depth_m: np.ndarray,
    camera: Camera,
    mask: np.ndarray,
    *,
    config: GroundFilterConfig = GroundFilterConfig(),
    debug: bool = False,
) -> StageResult:
    """Drop pixels on or below the ground plane.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    camera : Camera
    mask : ndarray of bool, shape (H, W)
        Mask after the previous stage.
    config : GroundFilterConfig
    debug : bool
        Also return the height-above-ground image.

    Returns
    -------
    StageResult
        ``info["plane"]``: the plane (a, b, c, d) in the camera frame, or None when no ground
        was found (the mask then passes unchanged).
    """
    mask = np.asarray(mask, dtype=bool)
    depth_m = np.asarray(depth_m, dtype=np.float32)
    if not config.enabled:
        return StageResult("ground", mask, {"enabled": False, "plane": None})
    plane, info = fit_ground_plane(depth_m, camera, config=config)
    info = {"enabled": True, **info, "plane": None if plane is None else plane.tolist()}
    if plane is None:
        return StageResult("ground", mask, info)
    heights = height_above_plane(depth_m, camera, plane)
    with np.errstate(invalid="ignore"):
        ground = heights < config.min_height_m
    return StageResult("ground", mask & ~ground, info, {"height_above_ground_m": heights} if debug else None)


def ground_stage(frame, mask: np.ndarray, config: GroundFilterConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`ground_filter`;
    ``products``: ``ground_plane`` (camera frame, upward unit normal, or None)."""
    result = ground_filter(frame.depth_m, frame.camera, mask, config=config, debug=frame.debug)
    plane = result.info.get("plane")
    return replace(result, products={"ground_plane": None if plane is None else np.asarray(plane, np.float64)})
