"""From crown tokens back to a tree: the seen skeleton joined with an inferred crown, and its surface.

:func:`join_crown` draws the leader above the exit and the primaries it carries, each as a
circular arc with the tokens' start direction, chord and length (:mod:`datr_tools.crown.tokens`), and appends them to
the seen skeleton: one :class:`~datr_tools.skeleton.graph.TreeSkeleton` of the whole tree,
whose traits the trait definitions measure like any other. :func:`inferred_surface` meshes it
with the project's tube mesher and keeps the surface of the inferred nodes that the frame did
not hold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.crown.frame import FrameCut
from datr_tools.crown.tokens import LEADER_FIELDS, PRIMARY_FIELDS, CrownTokens, SeenTree, tilt_rad
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton

MAX_HALF_TURN_RAD = np.radians(75.0)  # a branch bends by at most 150 deg from its start to its tip
# The leader leaves the exit at most this far from the vertical: an extracted leader whose top ran
# into a branch (2 of 23 trees on the tuning seed) would otherwise throw the whole crown sideways.
MAX_LEADER_TILT_RAD = np.radians(20.0)


@dataclass(frozen=True)
class BuildConfig(Config):
    """How inferred branches are drawn (the data engine's values).

    Attributes
    ----------
    node_spacing_cm : float
        Spacing of inferred skeleton nodes (cm).
    branch_taper : float
        Relative radius change from a branch's base to its tip (linear).
    min_radius_cm : float
        No inferred branch is thinner (cm).
    """

    node_spacing_cm: float = 2.0
    branch_taper: float = -0.5
    min_radius_cm: float = 0.5

    def __post_init__(self):
        check_range(self, "node_spacing_cm", low=0.1)
        check_range(self, "branch_taper", low=-1.0, high=0.0)
        check_range(self, "min_radius_cm", low=0.0, low_open=True)


@dataclass(frozen=True)
class JoinedTree:
    """A seen skeleton with an inferred crown (tree frame, metres).

    Attributes
    ----------
    skeleton : TreeSkeleton
        The seen nodes first, as they were, then the inferred ones.
    inferred : ndarray of bool, shape (N,)
        True for the inferred nodes.
    inferred_branch_ids : tuple of int
        The inferred primaries.
    """

    skeleton: TreeSkeleton
    inferred: np.ndarray
    inferred_branch_ids: tuple[int, ...]


def arc_polyline(
    start_m: np.ndarray, start_direction: np.ndarray, chord_direction: np.ndarray, length_m: float, spacing_m: float
) -> np.ndarray:
    """A circular arc of ``length_m`` leaving ``start_m`` along ``start_direction`` whose chord
    points along ``chord_direction``; nodes about ``spacing_m`` apart, shape (M, 3), start first.

    For a circular arc the chord bisects the start and end tangents, so the end tangent is the
    start's mirror image about the chord. A chord more than ``MAX_HALF_TURN_RAD`` off the start is
    brought back to that angle (towards the start direction).
    """
    u0 = np.asarray(start_direction, float) / np.linalg.norm(start_direction)
    chord = np.asarray(chord_direction, float) / np.linalg.norm(chord_direction)
    half = float(np.arccos(np.clip(u0 @ chord, -1.0, 1.0)))
    if half > MAX_HALF_TURN_RAD:
        side = chord - (u0 @ chord) * u0
        side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else _perpendicular(u0)
        chord = np.cos(MAX_HALF_TURN_RAD) * u0 + np.sin(MAX_HALF_TURN_RAD) * side
        half = MAX_HALF_TURN_RAD
    u1 = 2 * (u0 @ chord) * chord - u0
    n = max(2, int(np.ceil(length_m / spacing_m)))
    t = (np.arange(n) + 0.5) / n  # tangents at the middle of each step
    turn = 2 * half
    if turn < 1e-6:
        tangents = np.repeat(u0[None], n, axis=0)
    else:
        tangents = (np.sin((1 - t) * turn)[:, None] * u0 + np.sin(t * turn)[:, None] * u1) / np.sin(turn)
    steps = tangents * (length_m / n)
    return np.vstack([start_m, start_m + np.cumsum(steps, axis=0)])


def _perpendicular(u: np.ndarray) -> np.ndarray:
    other = np.eye(3)[int(np.argmin(np.abs(u)))]
    side = np.cross(u, other)
    return side / np.linalg.norm(side)


def _upright(direction: np.ndarray, max_tilt_rad: float) -> np.ndarray:
    """A unit direction tilted at most ``max_tilt_rad`` from the vertical (its azimuth kept)."""
    if tilt_rad(direction) <= max_tilt_rad:
        return direction / np.linalg.norm(direction)
    return _direction(direction[0], direction[1], max_tilt_rad)


def _direction(cos_az: float, sin_az: float, angle_rad: float) -> np.ndarray:
    """Unit direction of an azimuth (its cos and sin, renormalised) and an angle from the vertical."""
    norm = np.hypot(cos_az, sin_az)
    cos_az, sin_az = (cos_az / norm, sin_az / norm) if norm > 1e-9 else (1.0, 0.0)
    return np.array([np.sin(angle_rad) * cos_az, np.sin(angle_rad) * sin_az, np.cos(angle_rad)])


def _taper(n: int, basal_m: float, taper: float, min_m: float) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)
    return np.maximum(basal_m * (1 + taper * s), min_m)


def _leader(seen: SeenTree, tokens: CrownTokens, config: BuildConfig) -> tuple[np.ndarray, np.ndarray]:
    """Nodes (crown frame, exit excluded) and radii of the leader above the exit."""
    leader = dict(zip(LEADER_FIELDS, tokens.leader, strict=True))
    height, dx, dy = leader["height_m"], leader["top_dx_m"], leader["top_dy_m"]
    top_ratio = leader["top_radius_ratio"]
    chord = np.array([dx, dy, max(height, 0.0)])
    if np.linalg.norm(chord) < config.node_spacing_cm / 100:
        return np.empty((0, 3)), np.empty(0)
    chord_length = float(np.linalg.norm(chord))
    start = _upright(seen.direction, MAX_LEADER_TILT_RAD)
    half = float(np.arccos(np.clip(start @ (chord / chord_length), -1.0, 1.0)))
    half = min(half, MAX_HALF_TURN_RAD)
    length = chord_length * (half / np.sin(half) if half > 1e-6 else 1.0)
    nodes = arc_polyline(seen.exit_m, start, chord, length, config.node_spacing_cm / 100)
    top_radius = seen.exit_diameter_m / 2 * float(np.clip(top_ratio, 0.05, 1.0))
    radii = np.maximum(np.linspace(seen.exit_diameter_m / 2, top_radius, len(nodes)), config.min_radius_cm / 100)
    return nodes[1:], radii[1:]


def _primary(row: np.ndarray, attach_m: np.ndarray, leader_radius_m: float, config: BuildConfig):
    """Nodes (attachment excluded) and radii of one inferred primary (crown frame)."""
    values = dict(zip(PRIMARY_FIELDS, row, strict=True))
    start = _direction(values["cos_azimuth"], values["sin_azimuth"], values["start_angle_rad"])
    chord = _direction(values["cos_azimuth"], values["sin_azimuth"], values["chord_angle_rad"])
    length = max(float(values["length_m"]), 2 * config.node_spacing_cm / 100)
    nodes = arc_polyline(attach_m, start, chord, length, config.node_spacing_cm / 100)
    basal = leader_radius_m * float(np.clip(values["radius_ratio"], 0.05, 1.0))
    radii = _taper(len(nodes), basal, config.branch_taper, config.min_radius_cm / 100)
    return nodes[1:], radii[1:]


class _Growing:
    """Skeleton arrays being appended to."""

    def __init__(self, skeleton: TreeSkeleton):
        self.parts = {
            "positions": [skeleton.positions_m],
            "radii": [skeleton.radii_m],
            "parents": [skeleton.parents],
            "branch_ids": [skeleton.branch_ids],
            "orders": [skeleton.orders],
        }
        self.count = skeleton.n_nodes

    def add(self, nodes: np.ndarray, radii: np.ndarray, parent: int, branch_id: int, order: int) -> np.ndarray:
        """Append a chain of nodes hanging from ``parent``; returns their indices."""
        if len(nodes) == 0:
            return np.empty(0, dtype=np.int64)
        index = self.count + np.arange(len(nodes))
        self.parts["positions"].append(nodes)
        self.parts["radii"].append(radii)
        self.parts["parents"].append(np.concatenate([[parent], index[:-1]]).astype(np.int64))
        self.parts["branch_ids"].append(np.full(len(nodes), branch_id, dtype=np.int64))
        self.parts["orders"].append(np.full(len(nodes), order, dtype=np.int64))
        self.count += len(nodes)
        return index

    def skeleton(self) -> TreeSkeleton:
        return TreeSkeleton(*(np.concatenate(self.parts[k]) for k in self.parts))


def join_crown(
    seen_skeleton: TreeSkeleton,
    seen: SeenTree,
    tokens: CrownTokens,
    cut: FrameCut,
    config: BuildConfig = BuildConfig(),
) -> JoinedTree:
    """The seen skeleton with the crown of ``tokens`` drawn onto it (tree frame, metres).

    Parameters
    ----------
    seen_skeleton : TreeSkeleton
        What the frame saw (tree frame); its nodes stay first and unchanged. The leader's
        highest node must be its last (the skeletons of this package are ordered so).
    seen : SeenTree
        ``seen_tree(seen_skeleton, cut, ...)``.
    tokens : CrownTokens
        A crown (from the prior, or a tree's own).
    cut : FrameCut
    config : BuildConfig
    """
    rotation = np.eye(4)
    rotation[:3, :3] = cut.to_crown
    crown = seen_skeleton.transformed(rotation)
    # crown-frame rows back to the tree frame; the seen nodes are kept as given, not turned twice
    back = lambda nodes: nodes @ cut.to_crown
    grow = _Growing(seen_skeleton)
    exit_node = int(crown.branch_nodes(TRUNK_BRANCH_ID)[-1])
    leader_nodes, leader_radii = _leader(seen, tokens, config)
    added = grow.add(back(leader_nodes), leader_radii, exit_node, TRUNK_BRANCH_ID, 0)
    leader_index = np.concatenate([[exit_node], added])
    leader_positions = np.vstack([crown.positions_m[exit_node], leader_nodes])
    leader_r = np.concatenate([[seen.exit_diameter_m / 2], leader_radii])
    next_id = int(crown.branch_ids.max()) + 1
    inferred_ids = []
    for row in tokens.primaries:
        k = int(np.argmin(np.abs(leader_positions[:, 2] - (seen.exit_m[2] + row[0]))))
        nodes, radii = _primary(row, leader_positions[k], leader_r[k], config)
        grow.add(back(nodes), radii, int(leader_index[k]), next_id, 1)
        inferred_ids.append(next_id)
        next_id += 1
    joined = grow.skeleton()
    inferred = np.arange(joined.n_nodes) >= seen_skeleton.n_nodes
    return JoinedTree(joined, inferred, tuple(inferred_ids))


def crown_skeleton(joined: JoinedTree) -> TreeSkeleton:
    """The inferred part of a joined tree on its own: rooted at the leader's exit (its one seen
    node), then the inferred leader and primaries, which all hang from there."""
    skeleton = joined.skeleton
    leader = skeleton.branch_nodes(TRUNK_BRANCH_ID)
    exit_node = int(leader[~joined.inferred[leader]][-1])
    nodes = np.concatenate([[exit_node], np.flatnonzero(joined.inferred)])
    index = np.full(skeleton.n_nodes, -1)
    index[nodes] = np.arange(len(nodes))
    parents = index[skeleton.parents[nodes]]
    parents[0] = -1
    return TreeSkeleton(
        skeleton.positions_m[nodes],
        skeleton.radii_m[nodes],
        parents,
        skeleton.branch_ids[nodes],
        skeleton.orders[nodes],
    )


def inferred_surface(joined: JoinedTree, cut: FrameCut, *, points_per_m2: float, seed: int = 0) -> np.ndarray:
    """Surface points of the inferred part that the frame did not hold (tree frame), shape (M, 3).

    The inferred part (:func:`crown_skeleton`) is meshed with the project's tube mesher
    (:func:`~datr_tools.skeleton.mesh.tube_mesh`) and sampled uniformly at ``points_per_m2``;
    points inside the camera's image are dropped (what the image holds was the camera's to see).
    """
    import trimesh

    from datr_tools.skeleton.mesh import tube_mesh

    if not joined.inferred.any():
        return np.empty((0, 3))
    mesh = tube_mesh(crown_skeleton(joined))
    count = int(round(points_per_m2 * mesh.area))
    if count == 0:
        return np.empty((0, 3))
    points, _ = trimesh.sample.sample_surface(mesh, count, seed=seed)
    return np.asarray(points[~cut.inside(points)], dtype=np.float64)
