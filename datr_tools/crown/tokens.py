"""What the frame saw of a tree and what it cut off, as numbers: the crown prior's condition and targets.

Both come from a :class:`~datr_tools.skeleton.graph.TreeSkeleton` in the tree frame and the
:class:`~datr_tools.crown.frame.FrameCut`, so that one function describes a synthetic tree's
exact skeleton clipped to the frame (training) and the skeleton extracted from a reconstruction
(inference). Everything is in the crown frame (:mod:`datr_tools.crown.frame`), metres and radians.

- :class:`SeenTree` (the condition): the leader where the frame cuts it (its top node seen: the
  **exit**; position, direction, radius), the trunk diameter, where the camera stands, and one
  row per seen primary (:data:`SEEN_FIELDS`).
- :class:`CrownTokens` (what the prior samples): the leader above the exit (:data:`LEADER_FIELDS`,
  with how many counted primaries below the exit the seen tree lacks: an extraction misses some,
  hidden behind the trunk or merged), and the primaries it carries (:data:`PRIMARY_FIELDS`, lowest first). The seen primaries that
  leave the frame are not continued: on the engine's trees, continuing them with their true
  lengths moved the whole-tree Chamfer distance by 0.0003 m (0.0315 to 0.0312 m, 36 cut trees),
  against 0.148 m without a crown.

A branch is described by its start (the crotch segment's direction, as the trait definition
fits it), its chord (attachment to tip), its arc length and its basal radius; the builder
(:mod:`datr_tools.crown.build`) draws it back as a circular arc with those ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.crown.frame import FrameCut
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton
from datr_tools.traits.definitions import TraitConfig, initial_direction
from datr_tools.traits.view import CameraView, silhouette_width

SEEN_FIELDS = (
    "dz_m",  # attachment height less the exit's
    "cos_azimuth",  # of the start direction, crown frame (+y: away from the camera)
    "sin_azimuth",
    "length_m",  # arc length as seen
    "start_angle_rad",  # start direction from the vertical
    "radius_m",  # basal radius
    "at_edge",  # 1 when the branch leaves the frame (its seen tip lies at the image's edge)
    "tip_dz_m",  # seen tip height less the exit's
)
PRIMARY_FIELDS = (
    "dz_m",  # attachment height above the exit
    "cos_azimuth",
    "sin_azimuth",
    "length_m",
    "start_angle_rad",
    "chord_angle_rad",  # attachment-to-tip direction from the vertical
    "radius_ratio",  # basal radius over the leader's radius at the attachment
)
LEADER_FIELDS = (
    "height_m",  # leader top above the exit
    "top_dx_m",  # leader top less the exit, crown frame
    "top_dy_m",
    "top_radius_ratio",  # leader radius at its top over its radius at the exit
    "missed_primaries",  # counted primaries below the exit that the seen tree lacks (the extraction missed)
)
CONDITION_FIELDS = (
    "exit_z_m",
    "direction_x",
    "direction_y",
    "direction_z",
    "exit_diameter_m",
    "trunk_diameter_m",
    "exit_to_trunk_ratio",
    "taper_per_m",  # slope of the leader's diameter with height, over the trunk diameter (1/m)
    "taper_top_m",  # where that line would reach TAPER_TOP_RATIO of its diameter at the ground
    "camera_y_m",
    "camera_z_m",
    "top_normal_y",
    "top_normal_z",
    "seen_primaries",
    "seen_at_edge",
)
# Young trees taper to about 60 % of their base diameter at the top (the data engine's -0.4 and
# AppleQSM's trunks); where the leader's line reaches that is a direct cue to its length.
TAPER_TOP_RATIO = 0.6
TAPER_TOP_MAX_M = 8.0
LEADER_SPAN_M = 0.5  # the leader's direction at the exit: over its top 50 cm seen
PROFILE_FROM_M = 0.35  # the leader's diameter profile: from this height (above the graft union) to the exit
PROFILE_ABOVE, PROFILE_BELOW = 0.06, 0.12  # the clean profile: within these shares of its line
# Where a leader that turns at its top last ran upright: a line over this much of it, short
# enough that a turn of 10 cm tilts it (leader_below_turn).
TURN_SPAN_M = 0.2
EDGE_MARGIN = 0.005  # a seen tip this close to the image's edge (share of the image height) leaves the frame


@dataclass(frozen=True)
class SeenTree:
    """What the frame saw (the crown prior's condition), crown frame, metres.

    Attributes
    ----------
    exit_m : ndarray, shape (3,)
        The leader's highest seen node.
    direction : ndarray, shape (3,)
        Unit direction of the leader's top ``LEADER_SPAN_M`` seen, upwards.
    exit_diameter_m : float
        The leader's diameter at the exit: a robust line through its diameter profile
        (:func:`leader_profile`) from ``PROFILE_FROM_M`` up.
    taper_per_m : float
        That line's slope over the trunk diameter (1/m; the data engine's trunks taper
        linearly, so it says how long the leader is).
    trunk_diameter_m : float
        Trunk diameter at the trait definition's height.
    camera_m : ndarray, shape (3,)
        The camera centre.
    top_normal : ndarray, shape (3,)
        Unit normal of the plane of the image's top edge, pointing into the frame.
    primaries : ndarray, shape (P, len(SEEN_FIELDS))
        One row per seen primary, lowest attachment first.
    primary_ids : ndarray, shape (P,), int
        Their branch ids in the seen skeleton.
    """

    exit_m: np.ndarray
    direction: np.ndarray
    exit_diameter_m: float
    taper_per_m: float
    trunk_diameter_m: float
    camera_m: np.ndarray
    top_normal: np.ndarray
    primaries: np.ndarray
    primary_ids: np.ndarray

    def taper_top_m(self) -> float:
        """Height (m) at which the leader's diameter line reaches ``TAPER_TOP_RATIO`` of its value
        at the ground (``TAPER_TOP_MAX_M`` for a line that does not narrow)."""
        slope = self.taper_per_m * self.trunk_diameter_m
        if slope >= -1e-6:
            return TAPER_TOP_MAX_M
        ground = self.exit_diameter_m - slope * self.exit_m[2]
        return float(
            np.clip(self.exit_m[2] + (TAPER_TOP_RATIO * ground - self.exit_diameter_m) / slope, 0, TAPER_TOP_MAX_M)
        )

    def condition(self) -> np.ndarray:
        """The global condition, shape (len(CONDITION_FIELDS),), float64."""
        return np.array(
            [
                self.exit_m[2],
                *self.direction,
                self.exit_diameter_m,
                self.trunk_diameter_m,
                self.exit_diameter_m / max(self.trunk_diameter_m, 1e-6),
                self.taper_per_m,
                self.taper_top_m(),
                self.camera_m[1],
                self.camera_m[2] - self.exit_m[2],
                self.top_normal[1],
                self.top_normal[2],
                len(self.primaries),
                float(self.primaries[:, SEEN_FIELDS.index("at_edge")].sum()) if len(self.primaries) else 0.0,
            ]
        )


@dataclass(frozen=True)
class CrownTokens:
    """A crown: the leader above the exit and its primaries (crown frame, metres, radians).

    Attributes
    ----------
    leader : ndarray, shape (len(LEADER_FIELDS),)
    primaries : ndarray, shape (Q, len(PRIMARY_FIELDS))
        Lowest attachment first.
    """

    leader: np.ndarray
    primaries: np.ndarray

    def leader_height_m(self) -> float:
        """How far the leader rises above the exit (m, never below 0)."""
        return max(float(self.leader[LEADER_FIELDS.index("height_m")]), 0.0)

    def added_count(self, *, min_length_m: float) -> int:
        """The primaries this crown adds to the seen count: those above the exit at least
        ``min_length_m`` long (m) and the ones below it the extraction missed."""
        missed = max(0, round(float(self.leader[LEADER_FIELDS.index("missed_primaries")])))
        return missed + int(np.sum(self.primaries[:, PRIMARY_FIELDS.index("length_m")] >= min_length_m))


def _polyline(skeleton: TreeSkeleton, branch_id: int) -> np.ndarray:
    return skeleton.branch_polyline(branch_id)


def _arc(polyline: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))])


def tilt_rad(direction: np.ndarray) -> float:
    """Angle (rad) of a direction (3,), of any length, from the vertical (+z)."""
    return float(np.arccos(np.clip(direction[2] / max(float(np.linalg.norm(direction)), 1e-12), -1.0, 1.0)))


def _angles(direction: np.ndarray) -> tuple[float, float, float]:
    """(cos, sin) of the azimuth and the angle from the vertical (rad) of a unit direction."""
    horizontal = np.linalg.norm(direction[:2])
    cos_az, sin_az = (direction[:2] / horizontal) if horizontal > 1e-9 else (1.0, 0.0)
    return float(cos_az), float(sin_az), tilt_rad(direction)


def _top_direction(positions: np.ndarray, span_m: float = LEADER_SPAN_M) -> np.ndarray:
    """Upward unit direction of a line fitted to the top ``span_m`` of a polyline (M, 3)."""
    span = positions[_arc(positions) >= _arc(positions)[-1] - span_m]
    if len(span) < 2:
        span = positions[-2:]
    if len(span) < 2:
        return np.array([0.0, 0.0, 1.0])
    direction = np.linalg.svd(span - span.mean(axis=0), full_matrices=False)[2][0]
    return direction if direction[2] >= 0 else -direction


def leader_exit(skeleton: TreeSkeleton) -> tuple[int, np.ndarray]:
    """The leader's top node and its upward unit direction (a line fitted to its top ``LEADER_SPAN_M``)."""
    nodes = skeleton.branch_nodes(TRUNK_BRANCH_ID)
    return int(nodes[-1]), _top_direction(skeleton.positions_m[nodes])


def leader_below_turn(skeleton: TreeSkeleton, *, max_tilt_rad: float) -> TreeSkeleton | None:
    """The skeleton with its leader ended where it last ran upright, for a leader that turns
    sideways at its top (the extraction followed a side branch from the leader to the frame's edge).

    The new top is the highest leader node, ``LEADER_SPAN_M`` or more up the leader, whose
    ``TURN_SPAN_M`` below (a fitted line, as :func:`leader_exit` fits its span) tilts at most
    ``max_tilt_rad`` from the vertical. The leader's
    nodes above it become a primary branch (a new branch id, order 1), and the branches they
    carry go one order up. Positions and radii are untouched.

    Parameters
    ----------
    skeleton : TreeSkeleton
        Tree frame (z up), the leader's nodes ordered from the base up.
    max_tilt_rad : float

    Returns
    -------
    TreeSkeleton or None
        A new skeleton; None when no node below the top runs upright, or when the top itself does.
    """
    nodes = skeleton.branch_nodes(TRUNK_BRANCH_ID)
    positions = skeleton.positions_m[nodes]
    arc = _arc(positions)
    upright = [
        k
        for k in range(len(nodes))
        if arc[k] >= LEADER_SPAN_M and tilt_rad(_top_direction(positions[: k + 1], TURN_SPAN_M)) <= max_tilt_rad
    ]
    if not upright or upright[-1] == len(nodes) - 1:
        return None
    moved = np.zeros(skeleton.n_nodes, dtype=bool)
    moved[nodes[upright[-1] + 1 :]] = True
    carried = moved.copy()  # the moved nodes and every node hanging from them
    for node in range(1, skeleton.n_nodes):
        carried[node] |= carried[skeleton.parents[node]]
    branch_ids = np.where(moved, int(skeleton.branch_ids.max()) + 1, skeleton.branch_ids)
    orders = np.where(moved, 1, skeleton.orders + carried)
    return TreeSkeleton(skeleton.positions_m, skeleton.radii_m, skeleton.parents, branch_ids, orders)


def leader_profile(skeleton: TreeSkeleton, view: CameraView | None = None, *, step_m: float = 0.02):
    """The leader's diameter against height from ``PROFILE_FROM_M`` to its top seen.

    Parameters
    ----------
    skeleton : TreeSkeleton
        Tree frame (the frame of ``view``'s points).
    view : CameraView, optional
        With a view, the diameters are the mask's widths across the leader
        (:func:`~datr_tools.traits.view.silhouette_width`), which one camera measures far better
        than the radii of a skeleton fitted to one side's points; without, the skeleton's radii.
    step_m : float
        Spacing of the heights sampled along the leader.

    Returns
    -------
    heights_m, diameters_m : ndarray, shape (M,)
    """
    positions = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)]
    radii = skeleton.radii_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)]
    arc = _arc(positions)
    samples = np.arange(0.0, arc[-1], step_m)
    points = np.stack([np.interp(samples, arc, positions[:, k]) for k in range(3)], axis=1)
    keep = points[:, 2] >= PROFILE_FROM_M
    if view is None:
        return points[keep, 2], 2 * np.interp(samples, arc, radii)[keep]
    heights, diameters = [], []
    for k in map(int, np.flatnonzero(keep)):
        axis = points[min(k + 1, len(points) - 1)] - points[max(k - 1, 0)]
        seen = silhouette_width(view, points[k], axis) if np.linalg.norm(axis) > 1e-9 else None
        if seen is not None and not seen.touches_edge and np.isfinite(seen.width_m):
            heights.append(points[k, 2])
            diameters.append(seen.width_m)
    return np.asarray(heights), np.asarray(diameters)


def _theil_sen(heights: np.ndarray, diameters: np.ndarray) -> tuple[float, float]:
    """Slope and intercept of the Theil-Sen line (median of the pairwise slopes)."""
    i, j = np.triu_indices(len(heights), k=1)
    apart = np.abs(heights[j] - heights[i]) > 1e-6
    slope = float(np.median((diameters[j] - diameters[i])[apart] / (heights[j] - heights[i])[apart]))
    return slope, float(np.median(diameters - slope * heights))


def _profile_line(heights: np.ndarray, diameters: np.ndarray, exit_z: float, fallback_m: float) -> tuple[float, float]:
    """Diameter at ``exit_z`` and slope (m/m) of the leader's clean profile; the fallback
    diameter and no slope when it has fewer than 5 points over 20 cm.

    A branch leaving or crossing the leader widens the mask there, and the lower leader carries
    most of them, which tilts even a robust line: a Theil-Sen line is fitted, the heights more
    than ``PROFILE_ABOVE`` above it (or ``PROFILE_BELOW`` below) are set aside, and the line is
    fitted again to the rest, twice.
    """
    keep = np.ones(len(heights), bool)
    slope, intercept = 0.0, fallback_m
    for _ in range(3):
        if keep.sum() < 5 or np.ptp(heights[keep]) < 0.2:
            return fallback_m, 0.0
        slope, intercept = _theil_sen(heights[keep], diameters[keep])
        ratio = diameters / np.maximum(intercept + slope * heights, 1e-6)
        keep = (ratio <= 1 + PROFILE_ABOVE) & (ratio >= 1 - PROFILE_BELOW)
    return intercept + slope * exit_z, slope


def seen_tree(
    seen: TreeSkeleton,
    cut: FrameCut,
    *,
    trunk_diameter_m: float,
    profile: tuple[np.ndarray, np.ndarray] | None = None,
    traits: TraitConfig = TraitConfig(),
) -> SeenTree:
    """The condition of a seen skeleton (tree frame, the frame's part of a tree).

    Parameters
    ----------
    seen : TreeSkeleton
        What the frame holds: an extracted skeleton, or a whole one clipped by
        :func:`~datr_tools.crown.frame.clip_to_frame`.
    cut : FrameCut
        The capture camera in the same tree frame.
    trunk_diameter_m : float
        The trunk's measured (or true) diameter.
    profile : (heights_m, diameters_m), optional
        The leader's diameter profile (:func:`leader_profile`); the skeleton's own by default.
    traits : TraitConfig
        The crotch segment's length (the start direction is the definition's).
    """
    rotation = cut.to_crown
    crown = seen.transformed(_rotation4(rotation))
    top, direction = leader_exit(crown)
    exit_m = crown.positions_m[top]
    heights, diameters = leader_profile(seen) if profile is None else profile
    exit_diameter, slope = _profile_line(heights, diameters, exit_m[2], 2 * float(seen.radii_m[top]))
    rows, ids = [], []
    for branch in np.unique(crown.branch_ids):
        if crown.branch_order(int(branch)) != 1 or crown.parent_branch(int(branch)) != TRUNK_BRANCH_ID:
            continue
        polyline = _polyline(crown, int(branch))
        length = _arc(polyline)[-1]
        if len(polyline) < 2 or length <= 0:
            continue
        cos_az, sin_az, angle = _angles(initial_direction(polyline, traits.crotch_segment_cm / 100))
        tip_tree = rotation.T @ polyline[-1]
        at_edge = not cut.inside(tip_tree[None], margin_px=EDGE_MARGIN * cut.camera.height)[0]
        radius = float(crown.radii_m[crown.branch_nodes(int(branch))[0]])
        dz, tip_dz = polyline[0, 2] - exit_m[2], polyline[-1, 2] - exit_m[2]
        rows.append([dz, cos_az, sin_az, length, angle, radius, float(at_edge), tip_dz])
        ids.append(int(branch))
    order = np.argsort([r[0] for r in rows], kind="stable")
    return SeenTree(
        exit_m=exit_m,
        direction=direction,
        exit_diameter_m=exit_diameter,
        taper_per_m=slope / max(float(trunk_diameter_m), 1e-6),
        trunk_diameter_m=float(trunk_diameter_m),
        camera_m=cut.camera_in_crown(),
        top_normal=rotation @ _top_normal(cut),
        primaries=np.asarray(rows, dtype=np.float64).reshape(-1, len(SEEN_FIELDS))[order],
        primary_ids=np.asarray(ids, dtype=np.int64)[order],
    )


def _rotation4(rotation: np.ndarray) -> np.ndarray:
    transform = np.eye(4)
    transform[:3, :3] = rotation
    return transform


def _top_normal(cut: FrameCut) -> np.ndarray:
    """Unit normal (tree frame) of the plane through the camera centre and the image's top row,
    pointing into the frame."""
    camera = cut.camera
    left = np.array([(0 - camera.cx) / camera.fx, (-0.5 - camera.cy) / camera.fy, 1.0])
    right = np.array([(camera.width - 1 - camera.cx) / camera.fx, (-0.5 - camera.cy) / camera.fy, 1.0])
    normal = np.cross(right, left)  # camera frame; +y (down, into the image) side
    if normal[1] < 0:
        normal = -normal
    normal = camera.pose[:3, :3] @ normal
    return normal / np.linalg.norm(normal)


def crown_tokens(whole: TreeSkeleton, seen_features: SeenTree, cut: FrameCut) -> CrownTokens:
    """The true crown of a whole skeleton above what the frame saw of it (training targets).

    Parameters
    ----------
    whole : TreeSkeleton
        The whole tree (tree frame).
    seen_features : SeenTree
        ``seen_tree(clip_to_frame(whole, cut), cut, ...)``.
    cut : FrameCut
    """
    whole_c = whole.transformed(_rotation4(cut.to_crown))
    exit_m = seen_features.exit_m
    trunk = whole_c.branch_nodes(TRUNK_BRANCH_ID)
    exit_index = int(np.argmin(np.linalg.norm(whole_c.positions_m[trunk] - exit_m, axis=1)))
    above = trunk[exit_index:]
    top = whole_c.positions_m[above[-1]]
    leader = np.array(
        [
            top[2] - exit_m[2],
            top[0] - exit_m[0],
            top[1] - exit_m[1],
            whole_c.radii_m[above[-1]] / max(whole_c.radii_m[above[0]], 1e-6),
            0.0,  # an exact seen tree misses nothing
        ]
    )
    above_set = {int(n) for n in above[1:]}
    rows = []
    for branch in np.unique(whole_c.branch_ids):
        if whole_c.branch_order(int(branch)) != 1 or whole_c.attachment_node(int(branch)) not in above_set:
            continue
        rows.append(_primary_row(whole_c, int(branch), exit_m))
    primaries = np.asarray(rows, dtype=np.float64).reshape(-1, len(PRIMARY_FIELDS))
    return CrownTokens(leader=leader, primaries=primaries[np.argsort(primaries[:, 0], kind="stable")])


def _primary_row(crown: TreeSkeleton, branch: int, exit_m: np.ndarray, traits: TraitConfig = TraitConfig()) -> list:
    polyline = _polyline(crown, branch)
    start = initial_direction(polyline, traits.crotch_segment_cm / 100)
    cos_az, sin_az, angle = _angles(start)
    chord = polyline[-1] - polyline[0]
    length = _arc(polyline)[-1]
    chord_angle = _angles(chord / max(np.linalg.norm(chord), 1e-9))[2]
    attachment = crown.attachment_node(branch)
    ratio = crown.radii_m[crown.branch_nodes(branch)[0]] / max(crown.radii_m[attachment], 1e-6)
    return [polyline[0, 2] - exit_m[2], cos_az, sin_az, length, angle, chord_angle, ratio]
