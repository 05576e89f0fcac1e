"""MM-Recon on one view: K completions in metres, their per-point spread, a mesh.

The canonical frame is the camera frame divided by ``ModelInputs.depth_scale_m``
(:mod:`datr_tools.recon.mmrecon.inputs`), so metres are the canonical result times that factor:
no scale is retrieved here. For ``mm-recon`` the factor is the median depth of the measured
partial cloud, which makes the output metric: the partial cloud itself is returned as measured
and the generated points are put in the same metres. ``rgb-only`` measures nothing in 3-D; its
factor is the median observed depth inside the mask, which only puts the generated tree roughly
where the camera saw it, and the pipeline's scale retrieval (s = H_ZED / H_rec, once, in the
tree frame: :func:`datr_tools.pipeline.reconstruct_tree`) makes it metric.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.recon.mmrecon.inference import point_spread, sample_completion
from datr_tools.recon.mmrecon.inputs import ModelInputs, prepare_inputs
from datr_tools.recon.mmrecon.model import MMRecon


@dataclass(frozen=True)
class MMReconResult:
    """A completed tree from one view, camera frame (x right, y down, z forward).

    Attributes
    ----------
    points_m : ndarray, shape (N, 3), float64
        Sample 0: the observed points (``mm-recon``: every valid point of the partial cloud,
        unchanged; ``rgb-only``: none) then the generated points, canonical x ``metres_per_unit``.
    observed : ndarray, shape (N,), bool
        True for the observed points (the first ``observed.sum()`` rows of every sample).
    point_spread_m : ndarray, shape (N,), float32
        Per-point uncertainty of sample 0 (metres): mean distance to the nearest point of each
        other sample; 0 for observed points, which every sample shares.
    samples_m : list of ndarray, each shape (N_k, 3), float64
        All K samples (sample 0 first), each the same observed points then its own generated ones.
    metres_per_unit : float
        Metres per canonical unit applied to the generated points (``ModelInputs.depth_scale_m``).
    metric : bool
        True when the output is in metres as measured (``mm-recon``); False when it still needs
        scale retrieval (``rgb-only``).
    scale_source : str
        How the metres were obtained.
    seconds : float
        Wall time of the K samples.
    """

    points_m: np.ndarray
    observed: np.ndarray
    point_spread_m: np.ndarray
    metres_per_unit: float
    metric: bool
    scale_source: str
    samples_m: list = field(default_factory=list)
    seconds: float = 0.0


MIN_POINTS = 8192


def _generated_points(model: MMRecon, inputs: ModelInputs, seed: int, min_points: int, device: str) -> np.ndarray:
    """The generated points of one completion, without its anchors.

    Draws with seeds ``seed + 1000 j`` (j = 0, 1, ..., 7) add theirs until the model's own
    completion (its input anchors, none for ``rgb-only``, plus the generated points) has
    ``min_points``: density is judged at the model's ~1 cm resolution, not by the size of the
    measured cloud that ``reconstruct_view`` keeps.

    Returns
    -------
    ndarray, shape (G, 3), float32
        Canonical frame.
    """
    anchors = len(inputs.anchors)
    generated: list[np.ndarray] = []
    for extra in range(8):
        if extra and anchors + sum(len(p) for p in generated) >= min_points:
            break
        sample = sample_completion(model, inputs, seed=seed + 1000 * extra, device=device)
        generated.append(sample.points[~sample.observed])
    return np.concatenate(generated)


def reconstruct_view(
    model: MMRecon,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    mask: np.ndarray,
    camera: Camera,
    partial_points_m: np.ndarray,
    *,
    samples: int = 1,
    seed: int = 0,
    min_points: int = MIN_POINTS,
    device: str = "cpu",
) -> MMReconResult:
    """Complete one masked view with a trained model; nothing is rescaled here.

    Parameters
    ----------
    model : MMRecon
        From :func:`~datr_tools.training.mmrecon.load_model`.
    rgb : ndarray, shape (H, W, 3), uint8
        The frame's RGB (outside ``mask`` ignored).
    depth_m : ndarray, shape (H, W)
        The frame's metric depth (0 or NaN invalid): the colourised-depth input of ``mm-recon``
        and, through its median inside the mask, the metres per canonical unit of ``rgb-only``.
    mask : ndarray, shape (H, W), bool
    camera : Camera
        Intrinsics of the images.
    partial_points_m : ndarray, shape (P, 3)
        The masked ZED cloud in the camera frame, metres. ``mm-recon``: the model's input, and
        its valid points (finite, z > 0) lead every sample unchanged; ``rgb-only``: not read.
    samples : int
        K completions; their spread is the uncertainty.
    seed : int
        Seed of sample 0 (sample k uses ``seed + k``).
    min_points : int
        A completion whose anchors and generated points number fewer gets the generated points
        of further draws added (seeds ``seed + k + 1000 j``) until it has this many.
    device : str
        torch device.

    Returns
    -------
    MMReconResult
        Camera frame; metres when ``metric`` (``mm-recon``), roughly metres awaiting the
        pipeline's scale retrieval otherwise (``rgb-only``).
    """
    if samples < 1:
        raise DatrInputError("samples must be at least 1")
    start = time.perf_counter()
    inputs = prepare_inputs(rgb, mask, camera, partial_points_m, model.config, depth_m=depth_m)
    metres = float(inputs.depth_scale_m)
    if model.config.uses_depth:
        partial = np.asarray(partial_points_m, np.float64)
        kept = partial[np.isfinite(partial).all(1) & (partial[:, 2] > 0)]  # the points prepare_inputs measured
        source = (
            f"metric capture: canonical x {metres:.4g} m (median depth of the partial cloud); "
            "observed points kept as measured"
        )
    else:
        kept = np.zeros((0, 3))
        source = (
            f"not metric: canonical x {metres:.4g} m (median observed depth in the mask) only places the tree; "
            "scale retrieval (s = H_ZED / H_rec) is left to the pipeline"
        )
    samples_m = [
        np.concatenate(
            [kept, metres * _generated_points(model, inputs, seed + k, min_points, device).astype(np.float64)]
        )
        for k in range(samples)
    ]
    observed = np.zeros(len(samples_m[0]), bool)
    observed[: len(kept)] = True
    return MMReconResult(
        points_m=samples_m[0],
        observed=observed,
        point_spread_m=point_spread(samples_m),
        metres_per_unit=metres,
        metric=model.config.uses_depth,
        scale_source=source,
        samples_m=samples_m,
        seconds=time.perf_counter() - start,
    )


def mesh_from_points(
    points_m: np.ndarray, *, voxel_m: float = 0.006, radius_m: float = 0.009, slab_voxels: int = 96
) -> tuple[np.ndarray, np.ndarray]:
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
        if not len(cells):  # points within the search reach, none of their ball inside the slab
            continue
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
