"""Geometry and trait metrics of the evaluation (the paper's Tables I-III), defined exactly.

Every geometric number compares a reconstruction with the ground truth *after* both are reduced
to the same fixed number of points (:attr:`MetricConfig.n_points`, 8,192 by default, uniform
random subsampling with a fixed seed — Chamfer distance depends on the point count, so every
method gets the same) and the reconstruction is aligned to the ground truth by point-to-point
ICP (open3d, ``ICPConvergenceCriteria(relative_rmse=1e-7)``), as in the paper. Nothing is
re-centred on the ground truth's origin: the reconstruction enters ICP where its own pipeline
put it.

Definitions (``d(a, B)`` is the Euclidean distance from ``a`` to its nearest point of ``B``):

- ``cd_l2_m`` = mean_a d(a, B) + mean_b d(b, A), in metres (the sum of the two one-sided means,
  not halved, not squared); ``cd_l2_sq_m2`` = mean_a d(a, B)^2 + mean_b d(b, A)^2, in m^2.
- ``fscore_1cm``, ``fscore_2cm``: harmonic mean of precision (share of reconstructed points
  within the threshold of the ground truth) and recall (share of ground-truth points within the
  threshold of the reconstruction).
- ``gt_uncovered_5cm``: share of ground-truth points farther than 5 cm from the reconstruction.
- ``jsd``: Jensen-Shannon divergence (base 2, so 0 = identical, 1 = disjoint) between the
  occupancy distributions of the two clouds on the 28^3 grid of Achlioptas et al. (2018): grid
  points spaced 1/27 over [-0.5, 0.5]^3, those outside the radius-0.5 sphere dropped, each point
  counted at its nearest grid point. Both clouds are normalised into that sphere by *one* shared
  similarity transform (centre of their joint bounding box, scale by their joint maximum radius)
  so that an offset between them still shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import entropy

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError


@dataclass(frozen=True)
class MetricConfig(Config):
    """Parameters of the geometric metrics (the defaults are the ones every report states).

    Attributes
    ----------
    n_points : int
        Points per cloud for every metric (uniform random subsampling, with replacement only
        when a cloud has fewer points).
    seed : int
        Seed of the subsampling.
    icp_max_correspondence_m : float
        ICP correspondence distance; 0 skips ICP.
    icp_relative_rmse : float
        ICP stops when the RMSE changes by less than this (the paper's 1e-7).
    icp_max_iterations : int
        ICP iteration cap (open3d's default).
    jsd_grid_resolution : int
        Grid points per axis of the JSD grid (Achlioptas et al.: 28).
    fscore_thresholds_m : tuple of float
        Distances of the F-scores.
    uncovered_threshold_m : float
        Ground-truth points farther than this from the reconstruction count as uncovered.
    """

    n_points: int = 8192
    seed: int = 0
    icp_max_correspondence_m: float = 0.10
    icp_relative_rmse: float = 1e-7
    icp_max_iterations: int = 30
    jsd_grid_resolution: int = 28
    fscore_thresholds_m: tuple[float, ...] = (0.01, 0.02)
    uncovered_threshold_m: float = 0.05

    def __post_init__(self):
        check_range(self, "n_points", low=1)
        check_range(self, "icp_max_correspondence_m", low=0)
        check_range(self, "icp_relative_rmse", low=0)
        check_range(self, "icp_max_iterations", low=0)
        check_range(self, "jsd_grid_resolution", low=2)
        check_range(self, "fscore_thresholds_m", low=0, low_open=True)
        check_range(self, "uncovered_threshold_m", low=0, low_open=True)


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise DatrInputError(f"{name} must be a non-empty (N, 3) array, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise DatrInputError(f"{name} has non-finite coordinates")
    return points


def subsample(points: np.ndarray, n_points: int, *, seed: int = 0) -> np.ndarray:
    """``n_points`` points drawn uniformly at random (a fixed seed), shape (n_points, 3).

    Without replacement when the cloud is large enough, with replacement otherwise, so that
    every cloud enters the metrics with the same count.
    """
    points = _as_points(points, "cloud")
    rng = np.random.default_rng(seed)
    index = rng.choice(len(points), size=n_points, replace=len(points) < n_points)
    return points[index]


def nearest_distances(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """d(a, target) for every point a of ``source``, shape (len(source),), metres."""
    distances, _ = cKDTree(_as_points(target, "target")).query(_as_points(source, "source"), k=1)
    return distances


def chamfer_distance(a: np.ndarray, b: np.ndarray, *, squared: bool = False) -> float:
    """CD-l2 = mean_a d(a, B) + mean_b d(b, A) (metres); ``squared`` sums mean squared distances (m^2)."""
    d_ab, d_ba = nearest_distances(a, b), nearest_distances(b, a)
    if squared:
        return float(np.mean(d_ab**2) + np.mean(d_ba**2))
    return float(np.mean(d_ab) + np.mean(d_ba))


def fscore(reconstruction: np.ndarray, ground_truth: np.ndarray, threshold_m: float) -> float:
    """F-score at ``threshold_m``: 2PR / (P + R), 0 when both precision and recall are 0."""
    precision = float(np.mean(nearest_distances(reconstruction, ground_truth) <= threshold_m))
    recall = float(np.mean(nearest_distances(ground_truth, reconstruction) <= threshold_m))
    return 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)


def uncovered_fraction(reconstruction: np.ndarray, ground_truth: np.ndarray, threshold_m: float = 0.05) -> float:
    """Share of ground-truth points farther than ``threshold_m`` from the reconstruction."""
    return float(np.mean(nearest_distances(ground_truth, reconstruction) > threshold_m))


def jsd_grid(resolution: int = 28) -> np.ndarray:
    """The grid points of Achlioptas et al. inside the radius-0.5 sphere, shape (M, 3)."""
    axis = np.linspace(-0.5, 0.5, resolution)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid[np.linalg.norm(grid, axis=1) <= 0.5]


def normalise_into_unit_sphere(*clouds: np.ndarray) -> list[np.ndarray]:
    """The clouds under one shared similarity that puts all of them inside the radius-0.5 sphere.

    Centre: the middle of the joint bounding box; scale: 0.5 over the joint maximum distance
    from it. Relative position and size between the clouds are kept.
    """
    points = [_as_points(c, "cloud") for c in clouds]
    stacked = np.concatenate(points)
    centre = (stacked.min(axis=0) + stacked.max(axis=0)) / 2
    radius = float(np.max(np.linalg.norm(stacked - centre, axis=1)))
    scale = 0.5 / radius if radius > 0 else 1.0
    return [(c - centre) * scale for c in points]


def jensen_shannon_divergence(a: np.ndarray, b: np.ndarray, *, resolution: int = 28) -> float:
    """JSD (base 2) between the occupancy distributions of two clouds on the Achlioptas grid.

    Both clouds are normalised together by :func:`normalise_into_unit_sphere`; each point counts
    at its nearest grid point; JSD = H((P + Q) / 2) - (H(P) + H(Q)) / 2.
    """
    a_unit, b_unit = normalise_into_unit_sphere(a, b)
    grid = cKDTree(jsd_grid(resolution))
    counts = [np.bincount(grid.query(c, k=1)[1], minlength=grid.n) for c in (a_unit, b_unit)]
    p, q = (c / c.sum() for c in counts)
    value = entropy((p + q) / 2, base=2) - (entropy(p, base=2) + entropy(q, base=2)) / 2
    return float(np.clip(value, 0.0, 1.0))


def icp_align(
    source: np.ndarray, target: np.ndarray, *, config: MetricConfig = MetricConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Align ``source`` to ``target`` by point-to-point ICP from the identity (open3d).

    Returns
    -------
    aligned : ndarray, shape (N, 3)
        ``source`` under the fitted rigid transform.
    transform : ndarray, shape (4, 4)
        The transform (identity when ``config.icp_max_correspondence_m`` is 0).
    """
    import open3d as o3d

    source = _as_points(source, "source")
    if config.icp_max_correspondence_m <= 0:
        return source.copy(), np.eye(4)
    reg = o3d.pipelines.registration
    result = reg.registration_icp(
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(source)),
        o3d.geometry.PointCloud(o3d.utility.Vector3dVector(_as_points(target, "target"))),
        config.icp_max_correspondence_m,
        np.eye(4),
        reg.TransformationEstimationPointToPoint(),
        reg.ICPConvergenceCriteria(relative_rmse=config.icp_relative_rmse, max_iteration=config.icp_max_iterations),
    )
    transform = np.asarray(result.transformation)
    return source @ transform[:3, :3].T + transform[:3, 3], transform


@dataclass(frozen=True)
class GeometryScores:
    """Geometric scores of one reconstruction against its ground truth, and the clouds scored.

    ``reconstruction_points`` is the ICP-aligned subsample and ``ground_truth_points`` the
    ground-truth subsample: the metrics recomputed from these two arrays give the same numbers.
    """

    cd_l2_m: float
    cd_l2_sq_m2: float
    jsd: float
    fscores: dict[float, float]
    gt_uncovered_5cm: float
    icp_transform: np.ndarray
    reconstruction_points: np.ndarray
    ground_truth_points: np.ndarray

    def as_row(self) -> dict:
        """The scores as flat columns (``fscore_1cm``, ``fscore_2cm``, ...)."""
        row = {"cd_l2_m": self.cd_l2_m, "cd_l2_sq_m2": self.cd_l2_sq_m2, "jsd": self.jsd}
        row.update({f"fscore_{round(t * 100):d}cm": f for t, f in self.fscores.items()})
        row["gt_uncovered_5cm"] = self.gt_uncovered_5cm
        return row


def geometry_scores(
    reconstruction: np.ndarray, ground_truth: np.ndarray, *, config: MetricConfig = MetricConfig()
) -> GeometryScores:
    """All geometric metrics of one reconstruction (metres, same frame as the ground truth).

    Parameters
    ----------
    reconstruction : ndarray, shape (N, 3)
        Reconstructed points in metres (any N > 0).
    ground_truth : ndarray, shape (M, 3)
        Ground-truth surface points in metres (e.g. sampled from the mesh).
    config : MetricConfig
        Point count, seed, ICP and grid parameters.
    """
    recon = subsample(reconstruction, config.n_points, seed=config.seed)
    gt = subsample(ground_truth, config.n_points, seed=config.seed + 1)
    aligned, transform = icp_align(recon, gt, config=config)
    return GeometryScores(
        cd_l2_m=chamfer_distance(aligned, gt),
        cd_l2_sq_m2=chamfer_distance(aligned, gt, squared=True),
        jsd=jensen_shannon_divergence(aligned, gt, resolution=config.jsd_grid_resolution),
        fscores={t: fscore(aligned, gt, t) for t in config.fscore_thresholds_m},
        gt_uncovered_5cm=uncovered_fraction(aligned, gt, config.uncovered_threshold_m),
        icp_transform=transform,
        reconstruction_points=aligned,
        ground_truth_points=gt,
    )


def error_statistics(estimates, truths) -> dict:
    """Error statistics of one trait over trees: MAE, std, 75th percentile and maximum (the worst
    tree) of the absolute errors, and the first three of the absolute percentage errors.

    Trees whose estimate is NaN (extraction failed) are left out and counted in ``n_failed``;
    trees with a zero true value are left out of the percentage errors.

    Returns
    -------
    dict
        ``mae``, ``mae_std``, ``mae_p75``, ``mae_max``, ``mape_pct``, ``mape_std_pct``, ``mape_p75_pct``,
        ``n`` (trees with an estimate) and ``n_failed``; NaN statistics when no tree has one.
    """
    estimates = np.asarray(estimates, dtype=np.float64)
    truths = np.asarray(truths, dtype=np.float64)
    if estimates.shape != truths.shape:
        raise DatrInputError(f"estimates {estimates.shape} and truths {truths.shape} differ in shape")
    valid = np.isfinite(estimates) & np.isfinite(truths)
    absolute = np.abs(estimates[valid] - truths[valid])
    nonzero = truths[valid] != 0
    percent = 100 * absolute[nonzero] / np.abs(truths[valid][nonzero])

    def stats(values: np.ndarray) -> tuple[float, float, float]:
        if len(values) == 0:
            return (float("nan"),) * 3
        return float(np.mean(values)), float(np.std(values)), float(np.percentile(values, 75))

    mae, mae_std, mae_p75 = stats(absolute)
    mape, mape_std, mape_p75 = stats(percent)
    return {
        "mae": mae,
        "mae_std": mae_std,
        "mae_p75": mae_p75,
        "mae_max": float(absolute.max()) if len(absolute) else float("nan"),
        "mape_pct": mape,
        "mape_std_pct": mape_std,
        "mape_p75_pct": mape_p75,
        "n": int(valid.sum()),
        "n_failed": int(np.sum(~np.isfinite(estimates) & np.isfinite(truths))),
    }
