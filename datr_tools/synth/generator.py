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

Everything is drawn from one ``numpy`` generator seeded by the tree seed, so a seed and a
configuration fix the tree.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TreeSkeleton
from datr_tools.synth.mesh import tube_mesh
from datr_tools.synth.seeds import SeedTree, load_seeds
from datr_tools.traits.definitions import TraitConfig, TreeTraits, traits_from_skeleton

MODES = ("real2sim", "procedural", "mixed")
UP = np.array([0.0, 0.0, 1.0])
GOLDEN_ANGLE_DEG = 137.508


@dataclass(frozen=True)
class TreeConfig:
    """How synthetic trees are drawn (ranges are sampled uniformly per tree or per branch).

    Attributes
    ----------
    mode : str
        ``"real2sim"``, ``"procedural"`` or ``"mixed"``.
    procedural_fraction : float
        Share of procedural trees in ``"mixed"`` mode.
    height_range_m : tuple of float
        Height of the central leader's top above the trunk base.
    trunk_diameter_range_cm : tuple of float
        Trunk diameter at ``traits.trunk_diameter_height_cm`` (the ground-truth height).
    primary_count_range : tuple of int
        Primary branches attempted; collision removal may drop a few.
    branch_angle_range_deg : tuple of float
        Crotch angles from the leader (real2sim: the seed branch's angle, perturbed, is clipped
        into this range).
    branch_angle_jitter_deg : float
        Standard deviation of the crotch-angle perturbation of real branches.
    branch_length_scale_range : tuple of float
        Per-tree length scale of real branches (the seeds' median branch is 34-54 cm long).
    procedural_branch_length_range_m : tuple of float
        Length of the lowest procedural branches; higher tiers are shorter (conical crown).
    droop_range : tuple of float
        Extra drop of a branch tip under gravity as a fraction of its length (procedural
        branches get twice this: real branches already droop).
    curvature_cm : float
        Amplitude of the smooth random bending of procedural branches and trunks.
    real_branch_smoothing_cm : float
        Gaussian smoothing (along the centreline) of real branches, which removes AppleQSM's
        centimetre-scale zig-zag but keeps their bends.
    max_branch_to_trunk_ratio : float
        Primary basal diameter at most this fraction of the trunk diameter at its height.
    lowest_branch_height_m : float
        No primary leaves the trunk lower (keeps the trunk section at 30 cm clear).
    lowest_branch_point_m : float
        Branches are cut where they droop below this height.
    secondary_probability : float
        Chance that a primary branch carries second-order branches.
    secondary_radius_scale_range : tuple of float
        Second-order basal radius relative to the parent's radius at the attachment.
    secondary_length_fraction_range : tuple of float
        Second-order length relative to the rest of the parent beyond the attachment.
    trunk_taper, branch_taper : float
        Relative radius change from base to tip (linear).
    min_radius_cm : float
        No branch is thinner.
    node_spacing_cm : float
        Spacing of skeleton nodes along every centreline.
    collision_clearance_cm : float
        Two branches closer than the sum of their radii plus this collide.
    max_attempts : int
        Tries per branch (new source branch / azimuth) before it is dropped after a collision.
    trunk_sides, branch_sides, twig_sides : int
        Mesh ring resolution (see :func:`datr_tools.synth.mesh.tube_mesh`).
    seed_folder : str, optional
        Seed skeleton folder; the bundled ``sample_data/seeds`` by default.
    traits : TraitConfig
        Trait definitions used for the ground truth.
    """

    mode: str = "real2sim"
    procedural_fraction: float = 0.3
    height_range_m: tuple[float, float] = (2.5, 3.85)
    trunk_diameter_range_cm: tuple[float, float] = (3.5, 7.0)
    primary_count_range: tuple[int, int] = (15, 45)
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
        for name in ("height_range_m", "trunk_diameter_range_cm", "primary_count_range", "branch_angle_range_deg",
                     "branch_length_scale_range", "procedural_branch_length_range_m", "droop_range",
                     "secondary_radius_scale_range", "secondary_length_fraction_range"):
            low, high = getattr(self, name)
            if not low <= high:
                raise DatrInputError(f"TreeConfig.{name} must be (low, high) with low <= high, got {(low, high)}")
        if self.height_range_m[0] <= self.traits.trunk_diameter_height_cm / 100 + 0.5:
            raise DatrInputError("TreeConfig.height_range_m must lie well above the trunk-diameter height")
        if self.node_spacing_cm <= 0 or self.min_radius_cm <= 0:
            raise DatrInputError("TreeConfig.node_spacing_cm and min_radius_cm must be positive")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "TreeConfig":
        data = dict(data)
        traits = TraitConfig(**data.pop("traits", {}))
        tuples = {k: tuple(v) for k, v in data.items() if isinstance(v, list)}
        return cls(**{**data, **tuples, "traits": traits})


@dataclass(frozen=True)
class SyntheticTree:
    """One generated tree and its exact ground truth.

    Attributes
    ----------
    seed : int
        The tree seed.
    mode : str
        ``"real2sim"`` or ``"procedural"`` (what ``"mixed"`` chose).
    source : str
        The seed tree whose trunk was used (real2sim) or ``"procedural"``.
    skeleton : TreeSkeleton
        Tree frame: metres, z up, trunk base at the origin.
    mesh : trimesh.Trimesh
        Tube mesh in the same frame (see :func:`~datr_tools.synth.mesh.tube_mesh`).
    traits : TreeTraits
        Ground truth from :func:`~datr_tools.traits.traits_from_skeleton` (method ``"ground_truth"``).
    config : TreeConfig
        The configuration used.
    dropped_branches : int
        Branches removed by collision removal.
    """

    seed: int
    mode: str
    source: str
    skeleton: TreeSkeleton
    mesh: trimesh.Trimesh
    traits: TreeTraits
    config: TreeConfig
    dropped_branches: int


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


# --- branches -----------------------------------------------------------------------------

@dataclass
class _Branch:
    points: np.ndarray      # (M, 3), points[0] is the attachment (a node of the parent)
    radii: np.ndarray       # (M,), radii[0] is the branch's basal radius
    order: int
    parent: int             # index into the branch list (0 = trunk)
    attachment: int         # node index within the parent's points


def _taper(points: np.ndarray, basal_radius: float, taper: float, min_radius: float) -> np.ndarray:
    arc = _arc(points)
    return np.maximum(basal_radius * (1 + taper * arc / max(arc[-1], 1e-9)), min_radius)


def _aim(polyline: np.ndarray, azimuth: float, angle_deg: float, parent_axis: np.ndarray, config: TreeConfig) -> np.ndarray:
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
        self._tree = None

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
        if len(self.points) == 0:
            return None
        if self._tree is None:
            self._tree = cKDTree(self.points)
        dense, dense_r = self._densify(points, radii)
        arc = _arc(dense)
        # The base sits inside its parent: test only beyond the parent's surface.
        start = np.searchsorted(arc, radii[0] * 2 + self.clearance)
        reach = dense_r + self.radii.max() + self.clearance
        for i in range(start, len(dense)):
            for j in self._tree.query_ball_point(dense[i], reach[i]):
                if self.owner[j] in ignore:
                    continue
                if np.linalg.norm(dense[i] - self.points[j]) < dense_r[i] + self.radii[j] + self.clearance:
                    return float(arc[i])
        return None


def _accept(branch: _Branch, index: int, collider: _Collider, ignore: tuple[int, ...], config: TreeConfig) -> _Branch | None:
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


# --- the tree -----------------------------------------------------------------------------

def _pick_mode(rng, config: TreeConfig) -> str:
    if config.mode == "mixed":
        return "procedural" if rng.random() < config.procedural_fraction else "real2sim"
    return config.mode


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
    """
    if int(seed) < 0:
        raise DatrInputError(f"tree seed must be non-negative, got {seed}")
    rng = np.random.default_rng(int(seed))
    mode = _pick_mode(rng, config)
    spacing = config.node_spacing_cm / 100
    min_radius = config.min_radius_cm / 100
    height = rng.uniform(*config.height_range_m)
    trunk_diameter = rng.uniform(*config.trunk_diameter_range_cm) / 100

    seeds = _cached_seeds(config.seed_folder)
    if mode == "real2sim":
        source_seed = seeds[rng.integers(len(seeds))]
        trunk = _real_trunk(rng, source_seed, height)
        source = source_seed.name
    else:
        trunk = _procedural_trunk(rng, height, config)
        source = "procedural"
    trunk = resample_polyline(trunk, spacing)
    trunk_arc = _arc(trunk)
    z_measure = config.traits.trunk_diameter_height_cm / 100
    s_measure = np.interp(z_measure, trunk[:, 2], trunk_arc)
    base_radius = trunk_diameter / 2 / (1 + config.trunk_taper * s_measure / trunk_arc[-1])
    trunk_radii = np.maximum(base_radius * (1 + config.trunk_taper * trunk_arc / trunk_arc[-1]), min_radius)
    branches = [_Branch(trunk, trunk_radii, 0, -1, -1)]
    collider = _Collider(spacing / 2, config.collision_clearance_cm / 100)
    collider.add(0, trunk, trunk_radii)

    # Primary branches: heights spread over the leader (seed attachment ratios in real2sim).
    n_primary = int(rng.integers(config.primary_count_range[0], config.primary_count_range[1] + 1))
    low, top = config.lowest_branch_height_m, 0.95 * height
    if mode == "real2sim":
        ratios = np.sort(np.clip(rng.choice(source_seed.attachment_ratios, n_primary) + rng.normal(0, 0.02, n_primary), 0, 1))
        pool = [(s, b) for s in seeds for b in range(len(s.branches_m))]
        pool_ratios = np.array([s.attachment_ratios[b] for s, b in pool])
        length_scale = rng.uniform(*config.branch_length_scale_range)
    else:
        ratios = np.sort((np.arange(n_primary) + rng.uniform(0, 1, n_primary)) / n_primary)
        longest = rng.uniform(*config.procedural_branch_length_range_m)
    phase = rng.uniform(0, 360)
    dropped = 0
    min_count = config.primary_count_range[0]
    counted = 0
    k = 0
    # Refill with branches at random heights while collisions or short donors leave fewer
    # countable primaries than the range asks for (at most 2 * min_count extra tries).
    while k < len(ratios) or (counted < min_count and k < n_primary + 2 * min_count):
        ratio = ratios[k] if k < len(ratios) else rng.uniform(0, 1)
        z = low + ratio * (top - low)
        node = int(np.argmin(np.abs(trunk[:, 2] - z)))
        local_trunk_radius = trunk_radii[node]
        axis = trunk[min(node + 1, len(trunk) - 1)] - trunk[max(node - 1, 0)]
        axis /= np.linalg.norm(axis)
        accepted = None
        for attempt in range(config.max_attempts):
            azimuth = np.radians(phase + k * GOLDEN_ANGLE_DEG + rng.normal(0, 20) + attempt * 60)
            if mode == "real2sim":
                nearest = np.argsort(np.abs(pool_ratios - ratio))[:3]
                donor, b = pool[int(rng.choice(nearest))]
                shape = smooth_polyline(donor.branches_m[b] - donor.branches_m[b][0], config.real_branch_smoothing_cm / 100)
                shape = shape * length_scale * rng.uniform(0.85, 1.15)
                angle = np.clip(_initial_angle_deg(shape, config.traits.crotch_segment_cm / 100)
                                + rng.normal(0, config.branch_angle_jitter_deg), *config.branch_angle_range_deg)
                shape = _droop(_aim(shape, azimuth, angle, axis, config), rng.uniform(*config.droop_range))
                basal = donor.branch_radii_m[b][0] * rng.uniform(0.85, 1.15) * (trunk_diameter / (2 * donor.trunk_base_radius_m)) ** 0.5
            else:
                relative_height = (z - low) / max(top - low, 1e-6)
                length = max(0.15, longest * (1 - 0.75 * relative_height) * rng.uniform(0.7, 1.15))
                mean_angle = 85 - 30 * relative_height
                angle = np.clip(rng.normal(mean_angle, 12), *config.branch_angle_range_deg)
                shape = _aim(_procedural_shape(rng, length, angle, azimuth, config), azimuth, angle, axis, config)
                basal = local_trunk_radius * rng.uniform(0.3, 0.5)
            basal = float(np.clip(basal, min_radius, config.max_branch_to_trunk_ratio * local_trunk_radius))
            points = _clip_height(resample_polyline(trunk[node] + shape, spacing), config.lowest_branch_point_m)
            if len(points) < 3:
                continue
            candidate = _Branch(points, _taper(points, basal, config.branch_taper, min_radius), 1, 0, node)
            accepted = _accept(candidate, len(branches), collider, (0,), config)
            if accepted is not None:
                break
        k += 1
        if accepted is None:
            dropped += 1
            continue
        collider.add(len(branches), accepted.points, accepted.radii)
        branches.append(accepted)
        counted += _arc(accepted.points)[-1] * 100 >= config.traits.min_branch_length_cm

    # Second-order branches on the primaries, leaning outwards and upwards.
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
            length = max(0.08, rng.uniform(*config.secondary_length_fraction_range) * (parent_arc[-1] - parent_arc[node]))
            n = max(3, int(np.ceil(length / spacing)))
            s_local = np.linspace(0, length, n + 1)
            points = parent.points[node] + np.outer(s_local, direction)
            points = _clip_height(_droop(points, rng.uniform(*config.droop_range)), config.lowest_branch_point_m)
            if len(points) < 3:
                continue
            basal = float(np.clip(parent.radii[node] * rng.uniform(*config.secondary_radius_scale_range), min_radius, parent.radii[node]))
            candidate = _Branch(points, _taper(points, basal, config.branch_taper, min_radius), 2, parent_index, node)
            accepted = _accept(candidate, len(branches), collider, (parent_index,), config)
            if accepted is None:
                dropped += 1
                continue
            collider.add(len(branches), accepted.points, accepted.radii)
            branches.append(accepted)

    skeleton = _assemble(branches)
    mesh = tube_mesh(skeleton, trunk_sides=config.trunk_sides, branch_sides=config.branch_sides, twig_sides=config.twig_sides)
    traits = traits_from_skeleton(skeleton, config.traits, method="ground_truth")
    return SyntheticTree(int(seed), mode, source, skeleton, mesh, traits, config, dropped)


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
    return TreeSkeleton(np.concatenate(positions), np.concatenate(radii), np.concatenate(parents),
                        np.concatenate(branch_ids), np.concatenate(orders))

