"""Synthetic tall-spindle apple trees with exact ground truth (the Real2Sim generator).

Two modes share one assembly (radii, second-order branches, collision removal, meshing and
ground truth):

- ``"real2sim"`` (as the public DATR generator): the trunk of one real seed tree (scaled to a
  sampled height, lower 60 cm straightened), with primary branches taken from the real
  branches of all seeds whose attachment height (as a fraction of the trunk) is nearest,
  re-aimed to a spiral of azimuths, length-scaled and perturbed in crotch angle and droop.
- ``"procedural"``: a leaning, gently wavy trunk and conical tiers of branches that leave at
  sampled crotch angles and bend under gravity, for diversity beyond the five seeds.
- ``"mixed"``: either, per tree (``procedural_fraction`` of the trees procedural).

Features seen on real young orchard trees vary the trees further: young, sparse trees; a graft
union (a swelling of the trunk 8-25 cm above the ground, sometimes with a bent "knee"); a lean
of the whole tree; and primaries leaving the trunk near the 30 cm trunk-diameter height,
mostly towards the camera. :meth:`TreeConfig.v1` turns them off.

A seed and a configuration fix the tree. The original model draws from one ``numpy`` generator
seeded by the tree seed; the features draw from a second one (the ``"tree_realism"`` stream of
:mod:`datr_tools.synth.streams`), so
that with them turned off the first stream, and the tree, stay what they were before the
features existed.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TreeSkeleton
from datr_tools.synth.seeds import SeedTree, load_seed_skeleton, load_seeds
from datr_tools.synth.streams import stream
from datr_tools.traits.definitions import TraitConfig, TreeTraits, traits_from_skeleton

if TYPE_CHECKING:
    import trimesh
    from scipy.spatial import cKDTree

MODES = ("real2sim", "procedural", "mixed")
UP = np.array([0.0, 0.0, 1.0])
GOLDEN_ANGLE_DEG = 137.508
# The robot stands on the -y side of the row (see datr_tools.synth.views): branches at this
# azimuth point at the camera.
CAMERA_AZIMUTH_DEG = -90.0


@dataclass(frozen=True)
class TreeConfig(Config):
    """How synthetic trees are drawn (ranges are sampled uniformly per tree or per branch).

    The defaults draw the mix of young and mature trees seen in the orchard;
    :meth:`v1` gives the trees of the generator before young trees, graft unions, lean and low
    branches were modelled.

    Attributes
    ----------
    mode : str
        ``"real2sim"``, ``"procedural"`` or ``"mixed"``.
    procedural_fraction : float
        Share of procedural trees in ``"mixed"`` mode.
    height_range_m : tuple of float
        Height of the central leader's top above the trunk base (m), mature trees.
    trunk_diameter_range_cm : tuple of float
        Trunk diameter at ``traits.trunk_diameter_height_cm`` (the ground-truth height) (cm),
        mature trees.
    primary_count_range : tuple of int
        Primary branches attempted on a mature tree; collision removal may drop a few, and
        branches at random heights refill the tree to at least the lower bound.
    young_fraction : float
        Chance that a tree is young: lower, thinner and sparser, with shorter laterals.
    young_height_range_m, young_trunk_diameter_range_cm, young_primary_count_range : tuple
        ``height_range_m`` (m), ``trunk_diameter_range_cm`` (cm) and ``primary_count_range``
        of young trees.
    young_branch_length_factor_range : tuple of float
        Per-tree factor on the branch lengths of a young tree (on ``branch_length_scale_range``
        or ``procedural_branch_length_range_m``).
    young_short_branch_probability : float
        Chance that a primary of a young tree is a short one.
    young_short_branch_length_range_m : tuple of float
        Length of those short primaries (m).
    branch_angle_range_deg : tuple of float
        Crotch angles from the leader (real2sim: the seed branch's angle, perturbed, is clipped
        into this range) (deg).
    branch_angle_jitter_deg : float
        Standard deviation of the crotch-angle perturbation of real branches (deg).
    branch_length_scale_range : tuple of float
        Per-tree length scale of real branches (the seeds' median branch is 34-54 cm long).
    procedural_branch_length_range_m : tuple of float
        Length of the lowest procedural branches (m); higher tiers are shorter (conical crown).
    droop_range : tuple of float
        Extra drop of a branch tip under gravity as a fraction of its length (procedural
        branches get twice this: real branches already droop).
    curvature_cm : float
        Amplitude of the smooth random bending of procedural branches and trunks (cm).
    real_branch_smoothing_cm : float
        Gaussian smoothing (along the centreline) of real branches (cm), which removes
        AppleQSM's centimetre-scale zig-zag but keeps their bends.
    max_branch_to_trunk_ratio : float
        Primary basal diameter at most this fraction of the trunk diameter at its height.
    lowest_branch_height_m : float
        No primary leaves the trunk lower (m), low branches (below) aside.
    lowest_branch_point_m : float
        Branches are cut where they droop below this height (m), low branches aside.
    low_branch_probability : float
        Chance that a tree has primaries leaving the trunk near the trunk-diameter height.
    low_branch_count_range : tuple of int
        How many such low branches (taken from the tree's primary count).
    low_branch_height_range_m : tuple of float
        Their attachment heights (m).
    low_branch_camera_spread_deg : float
        The first low branch points within this many degrees of the camera's direction
        (azimuth ``CAMERA_AZIMUTH_DEG``); the others point anywhere.
    low_branch_lowest_point_m : float
        Low branches are cut where they droop below this height (m).
    graft_union_probability : float
        Chance that a tree has a graft union: a smooth swelling of the trunk near the ground.
    graft_union_height_range_m : tuple of float
        Height of the swelling's peak (m); at least 5 cm below the trunk-diameter height.
    graft_union_width_range_m : tuple of float
        Standard deviation (along the height) of the Gaussian swelling (m).
    graft_union_peak_ratio_range : tuple of float
        Trunk radius at the union's peak relative to the plain tapering trunk there.
    strong_graft_union_probability : float
        Chance that a union swells by ``strong_graft_union_peak_ratio_range`` instead.
    strong_graft_union_peak_ratio_range : tuple of float
        Peak ratio of those strong unions.
    rootstock_ratio_range : tuple of float
        Trunk radius of the rootstock, well below the union, relative to the plain trunk
        (at most halfway from 1 to the union's peak ratio).
    knee_probability : float
        Chance that a tree with a graft union has a knee there: the trunk above the union
        stands sideways of the rootstock.
    knee_offset_range_cm : tuple of float
        That sideways offset (cm).
    knee_length_range_m : tuple of float
        Height over which the offset builds up, ending at the union (m).
    lean_range_deg : tuple of float
        Lean of the whole tree (a rotation about the trunk base, towards a random azimuth)
        (deg).
    secondary_probability : float
        Chance that a primary branch carries second-order branches.
    secondary_radius_scale_range : tuple of float
        Second-order basal radius relative to the parent's radius at the attachment.
    secondary_length_fraction_range : tuple of float
        Second-order length relative to the rest of the parent beyond the attachment.
    trunk_taper, branch_taper : float
        Relative radius change from base to tip (linear).
    min_radius_cm : float
        No branch is thinner (cm).
    node_spacing_cm : float
        Spacing of skeleton nodes along every centreline (cm); a quarter of it on the trunk
        around a graft union.
    collision_clearance_cm : float
        Two branches closer than the sum of their radii plus this collide (cm).
    max_attempts : int
        Tries per branch (new source branch / azimuth) before it is dropped after a collision.
    trunk_sides, branch_sides, twig_sides : int
        Mesh ring resolution (see :func:`datr_tools.skeleton.mesh.tube_mesh`).
    seed_folder : str, optional
        Seed skeleton folder; the bundled ``datr_tools/data/seeds`` by default.
    traits : TraitConfig
        Trait definitions used for the ground truth.

    Examples
    --------
    The defaults, the first generator's configuration, and one seed drawn as a young and as a
    mature tree (height in m, primary branches):

    >>> config = TreeConfig()
    >>> config.mode, config.height_range_m, config.young_fraction
    ('real2sim', (2.5, 3.85), 0.4)
    >>> TreeConfig.v1().young_fraction, TreeConfig.v1().graft_union_probability
    (0.0, 0.0)
    >>> for fraction in (1.0, 0.0):
    ...     tree = generate_tree(0, TreeConfig(mode="procedural", young_fraction=fraction))
    ...     print(tree.kind, round(tree.traits.tree_height_m, 2), tree.traits.branch_count)
    young 2.34 6
    mature 3.36 15
    >>> TreeConfig(mode="bonsai")
    Traceback (most recent call last):
    ...
    datr_tools.errors.DatrInputError: tree mode must be one of real2sim, procedural, mixed, got 'bonsai'
    """

    mode: str = "real2sim"
    procedural_fraction: float = 0.3
    height_range_m: tuple[float, float] = (2.5, 3.85)
    trunk_diameter_range_cm: tuple[float, float] = (3.0, 6.5)
    primary_count_range: tuple[int, int] = (15, 45)
    young_fraction: float = 0.4
    young_height_range_m: tuple[float, float] = (1.5, 2.8)
    young_trunk_diameter_range_cm: tuple[float, float] = (2.5, 4.5)
    young_primary_count_range: tuple[int, int] = (6, 20)
    young_branch_length_factor_range: tuple[float, float] = (0.5, 1.0)
    young_short_branch_probability: float = 0.3
    young_short_branch_length_range_m: tuple[float, float] = (0.10, 0.25)
    branch_angle_range_deg: tuple[float, float] = (40.0, 110.0)
    branch_angle_jitter_deg: float = 8.0
    branch_length_scale_range: tuple[float, float] = (0.9, 1.3)
    procedural_branch_length_range_m: tuple[float, float] = (0.6, 1.1)
    droop_range: tuple[float, float] = (0.0, 0.12)
    curvature_cm: float = 3.0
    real_branch_smoothing_cm: float = 3.0
    max_branch_to_trunk_ratio: float = 0.5
    lowest_branch_height_m: float = 0.45
    lowest_branch_point_m: float = 0.35
    low_branch_probability: float = 0.35
    low_branch_count_range: tuple[int, int] = (1, 2)
    low_branch_height_range_m: tuple[float, float] = (0.22, 0.40)
    low_branch_camera_spread_deg: float = 45.0
    low_branch_lowest_point_m: float = 0.12
    graft_union_probability: float = 0.8
    graft_union_height_range_m: tuple[float, float] = (0.08, 0.25)
    graft_union_width_range_m: tuple[float, float] = (0.015, 0.03)
    graft_union_peak_ratio_range: tuple[float, float] = (1.1, 1.5)
    strong_graft_union_probability: float = 0.1
    strong_graft_union_peak_ratio_range: tuple[float, float] = (1.5, 2.0)
    rootstock_ratio_range: tuple[float, float] = (1.0, 1.15)
    knee_probability: float = 0.2
    knee_offset_range_cm: tuple[float, float] = (0.5, 2.5)
    knee_length_range_m: tuple[float, float] = (0.06, 0.12)
    lean_range_deg: tuple[float, float] = (0.0, 5.0)
    secondary_probability: float = 0.7
    secondary_radius_scale_range: tuple[float, float] = (0.5, 0.7)
    secondary_length_fraction_range: tuple[float, float] = (0.25, 0.5)
    trunk_taper: float = -0.4
    branch_taper: float = -0.5
    min_radius_cm: float = 0.5
    node_spacing_cm: float = 2.0
    collision_clearance_cm: float = 0.5
    max_attempts: int = 3
    trunk_sides: int = 48
    branch_sides: int = 12
    twig_sides: int = 8
    seed_folder: str | None = None
    traits: TraitConfig = field(default_factory=TraitConfig)

    def __post_init__(self):
        if self.mode not in MODES:
            raise DatrInputError(f"tree mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        for name in (
            "height_range_m",
            "trunk_diameter_range_cm",
            "primary_count_range",
            "young_height_range_m",
            "young_trunk_diameter_range_cm",
            "young_primary_count_range",
            "young_branch_length_factor_range",
            "young_short_branch_length_range_m",
            "branch_angle_range_deg",
            "branch_length_scale_range",
            "procedural_branch_length_range_m",
            "droop_range",
            "low_branch_count_range",
            "low_branch_height_range_m",
            "graft_union_height_range_m",
            "graft_union_width_range_m",
            "graft_union_peak_ratio_range",
            "strong_graft_union_peak_ratio_range",
            "rootstock_ratio_range",
            "knee_offset_range_cm",
            "knee_length_range_m",
            "lean_range_deg",
            "secondary_radius_scale_range",
            "secondary_length_fraction_range",
        ):
            low, high = getattr(self, name)
            if not low <= high:
                raise DatrInputError(f"TreeConfig.{name} must be (low, high) with low <= high, got {(low, high)}")
        for name in (
            "young_fraction",
            "young_short_branch_probability",
            "low_branch_probability",
            "graft_union_probability",
            "strong_graft_union_probability",
            "knee_probability",
        ):
            if not 0 <= getattr(self, name) <= 1:
                raise DatrInputError(f"TreeConfig.{name} must be a probability in [0, 1], got {getattr(self, name)}")
        z_measure = self.traits.trunk_diameter_height_cm / 100
        for name in ("height_range_m", "young_height_range_m"):
            if getattr(self, name)[0] <= z_measure + 0.5:
                raise DatrInputError(f"TreeConfig.{name} must lie well above the trunk-diameter height")
        # A knee ends at the union: below this, the trunk section at the measuring height stays a circle.
        if self.graft_union_height_range_m[1] > z_measure - 0.05:
            raise DatrInputError("TreeConfig.graft_union_height_range_m must end 5 cm below the trunk-diameter height")
        if min(self.graft_union_height_range_m[0], self.graft_union_width_range_m[0], self.knee_length_range_m[0]) <= 0:
            raise DatrInputError(
                "TreeConfig.graft_union_height_range_m, graft_union_width_range_m and knee_length_range_m must be positive"
            )
        if self.low_branch_lowest_point_m >= self.low_branch_height_range_m[0]:
            raise DatrInputError("TreeConfig.low_branch_lowest_point_m must lie below low_branch_height_range_m")
        if not (self.lean_range_deg[0] >= 0 and self.lean_range_deg[1] <= 30):
            raise DatrInputError(f"TreeConfig.lean_range_deg must lie within 0-30 deg, got {self.lean_range_deg}")
        if self.node_spacing_cm <= 0 or self.min_radius_cm <= 0:
            raise DatrInputError("TreeConfig.node_spacing_cm and min_radius_cm must be positive")

    @classmethod
    def v1(cls, **overrides) -> TreeConfig:
        """The generator before young trees, graft unions, lean and low branches were modelled.

        ``generate_tree(seed, TreeConfig.v1())`` gives bit-identical trees to that generator's
        ``generate_tree(seed, TreeConfig())``; ``overrides`` (field values) apply on top, as
        they would have then (e.g. ``TreeConfig.v1(mode="procedural")``).
        """
        return cls(**{**_V1_FIELDS, **overrides})


# The fields whose v1 values differ from today's defaults.
_V1_FIELDS = {
    "trunk_diameter_range_cm": (3.5, 7.0),
    "young_fraction": 0.0,
    "low_branch_probability": 0.0,
    "graft_union_probability": 0.0,
    "lean_range_deg": (0.0, 0.0),
}


@dataclass(frozen=True)
class GraftUnion:
    """The graft union of one tree: a smooth swelling of the trunk and, on some trees, a knee.

    Heights are from the trunk base before the tree's lean.

    Attributes
    ----------
    height_m : float
        Height of the swelling's peak (m).
    width_m : float
        Standard deviation of the Gaussian swelling along the height (m).
    peak_ratio : float
        Trunk radius at ``height_m`` relative to the plain tapering trunk there.
    rootstock_ratio : float
        Trunk radius well below the union relative to the plain trunk.
    knee_offset_cm : float
        Sideways offset of the trunk above the union from the rootstock (cm); 0 without a knee.
    knee_length_m : float
        Height over which that offset builds up, ending at ``height_m`` (m).
    knee_azimuth_deg : float
        Direction of the offset (deg from +x towards +y).
    """

    height_m: float
    width_m: float
    peak_ratio: float
    rootstock_ratio: float
    knee_offset_cm: float
    knee_length_m: float
    knee_azimuth_deg: float

    def radius_factor(self, z_m: np.ndarray | float) -> np.ndarray:
        """Trunk radius at heights ``z_m`` (m) relative to the plain tapering trunk.

        A smooth step from ``rootstock_ratio`` below the union to 1 above it, plus a Gaussian
        that brings the factor at ``height_m`` to exactly ``peak_ratio``.
        """
        u = (np.asarray(z_m, dtype=np.float64) - self.height_m) / self.width_m
        rootstock = 1 + (self.rootstock_ratio - 1) * 0.5 * (1 - np.tanh(u))
        return rootstock + (self.peak_ratio - (1 + self.rootstock_ratio) / 2) * np.exp(-0.5 * u**2)


@dataclass(frozen=True)
class SyntheticTree:
    """One generated tree and its exact ground truth.

    Attributes
    ----------
    seed : int
        The tree seed.
    mode : str
        ``"real2sim"`` or ``"procedural"`` (what ``"mixed"`` chose); ``"skeleton"`` for a tree
        read from a skeleton file (:func:`tree_from_skeleton`).
    source : str
        The seed tree whose trunk was used (real2sim), ``"procedural"``, or the skeleton file's name.
    skeleton : TreeSkeleton
        Tree frame: metres, z up, trunk base at the origin.
    mesh : trimesh.Trimesh
        Tube mesh in the same frame (see :func:`~datr_tools.skeleton.mesh.tube_mesh`).
    traits : TreeTraits
        Ground truth from :func:`~datr_tools.traits.traits_from_skeleton` (method ``"ground_truth"``).
    config : TreeConfig
        The configuration used.
    dropped_branches : int
        Branches removed by collision removal.
    kind : str
        ``"young"`` or ``"mature"`` (see ``TreeConfig.young_fraction``); ``"given"`` for a tree
        read from a skeleton file.
    graft_union : GraftUnion or None
        The tree's graft union, None without one.
    lean_deg, lean_azimuth_deg : float
        Lean of the whole tree from the vertical and the direction it leans to (deg from +x
        towards +y).
    low_branches : int
        Primaries grown as low branches (see ``TreeConfig.low_branch_height_range_m``).
    """

    seed: int
    mode: str
    source: str
    skeleton: TreeSkeleton
    mesh: trimesh.Trimesh
    traits: TreeTraits
    config: TreeConfig
    dropped_branches: int
    kind: str
    graft_union: GraftUnion | None
    lean_deg: float
    lean_azimuth_deg: float
    low_branches: int

    def features(self) -> dict:
        """The modelled orchard features of the tree as plain values (for manifests and reports)."""
        return {
            "kind": self.kind,
            "graft_union": None if self.graft_union is None else asdict(self.graft_union),
            "lean_deg": self.lean_deg,
            "lean_azimuth_deg": self.lean_azimuth_deg,
            "low_branches": self.low_branches,
        }


# --- polyline helpers -----------------------------------------------------------------------


def _arc(points: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def resample_polyline(points: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points every ``spacing_m`` along a polyline (first and last point kept), shape (K, 3)."""
    arc = _arc(points)
    n = max(1, int(np.ceil(arc[-1] / spacing_m)))
    s = np.linspace(0.0, arc[-1], n + 1)
    return np.stack([np.interp(s, arc, points[:, k]) for k in range(3)], axis=1)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    x, y, z = axis
    skew = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew


def _smooth_noise(rng: np.random.Generator, s: np.ndarray, amplitude: float, wavelengths=(0.4, 0.9)) -> np.ndarray:
    """A smooth random 1-D signal on arc lengths ``s``: a sum of three sinusoids."""
    out = np.zeros_like(s)
    for _ in range(3):
        wavelength = rng.uniform(*wavelengths)
        out += rng.normal(0, amplitude / np.sqrt(3)) * np.sin(2 * np.pi * s / wavelength + rng.uniform(0, 2 * np.pi))
    return out


def smooth_polyline(points: np.ndarray, sigma_m: float) -> np.ndarray:
    """A polyline smoothed along its length (Gaussian of ``sigma_m``), first point kept."""
    from scipy.ndimage import gaussian_filter1d

    dense = resample_polyline(points, 0.01)
    if sigma_m <= 0 or len(dense) < 3:
        return dense
    smooth = gaussian_filter1d(dense, sigma_m / 0.01, axis=0, mode="nearest")
    return smooth - smooth[0] + dense[0]


def _initial_angle_deg(points: np.ndarray, segment_m: float) -> float:
    arc = _arc(points)
    s = min(arc[-1], segment_m)
    tip = np.array([np.interp(s, arc, points[:, k]) for k in range(3)])
    direction = tip - points[0]
    return float(np.degrees(np.arccos(np.clip(direction @ UP / np.linalg.norm(direction), -1, 1))))


def _droop(points: np.ndarray, amount: float) -> np.ndarray:
    """Bend a branch down: the tip drops ``amount`` times the length, quadratically in arc."""
    arc = _arc(points)
    out = points.copy()
    out[:, 2] -= amount * arc[-1] * (arc / arc[-1]) ** 2
    return out


def _truncate(points: np.ndarray, length_m: float) -> np.ndarray:
    """The first ``length_m`` of a polyline (all of it when shorter)."""
    arc = _arc(points)
    if arc[-1] <= length_m:
        return points
    end = [np.interp(length_m, arc, points[:, k]) for k in range(3)]
    return np.vstack([points[arc < length_m], end])


def _clip_height(points: np.ndarray, lowest_m: float) -> np.ndarray:
    """The branch up to the first point below ``lowest_m``."""
    below = np.flatnonzero(points[1:, 2] < lowest_m)
    return points if len(below) == 0 else points[: below[0] + 1]


# --- trunks -------------------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def _cached_seeds(folder: str | None) -> tuple[SeedTree, ...]:
    return load_seeds(folder)


def _straighten_base(trunk: np.ndarray, height_m: float = 0.6) -> np.ndarray:
    """The trunk made vertical up to ``height_m`` (then following its own shape).

    Lateral offsets are taken relative to the trunk point at ``height_m`` and the kink there is
    smoothed over a few centimetres, so the ground-truth section at 30 cm is a horizontal cut
    of an upright cylinder (no tilt, no ellipse).
    """
    from scipy.ndimage import gaussian_filter1d

    dense = resample_polyline(trunk, 0.01)
    z = dense[:, 2]
    anchor = np.array([np.interp(height_m, z, dense[:, k]) for k in range(2)])
    lateral = np.where((z < height_m)[:, None], 0.0, dense[:, :2] - anchor)
    lateral = gaussian_filter1d(lateral, 4.0, axis=0, mode="nearest")
    lateral[z < height_m - 0.15] = 0.0
    return np.column_stack([lateral, z])


def _real_trunk(rng, seed: SeedTree, height_m: float) -> np.ndarray:
    azimuth = rng.uniform(0, 2 * np.pi)
    trunk = (seed.trunk_m - seed.trunk_m[0]) * (height_m / seed.height_m)
    trunk = trunk @ _rotation(UP, azimuth).T
    if rng.random() < 0.5:
        trunk[:, 0] *= -1
    return _straighten_base(trunk)


def _procedural_trunk(rng, height_m: float, config: TreeConfig) -> np.ndarray:
    z = np.linspace(0.0, height_m, 60)
    lean = np.radians(rng.uniform(0, 4))
    lean_azimuth = rng.uniform(0, 2 * np.pi)
    amplitude = config.curvature_cm / 100
    x = np.tan(lean) * z * np.cos(lean_azimuth) + _smooth_noise(rng, z, amplitude, (0.6, 1.6))
    y = np.tan(lean) * z * np.sin(lean_azimuth) + _smooth_noise(rng, z, amplitude, (0.6, 1.6))
    trunk = np.stack([x, y, z], axis=1)
    trunk[:, :2] -= trunk[0, :2]
    return _straighten_base(trunk)


def _draw_graft_union(realism: np.random.Generator, config: TreeConfig) -> GraftUnion | None:
    """The tree's graft union (None on trees without one)."""
    if realism.random() >= config.graft_union_probability:
        return None
    strong = realism.random() < config.strong_graft_union_probability
    knee = realism.random() < config.knee_probability
    height = realism.uniform(*config.graft_union_height_range_m)
    peak = realism.uniform(
        *(config.strong_graft_union_peak_ratio_range if strong else config.graft_union_peak_ratio_range)
    )
    return GraftUnion(
        height_m=height,
        width_m=realism.uniform(*config.graft_union_width_range_m),
        peak_ratio=peak,
        # At most halfway to the peak, so that the union stays a bulge above the rootstock.
        rootstock_ratio=min(realism.uniform(*config.rootstock_ratio_range), (1 + peak) / 2),
        knee_offset_cm=realism.uniform(*config.knee_offset_range_cm) if knee else 0.0,
        # Short unions bend over their whole height, from the ground up.
        knee_length_m=min(realism.uniform(*config.knee_length_range_m), height) if knee else 0.0,
        knee_azimuth_deg=realism.uniform(0, 360) if knee else 0.0,
    )


def _refine_base(trunk: np.ndarray, union: GraftUnion, spacing_m: float) -> np.ndarray:
    """The trunk with nodes at most ``spacing_m`` apart from the base to 3 widths above the union.

    One node sits at the union's peak, so that the skeleton, and the tube mesh built on it,
    follow the swelling's shape instead of cutting its corners. The base must rise
    monotonically up to there (it is vertical below 45 cm).
    """
    top = int(np.argmax(trunk[:, 2] >= union.height_m + 3 * union.width_m))
    z_top = trunk[top, 2]
    below = np.linspace(0.0, union.height_m, int(np.ceil(union.height_m / spacing_m)) + 1)
    above = np.linspace(union.height_m, z_top, max(2, int(np.ceil((z_top - union.height_m) / spacing_m)) + 1))
    z = np.concatenate([below[:-1], above])
    base = np.stack([np.interp(z, trunk[: top + 1, 2], trunk[: top + 1, k]) for k in range(3)], axis=1)
    return np.vstack([base, trunk[top + 1 :]])


def _bend_knee(trunk: np.ndarray, union: GraftUnion) -> np.ndarray:
    """The trunk above the union moved ``knee_offset_cm`` sideways, smoothly over ``knee_length_m``."""
    t = np.clip((trunk[:, 2] - (union.height_m - union.knee_length_m)) / union.knee_length_m, 0.0, 1.0)
    azimuth = np.radians(union.knee_azimuth_deg)
    bent = trunk.copy()
    bent[:, :2] += np.outer(union.knee_offset_cm / 100 * t * t * (3 - 2 * t), [np.cos(azimuth), np.sin(azimuth)])
    return bent


def _trunk_radii(
    trunk: np.ndarray, trunk_diameter_m: float, union: GraftUnion | None, config: TreeConfig
) -> np.ndarray:
    """Trunk radii (m): a linear taper, swollen at the union, of the drawn diameter at the ground-truth height."""
    min_radius = config.min_radius_cm / 100
    trunk_arc = _arc(trunk)
    z_measure = config.traits.trunk_diameter_height_cm / 100
    s_measure = np.interp(z_measure, trunk[:, 2], trunk_arc)
    base_radius = trunk_diameter_m / 2 / (1 + config.trunk_taper * s_measure / trunk_arc[-1])
    radii = np.maximum(base_radius * (1 + config.trunk_taper * trunk_arc / trunk_arc[-1]), min_radius)
    if union is None:
        return radii
    # Relative to the swelling's tail at the ground-truth height, which keeps the drawn diameter there.
    return np.maximum(radii * union.radius_factor(trunk[:, 2]) / union.radius_factor(z_measure), min_radius)


def _grow_trunk(
    trunk: np.ndarray, trunk_diameter_m: float, union: GraftUnion | None, config: TreeConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Trunk nodes and radii (m) from a trunk centreline, with the graft union when there is one."""
    spacing = config.node_spacing_cm / 100
    trunk = resample_polyline(trunk, spacing)
    if union is None:
        return trunk, _trunk_radii(trunk, trunk_diameter_m, None, config)
    trunk = _refine_base(trunk, union, spacing / 4)
    radii = _trunk_radii(trunk, trunk_diameter_m, union, config)
    # The knee moves nodes sideways only, so the heights the radii were drawn from stay.
    return (_bend_knee(trunk, union) if union.knee_offset_cm > 0 else trunk), radii


# --- branches -----------------------------------------------------------------------------


@dataclass
class _Branch:
    points: np.ndarray  # (M, 3), points[0] is the attachment (a node of the parent)
    radii: np.ndarray  # (M,), radii[0] is the branch's basal radius
    order: int
    parent: int  # index into the branch list (0 = trunk)
    attachment: int  # node index within the parent's points


def _taper(points: np.ndarray, basal_radius: float, taper: float, min_radius: float) -> np.ndarray:
    arc = _arc(points)
    return np.maximum(basal_radius * (1 + taper * arc / max(arc[-1], 1e-9)), min_radius)


def _aim(
    polyline: np.ndarray, azimuth: float, angle_deg: float, parent_axis: np.ndarray, config: TreeConfig
) -> np.ndarray:
    """Rotate a branch (relative to its start) to ``azimuth`` and a crotch angle from ``parent_axis``.

    The crotch angle is measured as the trait definition does: over the first
    ``crotch_segment_cm`` of the branch, against the parent's axis at the attachment.
    """
    relative = polyline - polyline[0]
    head = relative[min(len(relative) - 1, 3)]
    relative = relative @ _rotation(UP, azimuth - np.arctan2(head[1], head[0])).T
    arc = _arc(relative)
    s = min(arc[-1], config.traits.crotch_segment_cm / 100)
    direction = np.array([np.interp(s, arc, relative[:, k]) for k in range(3)])
    direction /= np.linalg.norm(direction)
    now = np.arccos(np.clip(direction @ parent_axis, -1, 1))
    normal = np.cross(parent_axis, direction)
    if np.linalg.norm(normal) < 1e-9:
        normal = np.cross(parent_axis, [np.cos(azimuth), np.sin(azimuth), 0.0])
    # Rotating about parent_axis x direction by +a takes the branch a further from the axis.
    return relative @ _rotation(normal, np.radians(angle_deg) - now).T


def _procedural_shape(rng, length_m: float, angle_deg: float, azimuth: float, config: TreeConfig) -> np.ndarray:
    """A branch leaving at ``angle_deg`` from the vertical, arching outwards, relative to its start."""
    n = max(3, int(np.ceil(length_m / (config.node_spacing_cm / 100))))
    s = np.linspace(0, length_m, n + 1)
    # Upward-leaving branches bend outwards (tip angle rises towards horizontal).
    tip_angle = angle_deg + rng.uniform(0, 25) * (angle_deg < 90)
    angles = np.radians(angle_deg + (tip_angle - angle_deg) * (s / length_m))
    lateral = _smooth_noise(rng, s, config.curvature_cm / 100, (0.3, 0.8)) / max(length_m, 0.1)
    headings = azimuth + lateral
    steps = np.stack([np.sin(angles) * np.cos(headings), np.sin(angles) * np.sin(headings), np.cos(angles)], axis=1)
    points = np.vstack([[0, 0, 0], np.cumsum(steps[1:] * np.diff(s)[:, None], axis=0)])
    return _droop(points, rng.uniform(*config.droop_range) * 2)


class _Collider:
    """Centreline samples of the accepted branches, for branch-branch collision tests."""

    def __init__(self, spacing_m: float, clearance_m: float):
        self.spacing, self.clearance = spacing_m, clearance_m
        self.points = np.empty((0, 3))
        self.radii = np.empty(0)
        self.owner = np.empty(0, dtype=np.int64)
        self._tree: cKDTree | None = None

    def add(self, index: int, points: np.ndarray, radii: np.ndarray):
        dense, dense_r = self._densify(points, radii)
        self.points = np.vstack([self.points, dense])
        self.radii = np.concatenate([self.radii, dense_r])
        self.owner = np.concatenate([self.owner, np.full(len(dense), index)])
        self._tree = None

    def _densify(self, points, radii):
        arc = _arc(points)
        s = np.linspace(0, arc[-1], max(2, int(np.ceil(arc[-1] / self.spacing)) + 1))
        dense = np.stack([np.interp(s, arc, points[:, k]) for k in range(3)], axis=1)
        return dense, np.interp(s, arc, radii)

    def first_collision(self, points: np.ndarray, radii: np.ndarray, ignore: tuple[int, ...]) -> float | None:
        """Arc length along the new branch of its first collision, or None."""
        from scipy.spatial import cKDTree

        if len(self.points) == 0:
            return None
        if self._tree is None:
            self._tree = cKDTree(self.points)
        tree = self._tree
        dense, dense_r = self._densify(points, radii)
        arc = _arc(dense)
        # The base sits inside its parent: test only beyond the parent's surface.
        start = np.searchsorted(arc, radii[0] * 2 + self.clearance)
        reach = dense_r + self.radii.max() + self.clearance
        for i in range(start, len(dense)):
            for j in tree.query_ball_point(dense[i], reach[i]):
                if self.owner[j] in ignore:
                    continue
                if np.linalg.norm(dense[i] - self.points[j]) < dense_r[i] + self.radii[j] + self.clearance:
                    return float(arc[i])
        return None


def _accept(
    branch: _Branch, index: int, collider: _Collider, ignore: tuple[int, ...], config: TreeConfig
) -> _Branch | None:
    """The branch, cut short at a collision when most of it survives; None when it must go."""
    hit = collider.first_collision(branch.points, branch.radii, ignore)
    if hit is None:
        return branch
    length = _arc(branch.points)[-1]
    keep = hit - branch.radii[0] - config.collision_clearance_cm / 100
    if keep < max(0.6 * length, config.traits.min_branch_length_cm / 100 + 0.05):
        return None
    n = max(2, int(np.searchsorted(_arc(branch.points), keep)))
    return _Branch(branch.points[:n], branch.radii[:n], branch.order, branch.parent, branch.attachment)


# --- primaries ----------------------------------------------------------------------------


@dataclass
class _Crown:
    """What the primary branches of one tree share."""

    mode: str
    trunk: np.ndarray
    trunk_radii: np.ndarray
    trunk_diameter_m: float
    height_m: float
    low_m: float  # attachment height of the lowest regular primary
    top_m: float  # and of the highest
    length_scale: float  # real2sim: per-tree scale of the donor branches
    longest_m: float  # procedural: length of the lowest tier
    short_probability: float  # chance that a primary is short (young trees)
    phase_deg: float  # azimuth of the first regular primary, before jitter
    pool: list  # real2sim: (seed, branch index) of every donor branch
    pool_ratios: np.ndarray  # real2sim: their attachment ratios


def _draw_crown(
    rng,
    realism,
    mode: str,
    kind: str,
    n_regular: int,
    source_seed: SeedTree | None,
    trunk: np.ndarray,
    trunk_radii: np.ndarray,
    trunk_diameter_m: float,
    height_m: float,
    config: TreeConfig,
) -> tuple[_Crown, np.ndarray]:
    """The crown's shared draws and the attachment ratios (0-1, sorted) of the regular primaries."""
    length_factor = realism.uniform(*config.young_branch_length_factor_range) if kind == "young" else 1.0
    length_scale = longest = float("nan")
    pool, pool_ratios = [], np.empty(0)
    if mode == "real2sim":
        assert source_seed is not None  # real2sim always draws a seed tree
        # Seed attachment ratios, so the crown keeps the seed's vertical distribution.
        ratios = np.sort(
            np.clip(rng.choice(source_seed.attachment_ratios, n_regular) + rng.normal(0, 0.02, n_regular), 0, 1)
        )
        seeds = _cached_seeds(config.seed_folder)
        pool = [(s, b) for s in seeds for b in range(len(s.branches_m))]
        pool_ratios = np.array([s.attachment_ratios[b] for s, b in pool])
        length_scale = rng.uniform(*config.branch_length_scale_range) * length_factor
    else:
        ratios = np.sort((np.arange(n_regular) + rng.uniform(0, 1, n_regular)) / n_regular)
        longest = rng.uniform(*config.procedural_branch_length_range_m) * length_factor
    crown = _Crown(
        mode=mode,
        trunk=trunk,
        trunk_radii=trunk_radii,
        trunk_diameter_m=trunk_diameter_m,
        height_m=height_m,
        low_m=config.lowest_branch_height_m,
        top_m=0.95 * height_m,
        length_scale=length_scale,
        longest_m=longest,
        short_probability=config.young_short_branch_probability if kind == "young" else 0.0,
        phase_deg=rng.uniform(0, 360),
        pool=pool,
        pool_ratios=pool_ratios,
    )
    return crown, ratios


def _real_primary(
    gen, crown: _Crown, donor_ratio: float, azimuth: float, axis: np.ndarray, short_m: float | None, config: TreeConfig
) -> tuple[np.ndarray, float]:
    """A donor branch (relative to its start) re-aimed to ``azimuth``, and its basal radius (m)."""
    nearest = np.argsort(np.abs(crown.pool_ratios - donor_ratio))[:3]
    donor, b = crown.pool[int(gen.choice(nearest))]
    shape = smooth_polyline(donor.branches_m[b] - donor.branches_m[b][0], config.real_branch_smoothing_cm / 100)
    shape = shape * crown.length_scale * gen.uniform(0.85, 1.15)
    if short_m is not None:
        # The donor's base, not the donor shrunk: its bends keep their real size.
        shape = _truncate(shape, short_m)
    angle = np.clip(
        _initial_angle_deg(shape, config.traits.crotch_segment_cm / 100)
        + gen.normal(0, config.branch_angle_jitter_deg),
        *config.branch_angle_range_deg,
    )
    shape = _droop(_aim(shape, azimuth, angle, axis, config), gen.uniform(*config.droop_range))
    basal = (
        donor.branch_radii_m[b][0]
        * gen.uniform(0.85, 1.15)
        * (crown.trunk_diameter_m / (2 * donor.trunk_base_radius_m)) ** 0.5
    )
    return shape, basal


def _procedural_primary(
    gen,
    crown: _Crown,
    z: float,
    azimuth: float,
    axis: np.ndarray,
    local_trunk_radius: float,
    short_m: float | None,
    config: TreeConfig,
) -> tuple[np.ndarray, float]:
    """A procedural branch for height ``z`` (m) (relative to its start), and its basal radius (m)."""
    # Low branches sit below the lowest tier and take its length and angles.
    relative_height = max(0.0, (z - crown.low_m) / max(crown.top_m - crown.low_m, 1e-6))
    length = max(0.15, crown.longest_m * (1 - 0.75 * relative_height) * gen.uniform(0.7, 1.15))
    if short_m is not None:
        length = short_m
    mean_angle = 85 - 30 * relative_height
    angle = np.clip(gen.normal(mean_angle, 12), *config.branch_angle_range_deg)
    shape = _aim(_procedural_shape(gen, length, angle, azimuth, config), azimuth, angle, axis, config)
    return shape, local_trunk_radius * gen.uniform(0.3, 0.5)


def _grow_primary(
    gen,
    realism,
    crown: _Crown,
    z: float,
    donor_ratio: float,
    azimuth_of,
    lowest_point_m: float,
    index: int,
    collider: _Collider,
    config: TreeConfig,
) -> _Branch | None:
    """A primary leaving the trunk near height ``z`` (m), or None when every attempt collides.

    ``gen`` draws its shape; ``azimuth_of(attempt)`` gives the azimuth (rad) of each attempt.
    """
    trunk = crown.trunk
    spacing, min_radius = config.node_spacing_cm / 100, config.min_radius_cm / 100
    node = int(np.argmin(np.abs(trunk[:, 2] - z)))
    local_trunk_radius = crown.trunk_radii[node]
    axis = trunk[min(node + 1, len(trunk) - 1)] - trunk[max(node - 1, 0)]
    axis /= np.linalg.norm(axis)
    for attempt in range(config.max_attempts):
        azimuth = azimuth_of(attempt)
        short_m = (
            realism.uniform(*config.young_short_branch_length_range_m)
            if realism.random() < crown.short_probability
            else None
        )
        if crown.mode == "real2sim":
            shape, basal = _real_primary(gen, crown, donor_ratio, azimuth, axis, short_m, config)
        else:
            shape, basal = _procedural_primary(gen, crown, z, azimuth, axis, local_trunk_radius, short_m, config)
        basal = float(np.clip(basal, min_radius, config.max_branch_to_trunk_ratio * local_trunk_radius))
        points = _clip_height(resample_polyline(trunk[node] + shape, spacing), lowest_point_m)
        if len(points) < 3:
            continue
        candidate = _Branch(points, _taper(points, basal, config.branch_taper, min_radius), 1, 0, node)
        accepted = _accept(candidate, index, collider, (0,), config)
        if accepted is not None:
            return accepted
    return None


def _counted(branch: _Branch, config: TreeConfig) -> bool:
    return _arc(branch.points)[-1] * 100 >= config.traits.min_branch_length_cm


def _draw_low_branch_heights(realism, n_primary: int, config: TreeConfig) -> np.ndarray:
    """Attachment heights (m) of the tree's low branches (none on most trees)."""
    if realism.random() >= config.low_branch_probability:
        return np.empty(0)
    low, high = config.low_branch_count_range
    count = min(int(realism.integers(low, high + 1)), n_primary)
    return realism.uniform(*config.low_branch_height_range_m, count)


def _low_branch_azimuth(realism, toward_camera: bool, config: TreeConfig) -> float:
    """Azimuth (rad) of a low branch: near the camera's direction, or anywhere."""
    if toward_camera:
        spread = np.radians(config.low_branch_camera_spread_deg)
        return np.radians(CAMERA_AZIMUTH_DEG) + realism.uniform(-spread, spread)
    return realism.uniform(0, 2 * np.pi)


def _grow_low_branches(
    realism, crown: _Crown, heights: np.ndarray, branches: list, collider: _Collider, config: TreeConfig
) -> int:
    """Grow the low branches (all draws from ``realism``) onto ``branches``; returns how many were dropped."""
    dropped = 0
    for i, z in enumerate(heights):
        toward_camera = i == 0
        branch = _grow_primary(
            realism,
            realism,
            crown,
            z,
            z / crown.height_m,
            lambda attempt, toward_camera=toward_camera: _low_branch_azimuth(realism, toward_camera, config),
            config.low_branch_lowest_point_m,
            len(branches),
            collider,
            config,
        )
        if branch is None:
            dropped += 1
            continue
        collider.add(len(branches), branch.points, branch.radii)
        branches.append(branch)
    return dropped


def _grow_regular_primaries(
    rng,
    realism,
    crown: _Crown,
    ratios: np.ndarray,
    min_count: int,
    branches: list,
    collider: _Collider,
    config: TreeConfig,
) -> int:
    """Grow primaries at ``ratios`` of the leader onto ``branches``; returns how many were dropped."""
    counted = sum(_counted(b, config) for b in branches[1:])
    dropped = 0
    k = 0
    # Refill with branches at random heights while collisions or short donors leave fewer
    # countable primaries than the range asks for (at most 2 * min_count extra tries).
    while k < len(ratios) or (counted < min_count and k < len(ratios) + 2 * min_count):
        ratio = ratios[k] if k < len(ratios) else rng.uniform(0, 1)
        z = crown.low_m + ratio * (crown.top_m - crown.low_m)
        golden = crown.phase_deg + k * GOLDEN_ANGLE_DEG
        branch = _grow_primary(
            rng,
            realism,
            crown,
            z,
            ratio,
            lambda attempt, golden=golden: np.radians(golden + rng.normal(0, 20) + attempt * 60),
            config.lowest_branch_point_m,
            len(branches),
            collider,
            config,
        )
        k += 1
        if branch is None:
            dropped += 1
            continue
        collider.add(len(branches), branch.points, branch.radii)
        branches.append(branch)
        counted += _counted(branch, config)
    return dropped


# --- the tree -----------------------------------------------------------------------------


def _pick_mode(rng, config: TreeConfig) -> str:
    if config.mode == "mixed":
        return "procedural" if rng.random() < config.procedural_fraction else "real2sim"
    return config.mode


def _kind_ranges(config: TreeConfig, kind: str) -> tuple[tuple, tuple, tuple]:
    """Height (m), trunk diameter (cm) and primary count ranges of a young or mature tree."""
    if kind == "young":
        return config.young_height_range_m, config.young_trunk_diameter_range_cm, config.young_primary_count_range
    return config.height_range_m, config.trunk_diameter_range_cm, config.primary_count_range


def _grow_secondaries(rng, branches: list, collider: _Collider, config: TreeConfig) -> int:
    """Second-order branches on the primaries, leaning outwards and upwards; returns how many were dropped."""
    spacing, min_radius = config.node_spacing_cm / 100, config.min_radius_cm / 100
    dropped = 0
    for parent_index in range(1, len(branches)):
        parent = branches[parent_index]
        parent_arc = _arc(parent.points)
        if parent_arc[-1] < 0.25 or rng.random() >= config.secondary_probability:
            continue
        for _ in range(1 + int(rng.random() < 0.4)):
            s = rng.uniform(0.3, 0.8) * parent_arc[-1]
            node = int(np.clip(np.searchsorted(parent_arc, s), 1, len(parent.points) - 2))
            tangent = parent.points[node + 1] - parent.points[node - 1]
            tangent /= np.linalg.norm(tangent)
            side = np.cross(tangent, UP if abs(tangent[2]) < 0.95 else np.array([1.0, 0, 0]))
            side /= np.linalg.norm(side)
            swing = _rotation(tangent, rng.uniform(-np.pi / 2, np.pi / 2)) @ side  # upper half-plane
            if swing[2] < 0:
                swing = -swing
            direction = _rotation(np.cross(tangent, swing), np.radians(rng.uniform(30, 60))) @ tangent
            length = max(
                0.08, rng.uniform(*config.secondary_length_fraction_range) * (parent_arc[-1] - parent_arc[node])
            )
            n = max(3, int(np.ceil(length / spacing)))
            s_local = np.linspace(0, length, n + 1)
            points = parent.points[node] + np.outer(s_local, direction)
            points = _clip_height(_droop(points, rng.uniform(*config.droop_range)), config.lowest_branch_point_m)
            if len(points) < 3:
                continue
            basal = float(
                np.clip(
                    parent.radii[node] * rng.uniform(*config.secondary_radius_scale_range),
                    min_radius,
                    parent.radii[node],
                )
            )
            candidate = _Branch(points, _taper(points, basal, config.branch_taper, min_radius), 2, parent_index, node)
            accepted = _accept(candidate, len(branches), collider, (parent_index,), config)
            if accepted is None:
                dropped += 1
                continue
            collider.add(len(branches), accepted.points, accepted.radii)
            branches.append(accepted)
    return dropped


def _lean(branches: list[_Branch], lean_deg: float, azimuth_deg: float) -> list[_Branch]:
    """The branches rotated about the trunk base (the origin) so the tree leans towards ``azimuth_deg``."""
    azimuth = np.radians(azimuth_deg)
    # Turning about this horizontal axis tips +z towards the azimuth.
    rotation = _rotation(np.array([-np.sin(azimuth), np.cos(azimuth), 0.0]), np.radians(lean_deg))
    return [_Branch(b.points @ rotation.T, b.radii, b.order, b.parent, b.attachment) for b in branches]


def generate_tree(seed: int, config: TreeConfig = TreeConfig()) -> SyntheticTree:
    """Generate one synthetic tall-spindle apple tree with its exact ground truth.

    Parameters
    ----------
    seed : int
        Tree seed (any non-negative integer); the same seed and config give the same tree.
    config : TreeConfig
        Ranges and modelling choices.

    Returns
    -------
    SyntheticTree
        Skeleton, tube mesh and ground-truth traits in the tree frame (metres, z up, trunk
        base at the origin).

    Examples
    --------
    The tree of notebook 00, grown from a real tree's skeleton; the same seed gives it again:

    >>> import numpy as np
    >>> tree = generate_tree(2024, TreeConfig(mode="real2sim"))
    >>> tree.source, tree.kind, tree.skeleton.n_nodes, len(tree.mesh.faces), tree.mesh.is_watertight
    ('tree2', 'mature', 1035, 40104, True)
    >>> traits = tree.traits
    >>> round(traits.trunk_diameter_cm, 2), traits.branch_count, round(traits.tree_height_m, 2)
    (3.75, 24, 3.43)
    >>> bool(np.array_equal(generate_tree(2024).skeleton.positions_m, tree.skeleton.positions_m))
    True
    """
    from datr_tools.skeleton.mesh import tube_mesh

    if int(seed) < 0:
        raise DatrInputError(f"tree seed must be non-negative, got {seed}")
    rng = np.random.default_rng(int(seed))
    # Every feature added after v1 draws from this second stream, which leaves ``rng``'s
    # sequence, and so the trees of TreeConfig.v1(), as they were.
    realism = stream("tree_realism", seed)
    mode = _pick_mode(rng, config)
    kind = "young" if realism.random() < config.young_fraction else "mature"
    height_range, diameter_range, count_range = _kind_ranges(config, kind)
    height = rng.uniform(*height_range)
    trunk_diameter = rng.uniform(*diameter_range) / 100

    source_seed = None
    if mode == "real2sim":
        seeds = _cached_seeds(config.seed_folder)
        source_seed = seeds[rng.integers(len(seeds))]
        trunk = _real_trunk(rng, source_seed, height)
        source = source_seed.name
    else:
        trunk = _procedural_trunk(rng, height, config)
        source = "procedural"
    union = _draw_graft_union(realism, config)
    trunk, trunk_radii = _grow_trunk(trunk, trunk_diameter, union, config)
    branches = [_Branch(trunk, trunk_radii, 0, -1, -1)]
    collider = _Collider(config.node_spacing_cm / 100 / 2, config.collision_clearance_cm / 100)
    collider.add(0, trunk, trunk_radii)

    n_primary = int(rng.integers(count_range[0], count_range[1] + 1))
    low_heights = _draw_low_branch_heights(realism, n_primary, config)
    crown, ratios = _draw_crown(
        rng,
        realism,
        mode,
        kind,
        n_primary - len(low_heights),
        source_seed,
        trunk,
        trunk_radii,
        trunk_diameter,
        height,
        config,
    )
    # Low branches first: they must not lose their place near the ground to the crown.
    dropped = _grow_low_branches(realism, crown, low_heights, branches, collider, config)
    low_branches = len(branches) - 1
    dropped += _grow_regular_primaries(rng, realism, crown, ratios, count_range[0], branches, collider, config)
    dropped += _grow_secondaries(rng, branches, collider, config)

    lean_deg, lean_azimuth_deg = realism.uniform(*config.lean_range_deg), realism.uniform(0, 360)
    skeleton = _assemble(_lean(branches, lean_deg, lean_azimuth_deg))
    mesh = tube_mesh(
        skeleton, trunk_sides=config.trunk_sides, branch_sides=config.branch_sides, twig_sides=config.twig_sides
    )
    traits = traits_from_skeleton(skeleton, config.traits, method="ground_truth")
    return SyntheticTree(
        seed=int(seed),
        mode=mode,
        source=source,
        skeleton=skeleton,
        mesh=mesh,
        traits=traits,
        config=config,
        dropped_branches=dropped,
        kind=kind,
        graft_union=union,
        lean_deg=float(lean_deg),
        lean_azimuth_deg=float(lean_azimuth_deg),
        low_branches=low_branches,
    )


def _assemble(branches: list[_Branch]) -> TreeSkeleton:
    """Branch list -> TreeSkeleton: trunk nodes first, then each branch after its parent."""
    positions, radii, parents, branch_ids, orders = [], [], [], [], []
    first_node = []  # global index of each branch's points[0] (for the trunk: node 0)
    count = 0
    for index, branch in enumerate(branches):
        if index == 0:
            own = branch.points
            own_radii = branch.radii
            branch_parents = np.arange(-1, len(own) - 1)
            first_node.append(0)
        else:
            parent_global = first_node[branch.parent] + branch.attachment
            own, own_radii = branch.points[1:], branch.radii[1:]
            branch_parents = np.concatenate([[parent_global], count + np.arange(len(own) - 1)])
            first_node.append(count - 1)  # points[k] is global node count - 1 + k
        positions.append(own)
        radii.append(own_radii)
        parents.append(branch_parents)
        branch_ids.append(np.full(len(own), index))
        orders.append(np.full(len(own), branch.order))
        count += len(own)
    return TreeSkeleton(
        np.concatenate(positions),
        np.concatenate(radii),
        np.concatenate(parents),
        np.concatenate(branch_ids),
        np.concatenate(orders),
    )


def tree_from_skeleton(path: str | Path, config: TreeConfig = TreeConfig(), *, seed: int) -> SyntheticTree:
    """A tree given as an AppleQSM skeleton file (the real2sim JSON of the seeds, centimetres),
    meshed and measured like a generated one: its truth is that skeleton.

    Parameters
    ----------
    path : str or Path
        The skeleton JSON (:func:`~datr_tools.synth.seeds.read_seed`); the file carries the
        trunk's base radius only, so the trunk tapers by ``config.trunk_taper``.
    config : TreeConfig
        Mesh resolution, trunk taper and trait definitions.
    seed : int
        The tree's seed (its scene, camera and stereo noise draw from it).

    Raises
    ------
    DatrInputError
        When the file is not a readable skeleton (naming it).
    """
    from datr_tools.skeleton.mesh import tube_mesh

    path = Path(path)
    skeleton = load_seed_skeleton(path, trunk_taper=config.trunk_taper)
    mesh = tube_mesh(
        skeleton, trunk_sides=config.trunk_sides, branch_sides=config.branch_sides, twig_sides=config.twig_sides
    )
    traits = traits_from_skeleton(skeleton, config.traits, method="ground_truth")
    return SyntheticTree(
        int(seed), "skeleton", path.name, skeleton, mesh, traits, config, 0, "given", None, 0.0, 0.0, 0
    )
