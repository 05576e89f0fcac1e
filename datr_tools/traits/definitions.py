"""The trait definitions used everywhere in DATR Tools: ground truth, extraction, evaluation.

Every trait is computed from a :class:`~datr_tools.skeleton.TreeSkeleton` in the tree frame
(metres, z up, trunk base at the origin) by :func:`traits_from_skeleton`. The data engine calls
it on the exact skeleton of a synthetic tree; the trait extractor calls it on the skeleton it
fits to a point cloud (and may replace the trunk diameter by a circle fit on raw points).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton
from datr_tools.status import Status


@dataclass(frozen=True)
class TraitConfig(Config):
    """Thresholds of the trait definitions.

    Attributes
    ----------
    trunk_diameter_height_cm : float
        Height above the trunk base at which the trunk diameter is measured.
    min_branch_length_cm : float
        Primary branches shorter than this are not counted in ``branch_count``.
    basal_diameter_offset_cm : float
        Branch basal diameter is taken this far along the branch beyond the parent's surface.
    crotch_segment_cm : float
        Crotch angle: the branch direction is the axis of a line fitted to the branch's
        centreline over this length from the attachment (or to its tip if shorter).
    """

    trunk_diameter_height_cm: float = 30.0
    min_branch_length_cm: float = 10.0
    basal_diameter_offset_cm: float = 2.0
    crotch_segment_cm: float = 10.0


@dataclass(frozen=True)
class BranchTraits:
    """Traits of one branch (units in the names); ``basal_diameter_source`` says how the basal
    diameter was measured (``skeleton``: the skeleton's radii; ``silhouette``: the camera's mask
    across the branch; ``extent``: the branch's points across the view; ``capped``: measured
    thicker than its parent, set to the parent's; ``inferred``: drawn by the crown prior);
    ``inferred`` is True for a branch of the crown the frame cut off, which the crown prior
    inferred (:mod:`datr_tools.crown`) rather than the camera saw."""

    branch_id: int
    order: int
    parent_branch_id: int
    length_cm: float
    basal_diameter_mm: float
    crotch_angle_deg: float
    height_cm: float
    counted: bool
    basal_diameter_source: str = "skeleton"
    inferred: bool = False


@dataclass(frozen=True)
class TraitQuality:
    """How far a tree's measured traits can be trusted.

    Attributes
    ----------
    height_truncated : bool or None
        The tree reaches the top edge of the camera's frame, so that its height and branch count
        are lower bounds; None when no camera frame is known (a cloud or mesh alone).
    trunk_uncertainty_cm : float
        One standard deviation of ``trunk_diameter_cm``.
    trunk_estimator : str
        ``silhouette``, ``circle`` or ``extent`` (:mod:`datr_tools.traits.trunk`).
    trunk_arc_coverage_deg : float
        Arc of the trunk's slice at the measuring height covered by a fitted circle (0 without one).
    trunk_silhouette_3d_difference_cm : float
        Silhouette width less the 3-D extent near the measuring height (NaN without both).
    trunk_junction_near : bool
        A branch junction or swelling lies near the measuring height.
    trunk_interpolated : bool
        The trunk diameter is the trend of the clean heights, not a measurement at the height.
    warnings : tuple of str
        Everything a user should know before using the values.
    """

    height_truncated: bool | None = None
    trunk_uncertainty_cm: float = float("nan")
    trunk_estimator: str = ""
    trunk_arc_coverage_deg: float = float("nan")
    trunk_silhouette_3d_difference_cm: float = float("nan")
    trunk_junction_near: bool = False
    trunk_interpolated: bool = False
    warnings: tuple[str, ...] = ()

    @property
    def status(self) -> Status:
        """``ok``, or ``warn: <warnings>``."""
        return Status.ok().warned(*self.warnings)

    def columns(self) -> dict:
        """The flags as the tree table's columns (:data:`QUALITY_VARIABLES`)."""
        truncated = "unknown" if self.height_truncated is None else bool(self.height_truncated)
        return {
            "height_truncated": truncated,
            "trunk_diameter_uncertainty_cm": self.trunk_uncertainty_cm,
            "trunk_estimator": self.trunk_estimator,
            "trunk_arc_coverage_deg": self.trunk_arc_coverage_deg,
            "trunk_silhouette_3d_difference_cm": self.trunk_silhouette_3d_difference_cm,
            "trunk_junction_near": self.trunk_junction_near,
            "trunk_interpolated": self.trunk_interpolated,
            "warnings": "; ".join(self.warnings),
        }


@dataclass(frozen=True)
class WholeTree:
    """How a tree's ``tree_height_m`` and ``branch_count`` reach beyond what the frame saw.

    Attributes
    ----------
    tree_height_seen_m : float
        The height measured in the frame (a lower bound where the frame cuts the tree).
    branch_count_seen : int
        The primaries measured in the frame (a lower bound likewise).
    tree_height_sd_m, branch_count_sd : float
        One standard deviation of the whole-tree values: the spread of the crown prior's
        samples and the measurement's own, in quadrature.
    crown_inferred : bool
        The crown above the frame was inferred (the tree is cut by the frame), so that
        ``tree_height_m`` and ``branch_count`` are estimates of the whole tree.
    samples : int
        Crowns sampled (0 when none was inferred).
    """

    tree_height_seen_m: float
    branch_count_seen: int | float  # NaN only on a failed tree's placeholder record
    tree_height_sd_m: float
    branch_count_sd: float
    crown_inferred: bool
    samples: int = 0

    def columns(self) -> dict:
        """The tree table's columns of the whole-tree estimate."""
        return {
            "tree_height_seen_m": self.tree_height_seen_m,
            "branch_count_seen": self.branch_count_seen,
            "tree_height_sd_m": self.tree_height_sd_m,
            "branch_count_sd": self.branch_count_sd,
            "crown_inferred": self.crown_inferred,
        }


@dataclass(frozen=True)
class TreeTraits:
    """Traits of one tree, with the per-branch table and how they were obtained.

    ``quality`` comes with measured traits (None for ground truth); ``trunk`` holds the trunk
    measurement (profile, estimators) as plain values for ``traits.json``; ``whole`` says how
    ``tree_height_m`` and ``branch_count`` reach beyond the frame (None: they are what was
    measured, with no uncertainty given).
    """

    trunk_diameter_cm: float
    branch_count: int | float  # a count; NaN (float) only on a failed tree's placeholder record
    tree_height_m: float
    branches: tuple[BranchTraits, ...]
    method: str
    config: TraitConfig = field(default_factory=TraitConfig)
    quality: TraitQuality | None = None
    trunk: dict | None = None
    whole: WholeTree | None = None

    def summary(self) -> dict:
        """Per-tree traits as a flat dict (what ``traits.json`` and the tree table hold); the
        branch means are over the measured primaries (inferred ones left out)."""
        primaries = [b for b in self.branches if b.order == 1 and b.counted and not b.inferred]
        whole = self.whole or WholeTree(
            self.tree_height_m, self.branch_count, float("nan"), float("nan"), crown_inferred=False
        )
        mean = lambda values: float(np.mean(values)) if values else float("nan")
        summary = {
            "trunk_diameter_cm": self.trunk_diameter_cm,
            "branch_count": self.branch_count,
            "tree_height_m": self.tree_height_m,
            **whole.columns(),
            "mean_branch_length_cm": mean([b.length_cm for b in primaries]),
            "mean_branch_diameter_mm": mean([b.basal_diameter_mm for b in primaries]),
            "mean_crotch_angle_deg": mean([b.crotch_angle_deg for b in primaries]),
            "method": self.method,
        }
        if self.quality is not None:
            summary.update(self.quality.columns())
        return summary

    def to_dict(self) -> dict:
        data = {**self.summary(), "branches": [asdict(b) for b in self.branches], "config": asdict(self.config)}
        if self.whole is not None:
            data["whole_tree"] = asdict(self.whole)
        if self.quality is not None:
            data["status"] = str(self.quality.status)
        if self.trunk is not None:
            data["trunk"] = self.trunk
        return data


TREE_VARIABLES = {
    "trunk_diameter_cm": ("cm", "Trunk diameter at trunk_diameter_height_cm (30 cm) above the trunk base."),
    "branch_count": (
        "count",
        "Primary branches (attached to the trunk / central leader) at least min_branch_length_cm (10 cm) long, of the whole tree: where crown_inferred, those seen plus the crown prior's estimate of those the frame cut off and of those below it the view missed (the mean over its samples, rounded); for a cloud without a camera whose trunk is seen from one side, those measured over the share such a view finds (datr_tools.traits.hidden; the status says so); for a tree the frame holds whole, those measured plus the share the method's extraction was measured to miss or read too short (datr_tools.crown.infer.COUNT_READINGS; branch_count_seen keeps the count measured); else those measured, a lower bound where height_truncated.",
    ),
    "tree_height_m": (
        "m",
        "Height of the highest point of the tree above the trunk base, of the whole tree: where crown_inferred, the crown prior's estimate (the mean over its samples); else the measured height, a lower bound where height_truncated.",
    ),
    "tree_height_seen_m": (
        "m",
        "The height measured in the frame (the highest point seen); a lower bound where height_truncated.",
    ),
    "branch_count_seen": (
        "count",
        "The primaries measured in the frame (counted as branch_count is); a lower bound where height_truncated.",
    ),
    "tree_height_sd_m": (
        "m",
        "One standard deviation of tree_height_m: the spread of the crown prior's samples and the measurement's own, in quadrature (calibrated: the truth lay within 2 sd on the engine's validation trees); empty where the crown prior was left out.",
    ),
    "branch_count_sd": (
        "count",
        "One standard deviation of branch_count, as tree_height_sd_m; for a one-sided cloud without a camera, from the tree-to-tree spread of the share such a view finds.",
    ),
    "crown_inferred": (
        "bool",
        "The frame cuts the tree and the crown above it was inferred by the crown prior (datr_tools/data/crown/MODEL_CARD.md): tree_height_m and branch_count are whole-tree estimates, the crown's points are labelled inferred in reconstruction.ply and its branches inferred in the branches table.",
    ),
    "mean_branch_length_cm": ("cm", "Mean length_cm of the counted primary branches."),
    "mean_branch_diameter_mm": ("mm", "Mean basal_diameter_mm of the counted primary branches."),
    "mean_crotch_angle_deg": ("deg", "Mean crotch_angle_deg of the counted primary branches."),
}
QUALITY_VARIABLES = {
    "height_truncated": (
        "bool",
        "The tree reaches the top edge of the camera's frame: tree_height_m and branch_count are lower bounds (unknown without a camera frame).",
    ),
    "trunk_diameter_uncertainty_cm": (
        "cm",
        "One standard deviation of trunk_diameter_cm: pixel size and mask edge, depth noise, scatter of the clean heights, disagreement of the estimators.",
    ),
    "trunk_estimator": (
        "-",
        "How trunk_diameter_cm was measured: silhouette (mask width x depth / focal length), circle (RANSAC circle ringing the trunk) or extent (3-D extent across the view).",
    ),
    "trunk_arc_coverage_deg": (
        "deg",
        "Arc of the trunk slice at 30 cm covered by a fitted circle's inliers (0 without one).",
    ),
    "trunk_silhouette_3d_difference_cm": (
        "cm",
        "Silhouette width less the 3-D extent across the view near 30 cm (the two estimators' disagreement).",
    ),
    "trunk_junction_near": (
        "bool",
        "A branch junction or a swelling (knot, graft union) lies within 2 cm of the measuring height.",
    ),
    "trunk_interpolated": (
        "bool",
        "trunk_diameter_cm is the trend of the clean heights of the 10-50 cm profile, not a measurement at 30 cm.",
    ),
    "warnings": ("-", "What to check before using the row (also in status: warn: ...)."),
}
BRANCH_VARIABLES = {
    "length_cm": (
        "cm",
        "Arc length of the branch centreline from its attachment point on the parent branch to its tip (main axis only).",
    ),
    "basal_diameter_mm": (
        "mm",
        "Branch diameter basal_diameter_offset_cm (2 cm) beyond the surface of the parent branch; at most the parent's diameter.",
    ),
    "crotch_angle_deg": (
        "deg",
        "Angle between the parent branch's upward axis at the attachment and the axis of a line fitted to the branch's first crotch_segment_cm (10 cm) of centreline.",
    ),
    "height_cm": ("cm", "Height of the attachment point above the trunk base."),
    "order": ("-", "Branch order: 1 attached to the trunk, 2 attached to a primary branch."),
    "inferred": (
        "bool",
        "True for a branch of the crown above the frame, drawn by the crown prior (one of its samples, the one nearest the median height and count); False for a branch the camera saw.",
    ),
}


def _arc_lengths(polyline: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _point_at_arc(polyline: np.ndarray, arc: np.ndarray, s: float) -> np.ndarray:
    return np.array([np.interp(s, arc, polyline[:, k]) for k in range(3)])


def _parent_axis(skeleton: TreeSkeleton, node: int, span_m: float = 0.05) -> np.ndarray:
    """Unit axis of the parent branch at ``node`` (a line fitted to its nodes within ``span_m``
    of it along the branch), pointing away from the root."""
    branch = int(skeleton.branch_ids[node])
    nodes = skeleton.branch_nodes(branch)
    if branch != TRUNK_BRANCH_ID:
        nodes = np.concatenate([[skeleton.attachment_node(branch)], nodes])
    polyline = skeleton.positions_m[nodes]
    arc = _arc_lengths(polyline)
    here = arc[int(np.flatnonzero(nodes == node)[0])]
    near = polyline[np.abs(arc - here) <= span_m]
    if len(near) < 2 or arc[-1] <= 0:
        return np.array([0.0, 0.0, 1.0])
    axis = np.linalg.svd(near - near.mean(axis=0), full_matrices=False)[2][0]
    return axis if axis @ (polyline[-1] - polyline[0]) >= 0 else -axis


def initial_direction(polyline: np.ndarray, segment_m: float) -> np.ndarray:
    """Unit direction of a branch's first ``segment_m``: the axis of a line fitted (least
    squares) to its centreline there, pointing away from its start; NaN for a branch of no length.

    A line fitted to the whole segment, rather than the chord to one point, does not swing with
    a single noisy node of an extracted skeleton.
    """
    arc = _arc_lengths(polyline)
    if arc[-1] <= 0:
        return np.full(3, np.nan)
    end = min(arc[-1], segment_m)
    samples = np.stack([_point_at_arc(polyline, arc, t) for t in np.linspace(0.0, end, 11)])
    centred = samples - samples.mean(axis=0)
    direction = np.linalg.svd(centred, full_matrices=False)[2][0]
    return direction if direction @ (samples[-1] - samples[0]) >= 0 else -direction


def trunk_diameter_at(skeleton: TreeSkeleton, height_m: float) -> float:
    """Trunk diameter (m) where the trunk centreline first reaches ``height_m`` above the base."""
    trunk = skeleton.branch_nodes(TRUNK_BRANCH_ID)
    z = skeleton.positions_m[trunk, 2] - skeleton.positions_m[trunk[0], 2]
    above = np.flatnonzero(z >= height_m)
    if len(above) == 0:
        raise DatrInputError(f"the trunk is lower than {height_m * 100:.0f} cm: no trunk diameter there")
    k = int(above[0])
    if k == 0:
        return float(2 * skeleton.radii_m[trunk[0]])
    t = (height_m - z[k - 1]) / (z[k] - z[k - 1])
    return float(2 * ((1 - t) * skeleton.radii_m[trunk[k - 1]] + t * skeleton.radii_m[trunk[k]]))


def branch_traits(skeleton: TreeSkeleton, branch_id: int, config: TraitConfig = TraitConfig()) -> BranchTraits:
    """Traits of one non-trunk branch of ``skeleton`` (see :data:`BRANCH_VARIABLES`)."""
    nodes = skeleton.branch_nodes(branch_id)
    attachment = skeleton.attachment_node(branch_id)
    polyline = skeleton.positions_m[np.concatenate([[attachment], nodes])]
    radii = skeleton.radii_m[np.concatenate([[attachment], nodes])]
    arc = _arc_lengths(polyline)
    length = float(arc[-1])
    base = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)[0]]

    basal_s = min(length, float(skeleton.radii_m[attachment]) + config.basal_diameter_offset_cm / 100)
    basal_radius = float(np.interp(basal_s, arc[1:], radii[1:])) if len(arc) > 1 else float(radii[-1])

    direction = initial_direction(polyline, config.crotch_segment_cm / 100)
    axis = _parent_axis(skeleton, attachment)
    angle = (
        float(np.degrees(np.arccos(np.clip(direction @ axis, -1, 1))))
        if np.all(np.isfinite(direction))
        else float("nan")
    )

    order = skeleton.branch_order(branch_id)
    return BranchTraits(
        branch_id=int(branch_id),
        order=order,
        parent_branch_id=skeleton.parent_branch(branch_id),
        length_cm=100 * length,
        basal_diameter_mm=2000 * basal_radius,
        crotch_angle_deg=angle,
        height_cm=100 * float(polyline[0, 2] - base[2]),
        counted=bool(order == 1 and 100 * length >= config.min_branch_length_cm),
    )


def traits_from_skeleton(
    skeleton: TreeSkeleton, config: TraitConfig = TraitConfig(), *, method: str = "skeleton"
) -> TreeTraits:
    """All traits of a tree from its skeleton (tree frame: metres, z up, trunk base at the origin).

    Parameters
    ----------
    skeleton : TreeSkeleton
        The tree; branch 0 must be the trunk.
    config : TraitConfig
        Heights and thresholds of the definitions.
    method : str
        Recorded in the result (``"ground_truth"`` for the data engine).

    Returns
    -------
    TreeTraits
        ``trunk_diameter_cm``, ``branch_count`` (primary branches of at least
        ``min_branch_length_cm``), ``tree_height_m`` (top of the surface: max of z + r) and
        one :class:`BranchTraits` per non-trunk branch.
    """
    branch_ids = [int(b) for b in np.unique(skeleton.branch_ids) if b != TRUNK_BRANCH_ID]
    branches = tuple(branch_traits(skeleton, b, config) for b in branch_ids)
    base_z = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)[0], 2]
    return TreeTraits(
        trunk_diameter_cm=100 * trunk_diameter_at(skeleton, config.trunk_diameter_height_cm / 100),
        branch_count=sum(b.counted for b in branches),
        tree_height_m=float(np.max(skeleton.positions_m[:, 2] + skeleton.radii_m) - base_z),
        branches=branches,
        method=method,
        config=config,
    )
