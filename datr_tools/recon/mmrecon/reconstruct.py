"""MM-Recon on one view: K completions, the scale-free result and its metric version, a mesh.

Metric scale follows the paper (equation 5): s = H_ZED / H_rec, the tree height of the ZED
partial cloud over the height of the reconstruction, applied uniformly about the camera
centre (the canonical frame is the camera frame up to scale, so this puts the tree where the
camera saw it). Heights are measured along the world vertical of the camera pose.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from datr_tools.camera import Camera
from datr_tools.errors import DatrInputError
from datr_tools.recon.mmrecon.inference import point_spread, sample_completion
from datr_tools.recon.mmrecon.inputs import prepare_inputs
from datr_tools.recon.mmrecon.model import MMRecon

HEIGHT_PERCENTILES = (0.5, 99.5)


@dataclass(frozen=True)
class MMReconResult:
    """A completed tree from one view.

    Attributes
    ----------
    points_canonical : ndarray, shape (N, 3), float32
        Sample 0 in the scale-free canonical frame (camera frame up to scale).
    points_m : ndarray, shape (N, 3), float64
        Sample 0 in metres, camera frame, after scale retrieval.
    observed : ndarray, shape (N,), bool
        Kept observed points (mm-recon) versus generated ones.
    point_spread_m : ndarray, shape (N,), float32
        Per-point uncertainty (metres): mean distance to the nearest point of the other samples.
    samples_m : list of ndarray
        All K samples in metres, camera frame (sample 0 first).
    scale : float
        The scale factor s = H_ZED / H_rec applied to the canonical points.
    height_zed_m, height_rec_canonical : float
        The two heights of the scale retrieval.
    seconds : float
        Wall time of the K samples.
    """

    points_canonical: np.ndarray
    points_m: np.ndarray
    observed: np.ndarray
    point_spread_m: np.ndarray
    samples_m: list = field(default_factory=list)
    scale: float = 1.0
    height_zed_m: float = float("nan")
    height_rec_canonical: float = float("nan")
    seconds: float = 0.0


def vertical_extent(points: np.ndarray, camera_pose: np.ndarray) -> float:
    """Robust height of camera-frame points along the world z axis of ``camera_pose``."""
    up = np.asarray(camera_pose, float)[2, :3]  # world z of each camera axis
    heights = np.asarray(points, float) @ up
    low, high = np.percentile(heights, HEIGHT_PERCENTILES)
    return float(high - low)


def reconstruct_view(model: MMRecon, rgb: np.ndarray, depth_color: np.ndarray, mask: np.ndarray, camera: Camera,
                     partial_points_m: np.ndarray, *, samples: int = 1, seed: int = 0, device: str = "cpu") -> MMReconResult:
    """Complete one masked view with a trained model.

    Parameters
    ----------
    model : MMRecon
        From :func:`~datr_tools.recon.mmrecon.training.load_model`.
    rgb, depth_color : ndarray, shape (H, W, 3), uint8
        Masked RGB and colourised masked depth.
    mask : ndarray, shape (H, W), bool
    camera : Camera
        Intrinsics of the images; its pose (camera-to-tree) gives the vertical for heights.
    partial_points_m : ndarray, shape (N, 3)
        The ZED partial cloud in the camera frame, metres: the model's input (mm-recon) and
        H_ZED of the scale retrieval (both variants).
    samples : int
        K completions; their spread is the uncertainty.
    seed : int
        Seed of sample 0 (sample k uses ``seed + k``).
    """
    if samples < 1:
        raise DatrInputError("samples must be at least 1")
    partial = np.asarray(partial_points_m, np.float64)
    partial = partial[np.isfinite(partial).all(1) & (partial[:, 2] > 0)]
    if len(partial) < 50:
        raise DatrInputError(f"the partial cloud has {len(partial)} valid points: too few for the scale retrieval")
    start = time.perf_counter()
    inputs = prepare_inputs(rgb, depth_color, mask, camera, partial, model.config)
    canonical = [sample_completion(model, inputs, seed=seed + k, device=device) for k in range(samples)]
    height_zed = vertical_extent(partial, camera.pose)
    height_rec = vertical_extent(canonical[0].points, camera.pose)
    scale = height_zed / height_rec
    samples_m = [scale * c.points.astype(np.float64) for c in canonical]
    return MMReconResult(
        points_canonical=canonical[0].points, points_m=samples_m[0], observed=canonical[0].observed,
        point_spread_m=point_spread(samples_m), samples_m=samples_m, scale=float(scale), height_zed_m=height_zed,
        height_rec_canonical=height_rec, seconds=time.perf_counter() - start,
    )


def mesh_from_points(points_m: np.ndarray, *, voxel_m: float = 0.006, radius_m: float = 0.009) -> tuple[np.ndarray, np.ndarray]:
    """A watertight surface around a cloud: marching cubes on the distance field to the points.

    The implicit field is d(x) - ``radius_m`` with d the distance to the nearest point, sampled on
    a ``voxel_m`` grid; thin branches stay tubes of about their sampled width.

    Returns
    -------
    vertices : ndarray, shape (V, 3), float64, metres (frame of ``points_m``)
    faces : ndarray, shape (F, 3), int64
    """
    from scipy.ndimage import distance_transform_edt
    from skimage.measure import marching_cubes

    points = np.asarray(points_m, np.float64)
    origin = points.min(0) - 3 * radius_m
    index = np.floor((points - origin) / voxel_m).astype(np.int64)
    shape = index.max(0) + int(np.ceil(3 * radius_m / voxel_m)) + 2
    if np.prod(shape) > 80_000_000:
        raise DatrInputError(f"mesh grid of {shape} voxels is too large; raise voxel_m")
    occupied = np.ones(shape, bool)
    occupied[tuple(index.T)] = False
    distance = distance_transform_edt(occupied, sampling=voxel_m)
    vertices, faces, _, _ = marching_cubes(distance, level=radius_m, spacing=(voxel_m,) * 3)
    return vertices + origin, faces.astype(np.int64)
