"""Neighbour graphs of point clouds: k-nearest-neighbour edges, clusters, and gaps between clusters."""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree


def knn_graph(points: np.ndarray, *, neighbours: int, max_edge_m: float) -> sparse.csr_matrix:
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
    """
    n = len(points)
    k = min(neighbours + 1, n)
    distance, index = cKDTree(points).query(points, k=k, distance_upper_bound=max_edge_m, workers=-1)
    rows = np.repeat(np.arange(n), k)
    distance, index = distance.ravel(), index.ravel()
    keep = np.isfinite(distance) & (index != rows) & (index < n)
    # coincident points would give zero weights, which sparse graphs read as missing edges
    weights = np.maximum(distance[keep], 1e-9)
    graph = sparse.coo_matrix((weights, (rows[keep], index[keep])), shape=(n, n)).tocsr()
    return graph.maximum(graph.T).tocsr()


def components(graph: sparse.spmatrix) -> np.ndarray:
    """Connected-component label of each node of an undirected graph, shape (N,), int."""
    return csgraph.connected_components(graph, directed=False)[1]


def gap_links(points: np.ndarray, labels: np.ndarray, *, start: int, max_gap_m: float) -> list[tuple[int, int, float]]:
    """Chain clusters to cluster ``start`` across gaps of at most ``max_gap_m``.

    Grows the set of reached clusters from ``start``: each round links every unreached cluster
    that has a point within ``max_gap_m`` of the clusters reached in the previous round, through
    its closest pair of points.

    Returns
    -------
    list of (i, j, distance_m)
        One link per reached cluster other than ``start``: point ``i`` in the reached set,
        point ``j`` in the newly linked cluster. Clusters never reached get no link.
    """
    links = []
    reached = set([int(start)])
    frontier = np.flatnonzero(labels == start)
    pending = np.flatnonzero(labels != start)
    while len(pending) and len(frontier):
        distance, nearest = cKDTree(points[frontier]).query(points[pending], distance_upper_bound=max_gap_m)
        close = np.isfinite(distance)
        if not close.any():
            break
        new_frontier = []
        candidates, candidate_distance, candidate_nearest = pending[close], distance[close], nearest[close]
        for label in np.unique(labels[candidates]):
            members = labels[candidates] == label
            best = int(np.argmin(candidate_distance[members]))
            j = int(candidates[members][best])
            links.append((int(frontier[candidate_nearest[members][best]]), j, float(candidate_distance[members][best])))
            reached.add(int(label))
            new_frontier.append(np.flatnonzero(labels == label))
        frontier = np.concatenate(new_frontier)
        pending = pending[~np.isin(labels[pending], list(reached))]
    return links
