"""K-means by Lloyd iterations from given centres (deterministic)."""

from __future__ import annotations

import numpy as np

from datr_tools.config import cpu_threads


def _nearest(features: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Index of each (finite) feature's nearest centre: brute force for a few centres, a k-d tree for many."""
    if len(centres) <= 64:
        from scipy.cluster.vq import vq

        return vq(features, centres, check_finite=False)[0]
    from scipy.spatial import cKDTree

    return cKDTree(centres).query(features, workers=cpu_threads())[1]


def kmeans(features: np.ndarray, centres: np.ndarray, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Refine ``centres`` by ``iterations`` Lloyd steps; clusters that empty are dropped.

    Parameters
    ----------
    features : ndarray, shape (N, D), float
    centres : ndarray, shape (K, D), float
        Starting centres (e.g. a regular grid, or a sample of the features).
    iterations : int

    Returns
    -------
    centres : ndarray, shape (K', D)
        Final centres, K' <= K.
    labels : ndarray, shape (N,), int
        Index of each feature's centre.
    """
    features = np.asarray(features, dtype=np.float64)
    centres = np.asarray(centres, dtype=np.float64)
    if not (np.isfinite(features).all() and np.isfinite(centres).all()):
        raise ValueError("K-means features and centres must be finite")
    for _ in range(iterations):
        labels = _nearest(features, centres)
        counts = np.bincount(labels, minlength=len(centres))
        used = counts > 0
        sums = np.stack(
            [np.bincount(labels, weights=features[:, k], minlength=len(centres)) for k in range(features.shape[1])],
            axis=1,
        )
        centres = sums[used] / counts[used, None]
    labels = _nearest(features, centres)
    used = np.bincount(labels, minlength=len(centres)) > 0
    renumber = np.cumsum(used) - 1
    return centres[used], renumber[labels]
