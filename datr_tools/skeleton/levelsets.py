"""Skeletonisation by geodesic level sets on a neighbour graph (TreeQSM / Xu et al. 2007 class).

The cloud (tree frame: metres, z up, base at the origin) becomes a k-nearest-neighbour graph;
clusters of the graph separated by less than ``max_gap_cm`` are bridged through their closest
points (occlusion gaps of a one-sided view). Dijkstra from the points at the base (the tree
frame's origin) gives every point its geodesic distance from the base. Points are binned by that distance into level sets of
width ``level_width_cm``; the connected pieces of each level set are the skeleton's nodes, and
each piece hangs from the piece that holds the Dijkstra predecessor of its nearest-to-base point.
That tree of pieces is the skeleton: a node sits at the centre of a circle fitted to its piece
in the plane across the branch (robust on the half arcs one camera sees), with that circle's
radius. Side chains shorter than ``min_twig_length_cm`` beyond the parent's surface are noise
and are pruned; the rest is split into branches — the trunk runs from the base to the highest
node, and every other branch follows, at each fork, the child with the longest path beyond it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.geometry.neighbours import components, gap_links, knn_graph
from datr_tools.skeleton.graph import TreeSkeleton


@dataclass(frozen=True)
class SkeletonConfig(Config):
    """Options of :func:`skeletonize`.

    Attributes
    ----------
    neighbours : int
        k of the neighbour graph.
    max_edge_cm : float
        Longest edge of the neighbour graph.
    max_gap_cm : float
        Pieces of the cloud closer than this to the tree are bridged (occlusions); farther ones dropped.
    level_width_cm : float
        Width of the geodesic level sets (the skeleton's node spacing).
    base_height_cm : float
        Points this close above the base (the point nearest the origin) ...
    base_reach_cm : float
        ... and this close to it are the sources of the geodesic distance.
    min_twig_length_cm : float
        Side chains reaching less than this beyond the parent branch's surface are pruned.
    min_fit_points : int
        Fewest points of a piece for a circle fit; smaller pieces use the centroid and the
        parent's radius.
    junction_margin_cm : float
        A branch forking from another branch less than this beyond the trunk's surface left
        the trunk itself (two branches that part late): it is re-attached to the trunk.
    """

    neighbours: int = 10
    max_edge_cm: float = 3.0
    max_gap_cm: float = 30.0
    level_width_cm: float = 2.0
    base_height_cm: float = 2.0
    base_reach_cm: float = 15.0
    min_twig_length_cm: float = 2.5
    min_fit_points: int = 8
    junction_margin_cm: float = 3.0


@dataclass(frozen=True)
class SkeletonResult:
    """A skeleton fitted to a cloud, with the pieces it came from.

    Attributes
    ----------
    skeleton : TreeSkeleton
        Tree frame, metres.
    point_nodes : ndarray, shape (N,), int64
        Skeleton node of each input point (-1 for points not reached or pruned).
    geodesic_m : ndarray, shape (N,), float64
        Geodesic distance of each input point from the base (inf where not reached).
    """

    skeleton: TreeSkeleton
    point_nodes: np.ndarray
    geodesic_m: np.ndarray


def fit_circle_2d(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Algebraic (Kasa) least-squares circle through 2-D points: centre (2,) and radius.

    Exact on any arc of a circle, half arcs included; returns a nan radius when the points
    are collinear.
    """
    design = np.column_stack([2 * xy, np.ones(len(xy))])
    target = np.sum(xy**2, axis=1)
    solution, *_ = np.linalg.lstsq(design, target, rcond=None)
    centre = solution[:2]
    squared = solution[2] + centre @ centre
    return centre, float(np.sqrt(squared)) if squared > 0 else float("nan")


def plane_basis(direction: np.ndarray) -> np.ndarray:
    """Two unit vectors (2, 3) spanning the plane across ``direction``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    return np.stack([u, np.cross(direction, u)])


def _fit_piece(points: np.ndarray, direction: np.ndarray, *, min_points: int) -> tuple[np.ndarray, float]:
    """Centre and radius of a level-set piece from a circle fit across the branch direction."""
    centroid = points.mean(axis=0)
    if len(points) < min_points:
        return centroid, float("nan")
    basis = plane_basis(direction)
    local = (points - centroid) @ basis.T
    centre, radius = fit_circle_2d(local)
    extent = float(np.max(np.linalg.norm(local, axis=1)))
    # a fit is trusted only when it is a circle of about the piece's size near the piece
    if not np.isfinite(radius) or radius > 1.5 * extent or np.linalg.norm(centre) > 1.5 * extent:
        return centroid, extent if extent > 0 else float("nan")
    return centroid + centre @ basis, radius


def skeletonize(points_m: np.ndarray, *, config: SkeletonConfig = SkeletonConfig()) -> SkeletonResult:
    """Fit a :class:`TreeSkeleton` to a tree cloud by geodesic level sets.

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        The tree in the tree frame (metres, z up, trunk base at the origin), e.g. from
        :func:`~datr_tools.skeleton.preprocess.preprocess_cloud`. Not modified.
    config : SkeletonConfig

    Returns
    -------
    SkeletonResult
        The skeleton (branch 0 the trunk, orders by attachment) and each point's node.
    """
    from scipy import sparse
    from scipy.sparse import csgraph

    points = np.asarray(points_m, dtype=np.float64)
    n = len(points)
    if n < 10:
        raise DatrInputError(f"too few points to skeletonise ({n})")
    graph = knn_graph(points, neighbours=config.neighbours, max_edge_m=config.max_edge_cm / 100)
    labels = components(graph)
    # the trunk's base is the tree frame's origin (preprocessing put it there), not necessarily the
    # lowest point: a drooping branch may reach the ground beside the trunk
    root = int(np.argmin(np.linalg.norm(points, axis=1)))
    links = gap_links(points, labels, start=int(labels[root]), max_gap_m=config.max_gap_cm / 100)
    if links:
        i, j, d = (np.array(v) for v in zip(*links, strict=True))
        bridges = sparse.coo_matrix((np.maximum(d, 1e-9), (i, j)), shape=(n, n)).tocsr()
        graph = graph.maximum(bridges).maximum(bridges.T).tocsr()

    near_base = np.linalg.norm(points - points[root], axis=1) <= config.base_reach_cm / 100
    sources = np.flatnonzero(
        (points[:, 2] <= points[root, 2] + config.base_height_cm / 100) & (labels == labels[root]) & near_base
    )
    geodesic, predecessors, _ = csgraph.dijkstra(
        graph, directed=False, indices=sources, min_only=True, return_predecessors=True
    )
    reached = np.isfinite(geodesic)

    width = config.level_width_cm / 100
    level = np.where(reached, np.floor(np.where(reached, geodesic, 0) / width), -1).astype(np.int64)
    same = graph.tocoo()
    keep = (level[same.row] == level[same.col]) & (level[same.row] >= 0)
    within = sparse.coo_matrix((np.ones(int(keep.sum())), (same.row[keep], same.col[keep])), shape=(n, n))
    piece = components(within)
    piece[~reached] = -1
    pieces, piece = np.unique(piece, return_inverse=True)
    piece = piece - (1 if pieces[0] == -1 else 0)
    piece[~reached] = -1
    n_pieces = int(piece.max()) + 1

    members = np.flatnonzero(reached)
    order = members[np.lexsort((geodesic[members], piece[members]))]
    starts = np.searchsorted(piece[order], np.arange(n_pieces))
    entry = order[starts]  # the nearest-to-base point of each piece
    entry_predecessor = predecessors[entry]
    parent_piece = np.where(entry_predecessor >= 0, piece[np.maximum(entry_predecessor, 0)], -1)
    bridge_pairs = {(int(i), int(j)) for i, j, _ in links} | {(int(j), int(i)) for i, j, _ in links}
    bridged = np.array(
        [(int(p), int(e)) in bridge_pairs for p, e in zip(entry_predecessor, entry, strict=True)], dtype=bool
    )
    return _build_skeleton(points, piece, parent_piece, bridged, geodesic, config)


def _piece_geometry(points, piece, parent_piece, bridged, children, topological, config):
    """Centre, radius, direction and tip overshoot of every piece."""
    n_pieces = len(parent_piece)
    valid = piece >= 0
    counts = np.bincount(piece[valid], minlength=n_pieces)
    centroids = (
        np.stack([np.bincount(piece[valid], weights=points[valid, k], minlength=n_pieces) for k in range(3)], axis=1)
        / counts[:, None]
    )
    # a piece's direction comes from its parent; the root's and those reached across a gap from their first child
    direction = np.tile([0.0, 0.0, 1.0], (n_pieces, 1))
    for node in topological:
        parent = parent_piece[node]
        if parent >= 0 and not bridged[node]:
            direction[node] = centroids[node] - centroids[parent]
        elif children[node]:
            direction[node] = centroids[children[node][0]] - centroids[node]
    norm = np.linalg.norm(direction, axis=1)
    direction = np.where(norm[:, None] > 0, direction / np.maximum(norm, 1e-12)[:, None], [0.0, 0.0, 1.0])

    sorted_points = np.argsort(piece, kind="stable")
    bounds = np.searchsorted(piece[sorted_points], np.arange(n_pieces + 1))
    centres = centroids.copy()
    radii = np.full(n_pieces, np.nan)
    beyond = np.zeros(n_pieces)  # how far a piece's points reach past its centre along the branch
    for node in range(n_pieces):
        members = sorted_points[bounds[node] : bounds[node + 1]]
        centres[node], radii[node] = _fit_piece(points[members], direction[node], min_points=config.min_fit_points)
        beyond[node] = max(float(np.max((points[members] - centres[node]) @ direction[node])), 0.0)
    for node in topological:  # small pieces inherit the radius of their parent
        if not np.isfinite(radii[node]):
            parent = parent_piece[node]
            radii[node] = radii[parent] if parent >= 0 else 0.0
    return centres, radii, direction, beyond


def _build_skeleton(points, piece, parent_piece, bridged, geodesic, config) -> SkeletonResult:
    n_pieces = len(parent_piece)
    counts = np.bincount(piece[piece >= 0], minlength=n_pieces)
    roots = np.flatnonzero(parent_piece < 0)
    root = int(roots[np.argmax(counts[roots])])
    # extra source pieces at the base (a split first level) hang from the main one
    parent_piece = parent_piece.copy()
    parent_piece[roots[roots != root]] = root
    children: list[list[int]] = [[] for _ in range(n_pieces)]
    for child, parent in enumerate(parent_piece):
        if parent >= 0:
            children[parent].append(child)
    order = [root]
    for node in order:
        order.extend(children[node])
    topological = np.array(order)
    centres, radii, direction, beyond = _piece_geometry(
        points, piece, parent_piece, bridged, children, topological, config
    )

    # longest path beyond each node, and the highest point of its subtree
    reach = np.zeros(n_pieces)
    top = centres[:, 2].copy()
    for node in topological[::-1]:
        parent = parent_piece[node]
        if parent >= 0:
            step = float(np.linalg.norm(centres[node] - centres[parent]))
            reach[parent] = max(reach[parent], reach[node] + step)
            top[parent] = max(top[parent], top[node])

    # prune short side chains (noise, bumps); the child with the longest reach always stays
    alive = np.zeros(n_pieces, dtype=bool)
    alive[root] = True
    for node in topological:
        kids = children[node]
        if not alive[node] or not kids:
            continue
        lengths = [reach[k] + float(np.linalg.norm(centres[k] - centres[node])) for k in kids]
        main = int(np.argmax(lengths))
        for index, kid in enumerate(kids):
            alive[kid] = index == main or lengths[index] - radii[node] >= config.min_twig_length_cm / 100

    # a piece reached across a gap continues its parent's branch only if it lies ahead of it
    margin = config.junction_margin_cm / 100
    continues = np.ones(n_pieces, dtype=bool)
    for bridged_node in np.flatnonzero(bridged):
        parent = parent_piece[bridged_node]
        if parent >= 0:
            continues[bridged_node] = (
                _ray_distance(centres[bridged_node], -direction[bridged_node], centres[parent])[0]
                <= radii[parent] + margin
            )
    chains = _chains(children, centres, reach, top, alive, continues, root)
    chains = _reattach_to_trunk(chains, centres, radii, direction, bridged, margin, config.max_gap_cm / 100)
    chains = _drop_trunk_fragments(chains, centres, radii, bridged, margin)
    return _emit(points, piece, chains, centres, radii, direction, beyond, geodesic)


def _ray_distance(origin: np.ndarray, direction: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance of points (K, 3) (or one point) from the ray ``origin + t direction`` (t >= 0), and their t."""
    relative = np.atleast_2d(targets) - origin
    t = np.maximum(relative @ direction, 0.0)
    distance = np.linalg.norm(relative - np.outer(t, direction), axis=1)
    return (distance, t) if np.ndim(targets) == 2 else (distance[0], t[0])


def _chains(children, centres, reach, top, alive, continues, root) -> list[dict]:
    """Branches of the piece tree: the trunk follows the highest subtree, others the longest path."""
    chains: list[dict] = []
    queue = [(root, -1, -1)]  # (first piece, parent chain, attachment piece)
    while queue:
        start, parent_chain, attachment = queue.pop(0)
        is_trunk = parent_chain < 0
        index = len(chains)
        pieces = [start]
        while True:
            node = pieces[-1]
            kids = [k for k in children[node] if alive[k]]
            # the trunk goes on to the tree's top even across an occlusion gap it is not aimed at
            ahead = kids if is_trunk else [k for k in kids if continues[k]]
            if not ahead:
                queue.extend((kid, index, node) for kid in kids)
                break
            if is_trunk:
                main = _trunk_continuation(ahead, pieces, centres, top)
            else:
                main = max(ahead, key=lambda k: reach[k] + float(np.linalg.norm(centres[k] - centres[node])))
            queue.extend((kid, index, node) for kid in kids if kid != main)
            pieces.append(main)
        chains.append({"pieces": pieces, "parent": parent_chain, "attachment": attachment})
    return chains


TRUNK_TIE_M = 0.2  # subtrees whose tops lie this close are equally high: the straighter one is the trunk


def _trunk_continuation(kids: list[int], path: list[int], centres, top) -> int:
    """The child that continues the trunk: the one reaching highest; among those reaching about as
    high (a crown cut by the frame's top edge, where every branch reaches it), the one that
    continues the trunk's direction over its last ten pieces."""
    highest = max(top[k] for k in kids)
    tied = [k for k in kids if top[k] >= highest - TRUNK_TIE_M]
    if len(tied) == 1:
        return tied[0]
    heading = centres[path[-1]] - centres[path[max(0, len(path) - 10)]]
    if np.linalg.norm(heading) < 1e-9:
        heading = np.array([0.0, 0.0, 1.0])
    heading = heading / np.linalg.norm(heading)

    def alignment(kid: int) -> float:
        step = centres[kid] - centres[path[-1]]
        return float(step @ heading / max(np.linalg.norm(step), 1e-12))

    return max(tied, key=alignment)


def _reattach_to_trunk(
    chains: list[dict], centres, radii, direction, bridged, margin_m: float, max_gap_m: float
) -> list[dict]:
    """Hang each branch from what it left: the trunk for branches found on another branch, the
    branch it continues for pieces found across a gap.

    Three cases: a branch forking off another branch right at the trunk's surface (two branches
    that part late) hangs from the trunk; a piece reached across a gap (its base hidden) whose
    line, drawn back from its first piece, meets the tip of an earlier branch before the trunk
    continues that branch (a branch pointing at the camera, broken into pieces, is one branch);
    otherwise one whose line meets the trunk within the gap limit hangs from the trunk.
    """
    trunk = np.array(chains[0]["pieces"])
    for index, chain in enumerate(chains[1:], start=1):
        if chain["parent"] == 0 and not bridged[chain["pieces"][0]]:
            continue
        first = chain["pieces"][0]
        distance = np.linalg.norm(centres[trunk] - centres[chain["attachment"]], axis=1)
        nearest = int(np.argmin(distance))
        if chain["parent"] > 0 and distance[nearest] <= radii[trunk[nearest]] + margin_m:
            chain["parent"], chain["attachment"] = 0, int(trunk[nearest])
            continue
        if not bridged[first]:
            continue
        off_ray, along = _ray_distance(centres[first], -direction[first], centres[trunk])
        hits = np.flatnonzero((off_ray <= radii[trunk] + margin_m) & (along <= max_gap_m + radii[trunk]))
        trunk_along = float(along[hits].min()) if len(hits) else np.inf
        # earlier chains only: a continuation comes after what it continues, and no cycle forms
        tips = np.array([c["pieces"][-1] for c in chains[1:index]], dtype=np.int64)
        if len(tips):
            tip_off, tip_along = _ray_distance(centres[first], -direction[first], centres[tips])
            met = np.flatnonzero(
                (tip_off <= radii[tips] + margin_m) & (tip_along <= max_gap_m) & (tip_along < trunk_along)
            )
            if len(met):
                best = int(met[np.argmin(tip_along[met])])
                chain["parent"], chain["attachment"] = best + 1, int(tips[best])
                continue
        if len(hits):
            chain["parent"], chain["attachment"] = 0, int(trunk[hits[np.argmin(off_ray[hits])]])
    return chains


def _drop_trunk_fragments(chains: list[dict], centres, radii, bridged, margin_m: float) -> list[dict]:
    """Remove side chains of the trunk that lie along it: pieces of a trunk hidden in part
    (behind a branch, reached across a gap) or split in two by a knot or a gap in the depth, not
    branches. Their own side chains hang from the trunk instead."""
    trunk = np.array(chains[0]["pieces"])
    dropped = set()
    for index, chain in enumerate(chains[1:], start=1):
        if chain["parent"] != 0:
            continue
        distance = np.linalg.norm(centres[chain["pieces"]][:, None, :] - centres[trunk][None, :, :], axis=2)
        nearest = np.argmin(distance, axis=1)
        if np.all(distance[np.arange(len(nearest)), nearest] <= radii[trunk[nearest]] + margin_m):
            dropped.add(index)
    if not dropped:
        return chains
    kept = [c for i, c in enumerate(chains) if i not in dropped]
    renumber = {old: new for new, old in enumerate(i for i in range(len(chains)) if i not in dropped)}
    for chain in kept[1:]:
        if chain["parent"] in dropped:
            nearest = int(np.argmin(np.linalg.norm(centres[trunk] - centres[chain["attachment"]], axis=1)))
            chain["parent"], chain["attachment"] = 0, int(trunk[nearest])
        chain["parent"] = renumber[chain["parent"]]
    return kept


def _emit(points, piece, chains, centres, radii, direction, beyond, geodesic) -> SkeletonResult:
    """A topologically ordered TreeSkeleton from the branch chains (parents before children)."""
    positions, node_radii, parents, branch_ids, orders = [], [], [], [], []
    node_of_piece = np.full(len(centres), -1)
    chain_order = np.zeros(len(chains), dtype=int)

    def add(position, radius, parent, branch, order):
        positions.append(position)
        node_radii.append(radius)
        parents.append(parent)
        branch_ids.append(branch)
        orders.append(order)
        return len(positions) - 1

    # the trunk starts at the base: the root piece's centre dropped to the base's height
    trunk = chains[0]["pieces"]
    base = centres[trunk[0]].copy()
    base[2] = min(base[2], 0.0)
    queue = [0]
    branch = 0
    while queue:
        index = queue.pop(0)
        chain = chains[index]
        order = 0 if index == 0 else chain_order[chain["parent"]] + 1
        chain_order[index] = order
        previous = add(base, radii[trunk[0]], -1, branch, 0) if index == 0 else node_of_piece[chain["attachment"]]
        for node in chain["pieces"]:
            previous = node_of_piece[node] = add(centres[node], radii[node], previous, branch, order)
        tip = chain["pieces"][-1]
        if beyond[tip] > 0:
            add(centres[tip] + beyond[tip] * direction[tip], radii[tip], previous, branch, order)
        branch += 1
        queue.extend(c for c in range(1, len(chains)) if chains[c]["parent"] == index)

    skeleton = TreeSkeleton(
        np.array(positions), np.array(node_radii), np.array(parents), np.array(branch_ids), np.array(orders)
    )
    point_nodes = np.where(piece >= 0, node_of_piece[np.maximum(piece, 0)], -1)
    return SkeletonResult(skeleton, point_nodes, geodesic)
