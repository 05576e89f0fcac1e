"""MM-Recon on one view: K completions, the scale-free result and its metric version, a mesh.

Metric scale follows the paper (equation 5): s = H_ZED / H_rec, the tree height of the ZED
partial cloud over the height of the reconstruction (:func:`datr_tools.scale.retrieve_scale`,
both clouds turned upright with the camera-to-tree rotation), applied uniformly about the
camera centre: the canonical frame is the camera frame up to scale, so this puts the tree
where the camera saw it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from datr_tools.camera import Camera
from datr_tools.errors import DatrInputError
from datr_tools.recon.mmrecon.inference import CanonicalSample, point_spread, sample_completion
from datr_tools.recon.mmrecon.inputs import prepare_inputs
from datr_tools.recon.mmrecon.model import MMRecon
from datr_tools.scale import retrieve_scale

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
    scale_source : str
        How the scale retrieval measured the heights.
    seconds : float
        Wall time of the K samples.
    """

    points_canonical: np.ndarray
    points_m: np.ndarray
    observed: np.ndarray
    point_spread_m: np.ndarray
    samples_m: list = field(default_factory=list)
    scale: float = 1.0
    scale_source: str = ""
    seconds: float = 0.0


MIN_POINTS = 8192


def _dense_completion(model: MMRecon, inputs, seed: int, min_points: int, device: str) -> CanonicalSample:
    sample = sample_completion(model, inputs, seed=seed, device=device)
    points, observed = [sample.points], [sample.observed]
    for extra in range(1, 8):
        if sum(len(p) for p in points) >= min_points:
            break
        more = sample_completion(model, inputs, seed=seed + 1000 * extra, device=device)
        points.append(more.points[~more.observed])
        observed.append(np.zeros((~more.observed).sum(), bool))
    return CanonicalSample(np.concatenate(points), np.concatenate(observed))


def reconstruct_view(model: MMRecon, rgb: np.ndarray, depth_m: np.ndarray, mask: np.ndarray, camera: Camera,
                     partial_points_m: np.ndarray, *, camera_to_tree: np.ndarray | None = None, samples: int = 1,
                     seed: int = 0, min_points: int = MIN_POINTS, device: str = "cpu") -> MMReconResult:
    """Complete one masked view with a trained model.

    Parameters
    ----------
    model : MMRecon
        From :func:`~datr_tools.recon.mmrecon.training.load_model`.
    rgb : ndarray, shape (H, W, 3), uint8
        The frame's RGB (outside ``mask`` ignored).
    depth_m : ndarray, shape (H, W)
        The frame's metric depth (0 or NaN invalid); the colourised-depth input is made from it.
    mask : ndarray, shape (H, W), bool
    camera : Camera
        Intrinsics of the images.
    partial_points_m : ndarray, shape (N, 3)
        The ZED partial cloud in the camera frame, metres: the model's input (mm-recon) and
        H_ZED of the scale retrieval (both variants).
    camera_to_tree : ndarray, shape (4, 4), optional
        Its rotation turns the clouds upright for the heights (default: ``camera.pose``).
    samples : int
        K completions; their spread is the uncertainty.
    min_points : int
        A completion with fewer points gets the generated points of further draws added
        (seeds ``seed + 1000 k + j``) until it has this many.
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
    inputs = prepare_inputs(rgb, mask, camera, partial, model.config, depth_m=depth_m)
    canonical = [_dense_completion(model, inputs, seed + k, min_points, device) for k in range(samples)]
    upright = np.asarray(camera.pose if camera_to_tree is None else camera_to_tree, np.float64)[:3, :3]
    retrieved = retrieve_scale(canonical[0].points @ upright.T, reference_m=partial @ upright.T)
    samples_m = [retrieved.scale * c.points.astype(np.float64) for c in canonical]
    return MMReconResult(
        points_canonical=canonical[0].points, points_m=samples_m[0], observed=canonical[0].observed,
        point_spread_m=point_spread(samples_m), samples_m=samples_m, scale=float(retrieved.scale),
        scale_source=str(retrieved.source), seconds=time.perf_counter() - start,
    )


def mesh_from_points(points_m: np.ndarray, *, voxel_m: float = 0.006, radius_m: float = 0.009, slab_voxels: int = 96) -> tuple[np.ndarray, np.ndarray]:
    """A surface around a cloud: marching cubes on the smoothed occupancy of the points dilated by ``radius_m``.

    The grid is processed in slabs along its longest axis so that memory stays bounded on a
    tree several metres tall; thin branches become tubes of about their sampled width.

    Returns
    -------
    vertices : ndarray, shape (V, 3), float64, metres (frame of ``points_m``)
    faces : ndarray, shape (F, 3), int64
    """
    from scipy.ndimage import gaussian_filter
    from skimage.measure import marching_cubes

    points = np.asarray(points_m, np.float64)
    if len(points) == 0:
        raise DatrInputError("no points to mesh")
    reach = int(np.ceil(radius_m / voxel_m))
    pad = reach + 3
    keys = np.unique(np.floor(points / voxel_m).astype(np.int64), axis=0)
    ball = np.stack(np.meshgrid(*[np.arange(-reach, reach + 1)] * 3, indexing="ij"), -1).reshape(-1, 3)
    ball = ball[np.linalg.norm(ball, axis=1) <= radius_m / voxel_m + 1e-9]
    origin = keys.min(0) - pad
    shape = keys.max(0) - origin + pad + 1
    axis = int(np.argmax(shape))
    vertices, faces, count = [], [], 0
    for start in range(0, int(shape[axis]), slab_voxels):
        lo, hi = start - 2, min(start + slab_voxels + 2, int(shape[axis]))
        inside = (keys[:, axis] - origin[axis] >= lo - reach) & (keys[:, axis] - origin[axis] < hi + reach)
        if not inside.any():
            continue
        cells = (keys[inside][:, None, :] + ball[None]).reshape(-1, 3) - origin
        cells = cells[(cells[:, axis] >= lo) & (cells[:, axis] < hi)]
        corner = cells.min(0) - 3  # the slab's own bounding box, padded for the smoothing
        corner[axis] = lo
        size = cells.max(0) - corner + 4
        size[axis] = hi - lo
        grid = np.zeros(size, np.float32)
        grid[tuple((cells - corner).T)] = 1.0
        grid = gaussian_filter(grid, 0.8)
        if grid.max() < 0.5:
            continue
        v, f, _, _ = marching_cubes(grid, level=0.5)
        v += corner
        centre = v[f][:, :, axis].mean(1)
        keep_faces = (centre >= start) & (centre < start + slab_voxels)
        vertices.append((v + origin) * voxel_m)
        faces.append(f[keep_faces] + count)
        count += len(v)
    if not vertices:
        raise DatrInputError("the cloud gave no surface to mesh")
    return np.concatenate(vertices), np.concatenate(faces).astype(np.int64)
