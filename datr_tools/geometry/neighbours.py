"""Neighbour graphs of point clouds: k-nearest-neighbour edges, clusters, and gaps between clusters."""

from __future__ import annotations

import heapq
from typing import TYPE_CHECKING

import numpy as np

from datr_tools.config import cpu_threads

if TYPE_CHECKING:
    import scipy.sparse


def knn_graph(points: np.ndarray, *, neighbours: int, max_edge_m: float) -> scipy.sparse.csr_matrix:
    """Symmetric sparse graph linking each point to its ``neighbours`` nearest within ``max_edge_m``.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
    neighbours : int
        k of the k-nearest-neighbour search (the point itself excluded).
    max_edge_m : float
        Longer edges are left out.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (N, N)
        Edge weights are Euclidean lengths in metres (strictly positive).

    The search runs on :func:`datr_tools.config.cpu_threads` threads.
    """
    from scipy import sparse
    from scipy.spatial import cKDTree

    n = len(points)
    k = min(neighbours + 1, n)
    distance, index = cKDTree(points).query(points, k=k, distance_upper_bound=max_edge_m, workers=cpu_threads())
    rows = np.repeat(np.arange(n), k)
    distance, index = distance.ravel(), index.ravel()
    keep = np.isfinite(distance) & (index != rows) & (index < n)
    # coincident points would give zero weights, which sparse graphs read as missing edges
    weights = np.maximum(distance[keep], 1e-9)
    graph = sparse.coo_matrix((weights, (rows[keep], index[keep])), shape=(n, n)).tocsr()
    return graph.maximum(graph.T).tocsr()


def components(graph: scipy.sparse.spmatrix) -> np.ndarray:
    """Connected-component label of each node of an undirected graph, shape (N,), int."""
    from scipy.sparse import csgraph

    return csgraph.connected_components(graph, directed=False)[1]


def gap_links(points: np.ndarray, labels: np.ndarray, *, start: int, max_gap_m: float) -> list[tuple[int, int, float]]:
    """Chain clusters to cluster ``start`` across gaps of at most ``max_gap_m``.

    Each cluster is linked through the shortest gap to the clusters linked before it, nearest
    first (Prim's order: the links form a minimum spanning tree of the clusters, with the gap
    between two clusters the distance of their closest pair of points). A fragment beside the
    upper trunk is so linked to the upper trunk, not to a farther cluster met first.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        Metres.
    labels : ndarray, shape (N,), int
        Cluster of each point (e.g. :func:`components`).
    start : int
        The cluster the chain grows from.
    max_gap_m : float
        Longest gap bridged, metres.

    Returns
    -------
    list of (i, j, distance_m)
        One link per reached cluster other than ``start``, in the order they were linked: point
        ``i`` in an earlier cluster, point ``j`` in the newly linked one. Clusters never reached
        get no link.
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(int(labels.max()) + 2))
    pending = labels != start
    gap = np.full(len(points), np.inf)
    source = np.full(len(points), -1, dtype=np.int64)
    queue: list[tuple[float, int]] = []

    def link_from(label: int) -> None:
        members = order[bounds[label] : bounds[label + 1]]
        lower, upper = points[members].min(axis=0) - max_gap_m, points[members].max(axis=0) + max_gap_m
        near = np.flatnonzero(pending & np.all((points >= lower) & (points <= upper), axis=1))
        if not len(near):
            return
        distance, nearest = cKDTree(points[members]).query(points[near], distance_upper_bound=max_gap_m)
        better = distance < gap[near]
        for j, d, k in zip(near[better], distance[better], nearest[better], strict=True):
            gap[j], source[j] = d, members[k]
            heapq.heappush(queue, (float(d), int(j)))

    link_from(int(start))
    links = []
    while queue:
        distance, j = heapq.heappop(queue)
        if not pending[j] or distance > gap[j]:
            continue
        links.append((int(source[j]), j, distance))
        label = int(labels[j])
        pending[order[bounds[label] : bounds[label + 1]]] = False
        link_from(label)
    return links
