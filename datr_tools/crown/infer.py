"""The crown stage of the pipeline: K crowns for what the frame cut off, the whole tree's traits
with their uncertainty, and the surface of one crown to join with the observation.

:func:`infer_crown` reads what the frame saw from a trait extraction (its skeleton, trunk
diameter, the camera's view: :func:`~datr_tools.crown.tokens.seen_tree`), takes K crowns from the
prior — the shipped nearest-neighbour library (:class:`~datr_tools.crown.nearest.CrownLibrary`),
or a diffusion model (:func:`~datr_tools.crown.model.sample_crowns`) — draws each onto the
seen skeleton (:func:`~datr_tools.crown.build.join_crown`) and measures the inferred branches
with the trait definitions (:func:`~datr_tools.traits.definitions.branch_traits`): the whole
tree's height (the highest point, seen or inferred) and primary count (the seen ones and the
inferred ones counted by the same rule) per sample, their mean and spread. The samples' medoid
(:func:`crown_medoid`, or the sample nearest the median height and count: ``CrownConfig.choice``)
is the one whose surface (:func:`~datr_tools.crown.build.inferred_surface`) and branches are
kept. :func:`whole_tree_traits` writes the result into the tree's traits.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.crown.build import MAX_LEADER_TILT_RAD, BuildConfig, JoinedTree, inferred_surface, join_crown
from datr_tools.crown.frame import FrameCut
from datr_tools.crown.tokens import LEADER_FIELDS, leader_below_turn, leader_profile, seen_tree, tilt_rad
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import transform_points
from datr_tools.traits.definitions import TraitConfig, TreeTraits, WholeTree, branch_traits
from datr_tools.traits.view import CameraView

TRUNCATED_PREFIX = "height_truncated:"
PRIORS = ("nearest", "diffusion")
CHOICES = ("medoid", "median")  # which sample is kept: see CrownConfig.choice


@dataclass(frozen=True)
class CrownConfig(Config):
    """Options of the crown stage (``--crown.*``).

    Attributes
    ----------
    prior : {"nearest", "diffusion"}
        ``nearest``: the crowns of the K training pairs that saw most alike (``library.npz``);
        ``diffusion``: K crowns sampled by a diffusion model (``model.pt``, trained by
        ``datr crown-train --training.steps N``; shipped, but it measured worse: the model card).
    checkpoint : str
        Crown prior folder (``config.json`` and ``library.npz`` or ``model.pt``); empty: the
        shipped ``datr_tools/data/crown``.
    samples : int
        K crowns per tree. On the tuning set (seed 4242, raw frames) 16, 32 and 48 gave a
        whole-tree Chamfer distance of 0.0763, 0.0744 and 0.0740 m (zed-single) and 0.0826,
        0.0800 and 0.0786 m (mm-recon), the same 2-sd coverage, and at most 1.2, 1.4 and
        2.2 s per tree: 32 takes most of the gain for a quarter of the added time.
    seed : int
        Seed of the sampling (the diffusion's noise, the crown surface's points).
    spread_scale : float
        Factor on the samples' standard deviation. With 1.2, the shipped library (rebuilt
        2026-12-24) and ``seen_count_variance_per_branch`` 0.25, on the 15 cut trees of the
        tuning set ``datr synth --trees 16 --seed 4242 --frames 1``, the truth lay within 2 sd
        of the estimate for the height on all of them and for the count on 93 % (zed-single)
        and 100 % (mm-recon) (the model card).
    seen_height_sd_m : float
        One standard deviation of the measured height of a tree the frame holds whole.
    seen_count_variance_per_branch : float
        Variance of the seen primary count per branch seen. On the 15 cut trees of the tuning
        set (seed 4242, raw frames) the seen count's error had an sd of 2.2 (zed-single) and 1.9
        (mm-recon) for 16.5 true seen primaries on average: 0.28 and 0.21 per branch
        (``benchmarks/calibrate_crown_count.py`` gives the coverage for other values).
    leader_ratio_range : (float, float)
        The leader's diameter at the frame's edge over the trunk diameter that a tapering leader
        can have. Outside it the seen leader is not what the prior needs (the skeleton followed
        a side branch to the edge, or the leader reads wider than the trunk): the prior is asked
        with leaders across the range instead (:func:`plausible_leaders`), so that the spread
        of the whole-tree estimate covers what the frame cannot tell, and the estimate is
        flagged ``crown_uncertain``. On 52 cut trees of six unseen seeds the ratio
        ran 0.63–0.86, except on one tree whose leader was lost (0.22; its height read 1.1 m
        short at 4 sd).
    leader_tilt_max_deg : float
        The most the seen leader's direction at the frame's edge may tilt from the vertical
        before the crown is flagged ``crown_uncertain``: beyond it the skeleton has most likely
        followed a side branch to the edge (see ``reanchor_tilted_leader``). On the 15 cut trees of the tuning set the leader tilted 0.4-14 deg from the
        exact one; on seed 132000 one tree's read 86 deg (its crown's Chamfer distance above the
        frame 0.80 m, against 0.13-0.24 m for the others).
    reanchor_tilted_leader : bool
        With a leader tilted beyond ``leader_tilt_max_deg``, draw the crown from where it last
        ran upright (:func:`leader_as_asked`), not from the side branch's end. On the ten
        flagged trees (of either method) of val2, seeds 132000 and 133000 and the real
        skeletons, the whole-tree Chamfer distance went from 0.053-0.185 m to 0.053-0.095 m.
    build : BuildConfig
        How inferred branches are drawn.
    choice : {"medoid", "median"}
        Which sample's crown becomes the inferred points and the branches sheet's inferred
        rows: ``medoid`` (:func:`crown_medoid`), the sample nearest all the others; ``median``,
        the sample nearest the median height and count. The estimates and their sd are the
        samples' either way. On the 15 cut trees of the tuning set (seed 4242, raw frames) the
        medoid lowered the whole-tree Chamfer distance from 0.084 to 0.081 m (zed-single) and
        from 0.092 to 0.082 m (mm-recon).
    """

    prior: str = "nearest"
    checkpoint: str = ""
    samples: int = 32
    seed: int = 0
    spread_scale: float = 1.2
    seen_height_sd_m: float = 0.03
    seen_count_variance_per_branch: float = 0.25
    leader_ratio_range: tuple[float, float] = (0.4, 1.0)
    leader_tilt_max_deg: float = 45.0
    reanchor_tilted_leader: bool = True
    build: BuildConfig = field(default_factory=BuildConfig)
    choice: str = "medoid"

    def __post_init__(self):
        if self.choice not in CHOICES:
            raise DatrInputError(f"crown choice must be one of {', '.join(CHOICES)}, got {self.choice!r}")
        if self.prior not in PRIORS:
            raise DatrInputError(f"crown prior must be one of {', '.join(PRIORS)}, got {self.prior!r}")
        check_range(self, "samples", low=2)
        check_range(self, "spread_scale", low=0, low_open=True)
        check_range(self, "seen_height_sd_m", low=0)
        check_range(self, "seen_count_variance_per_branch", low=0)
        check_range(self, "leader_tilt_max_deg", low=0, high=180)
        low, high = self.leader_ratio_range
        if not 0 <= low < high:
            raise DatrInputError(
                f"leader_ratio_range must be (low, high) with 0 <= low < high, got {self.leader_ratio_range}"
            )


@dataclass(frozen=True)
class CrownSample:
    """One inferred crown joined with the seen skeleton, and the whole tree's height and count
    (the seen primaries, those the view missed below the exit, and the inferred ones counted)."""

    joined: JoinedTree
    tree_height_m: float
    branch_count: int
    missed_primaries: int


@dataclass(frozen=True)
class CrownResult:
    """The crown stage's output for one tree.

    Attributes
    ----------
    samples : tuple of CrownSample
        The K crowns (skeletons in the extraction's tree frame).
    chosen : int
        The sample kept (``CrownConfig.choice``: the medoid, or nearest the median height and count).
    points_m : ndarray, shape (M, 3)
        Its surface outside the frame, in the frame of the points given to the extraction.
    whole : WholeTree
        Seen values and the spread of the whole-tree estimates.
    tree_height_m : float
        Mean height over the samples.
    branch_count : int
        Mean primary count over the samples, rounded.
    seconds : float
    """

    samples: tuple[CrownSample, ...]
    chosen: int
    points_m: np.ndarray
    whole: WholeTree
    tree_height_m: float
    branch_count: int
    seconds: float
    warnings: tuple[str, ...] = ()


UNCERTAIN = "crown_uncertain"


def leader_warnings(seen, config: CrownConfig) -> tuple[str, ...]:
    """``crown_uncertain: ...`` when the seen leader's diameter at the frame's edge, over the
    trunk diameter, lies outside ``config.leader_ratio_range`` (see :class:`CrownConfig`)."""
    ratio = seen.exit_diameter_m / max(seen.trunk_diameter_m, 1e-6)
    low, high = config.leader_ratio_range
    if low <= ratio <= high:
        return ()
    return (
        f"{UNCERTAIN}: the leader at the frame's edge reads {100 * seen.exit_diameter_m:.1f} cm for a "
        f"{100 * seen.trunk_diameter_m:.1f} cm trunk (ratio {ratio:.2f}, a tapering leader {low:g}-{high:g}): "
        "the crowns are drawn for every leader in that range, and the whole-tree height and count may be far off",
    )


def tilt_warnings(seen, config: CrownConfig) -> tuple[str, ...]:
    """``crown_uncertain: ...`` when the seen leader at the frame's edge tilts more than
    ``config.leader_tilt_max_deg`` from the vertical (see :class:`CrownConfig`)."""
    tilt_deg = float(np.degrees(tilt_rad(seen.direction)))
    if tilt_deg <= config.leader_tilt_max_deg:
        return ()
    where = (
        "the crown is drawn from where the leader last ran upright"
        if config.reanchor_tilted_leader
        else "the inferred crown may stand where that branch leaves the frame"
    )
    return (
        f"{UNCERTAIN}: the leader at the frame's edge points {tilt_deg:.0f} deg from the vertical "
        f"(more than {config.leader_tilt_max_deg:g}): the skeleton may have followed a side branch to the edge; {where}",
    )


def leader_as_asked(extraction, view: CameraView, config: CrownConfig):
    """The seen tree the prior is asked with, its cut, the skeleton the crown is drawn on, and the
    warnings about its leader.

    A leader that tilts more than ``config.leader_tilt_max_deg`` at the frame's edge is, with
    ``config.reanchor_tilted_leader``, ended where it last ran within ``MAX_LEADER_TILT_RAD`` of
    the vertical (:func:`~datr_tools.crown.tokens.leader_below_turn`), and the seen tree is read
    again from there; the tilt is flagged either way.

    Returns
    -------
    seen : SeenTree
    cut : FrameCut
    skeleton : TreeSkeleton
        The extraction's skeleton, or the re-anchored one (same nodes, the turned part relabelled).
    warnings : tuple of str
    """
    seen, cut = seen_features(extraction, view)
    tilted = tilt_warnings(seen, config)
    skeleton = extraction.skeleton
    if tilted and config.reanchor_tilted_leader:
        straightened = leader_below_turn(skeleton, max_tilt_rad=float(MAX_LEADER_TILT_RAD))
        if straightened is not None:
            skeleton = straightened
            seen, cut = seen_features(dataclasses.replace(extraction, skeleton=skeleton), view)
    return seen, cut, skeleton, leader_warnings(seen, config) + tilted


@lru_cache(maxsize=2)
def _prior(folder: str, prior: str):
    if prior == "nearest":
        from datr_tools.crown.nearest import CrownLibrary

        return CrownLibrary.load(folder)
    from datr_tools.crown.model import load_crown_model

    return load_crown_model(folder)


def prior_crowns(seen, config: CrownConfig, *, samples: int | None = None) -> list:
    """``samples`` (default ``config.samples``) crowns (:class:`~datr_tools.crown.tokens.CrownTokens`)
    for a seen tree from the configured prior."""
    folder = str(Path(config.checkpoint) if config.checkpoint else shipped_crown_model())
    prior = _prior(folder, config.prior)
    samples = config.samples if samples is None else samples
    if config.prior == "nearest":
        return prior.nearest(seen, samples=samples)
    from datr_tools.crown.model import sample_crowns  # torch: only for the diffusion prior

    return sample_crowns(prior, seen, samples=samples, seed=config.seed)


# Leaders tried across ``leader_ratio_range`` when the seen one reads outside it.
PLAUSIBLE_LEADERS = 4


def plausible_leaders(seen, config: CrownConfig, traits: TraitConfig = TraitConfig()) -> list:
    """The seen tree as the prior should read it: as measured when its leader at the frame's edge
    reads within ``config.leader_ratio_range`` of the trunk; otherwise ``PLAUSIBLE_LEADERS``
    copies whose leader spans that range (its diameter at the exit, and the taper from the trunk
    to it), since the measured one belongs to a side branch or is no leader's. The crowns of all
    copies together then spread over what the frame cannot tell, instead of a narrow spread
    around the answer for a tree that ends at the edge (:class:`~datr_tools.crown.tokens.SeenTree`
    objects, new; ``seen`` is left as it is)."""
    if not leader_warnings(seen, config):
        return [seen]
    rise = max(float(seen.exit_m[2]) - traits.trunk_diameter_height_cm / 100, 0.1)
    return [  # the taper is the diameter line's slope over the trunk diameter: (ratio - 1) / rise
        dataclasses.replace(seen, exit_diameter_m=ratio * seen.trunk_diameter_m, taper_per_m=(ratio - 1) / rise)
        for ratio in np.linspace(*config.leader_ratio_range, PLAUSIBLE_LEADERS)
    ]


def shipped_crown_model() -> Path:
    """The crown model folder shipped in ``datr_tools/data/crown``."""
    from datr_tools.data import packaged_path

    return packaged_path("crown")


def seen_sd(tree_height_m: float, branch_count: int, config: CrownConfig) -> tuple[float, float]:
    """The measurement's own standard deviations of the seen height (m) and primary count."""
    return config.seen_height_sd_m, float(
        np.sqrt(config.seen_count_variance_per_branch * max(float(branch_count), 1.0))
    )


# Uncounted primaries measured at least this long may be counted ones read short: on the tuning
# set, zed-single's measured 5-10 cm were counted primaries 7 times in 10, those under 5 cm 1 in 1.
SHORT_PRIMARY_MIN_CM = 5.0


@dataclass(frozen=True)
class CountReading:
    """How a method's trait extraction reads the primaries the frame holds, against the true
    skeletons (``benchmarks/measure_seen_count.py``): what turns the count measured on a tree the
    frame holds whole into an estimate of its true count (:func:`seen_count`).

    Attributes
    ----------
    missed_share : float
        True counted primaries not found, less the found ones that are no true primary, per
        counted primary found.
    short_share : float
        Share of the found primaries too short to count (``SHORT_PRIMARY_MIN_CM`` up to the
        counting length) that are counted primaries of the true tree.
    """

    missed_share: float = 0.0
    short_share: float = 0.0


# Measured with benchmarks/measure_seen_count.py on the tuning set (datr synth --trees 16
# --seed 4242 --frames 1, raw frames; 257 true counted primaries in the frames), 2026-12-24.
# Methods not listed are read as measured (no correction).
COUNT_READINGS = {
    "zed-single": CountReading(missed_share=0.115, short_share=0.68),
    "mm-recon": CountReading(missed_share=0.046, short_share=0.22),
}


def seen_count(traits: TreeTraits, config: CrownConfig, reading: CountReading) -> tuple[float, float]:
    """The primary count of a tree the frame holds whole, and its standard deviation.

    The counted primaries, plus ``reading.missed_share`` of them for those the view missed, plus
    ``reading.short_share`` of the primaries measured too short to count (at least
    ``SHORT_PRIMARY_MIN_CM``). The variance adds, to the measurement's own
    (``config.seen_count_variance_per_branch`` per primary), the missed ones' (as a Poisson
    count) and the short ones' (each counted or not, as a Bernoulli trial).
    """
    counted = int(traits.branch_count)
    short = sum(
        1
        for b in traits.branches
        if b.order == 1 and not b.counted and not b.inferred and b.length_cm >= SHORT_PRIMARY_MIN_CM
    )
    estimate = counted * (1 + reading.missed_share) + reading.short_share * short
    variance = (
        config.seen_count_variance_per_branch * max(counted, 1)
        + reading.missed_share * counted
        + reading.short_share * (1 - reading.short_share) * short
    )
    return float(estimate), float(np.sqrt(variance))


def _chosen(heights: np.ndarray, counts: np.ndarray) -> int:
    """The sample nearest the median height and count, each in units of its spread."""
    spread = lambda v: max(float(np.std(v)), 1e-6)
    distance = ((heights - np.median(heights)) / spread(heights)) ** 2 + (
        (counts - np.median(counts)) / spread(counts)
    ) ** 2
    return int(np.argmin(distance))


def _surface_weights(skeleton) -> np.ndarray:
    """Each node's share of the tube surface: its radius times the length to its parent (m^2 / 2 pi)."""
    parents = np.where(skeleton.parents < 0, np.arange(skeleton.n_nodes), skeleton.parents)
    lengths = np.linalg.norm(skeleton.positions_m - skeleton.positions_m[parents], axis=1)
    return skeleton.radii_m * lengths


def crown_medoid(joined: list[JoinedTree]) -> int:
    """The sample whose tree lies nearest all the others: the least summed Chamfer distance
    (surface-weighted, on the skeletons' nodes) to every other sample.

    Under a Chamfer score, the sample that minimises the expected distance to the unknown truth,
    if the truth is drawn like the samples, is this medoid; the median height and count say
    nothing of where the branches go.
    """
    from scipy.spatial import cKDTree

    trees = [cKDTree(j.skeleton.positions_m) for j in joined]
    weights = [_surface_weights(j.skeleton) for j in joined]
    one_sided = np.zeros((len(joined), len(joined)))  # [i, j]: i's inferred nodes to j's tree
    for i, tree_i in enumerate(joined):
        nodes = tree_i.skeleton.positions_m[tree_i.inferred]
        w = weights[i][tree_i.inferred] / max(weights[i].sum(), 1e-12)
        for j in range(len(joined)):
            if i != j and len(nodes):
                one_sided[i, j] = float(w @ trees[j].query(nodes)[0])
    return int(np.argmin((one_sided + one_sided.T).sum(axis=1)))


def seen_features(extraction, view: CameraView):
    """What the prior is asked with: the seen tree's features (:class:`~datr_tools.crown.tokens.SeenTree`)
    and the frame's cut (:class:`~datr_tools.crown.frame.FrameCut`), both in the extraction's
    tree frame (metres), from a trait extraction and the capture view it was measured with."""
    tree_view = view.moved(extraction.transform)
    cut = FrameCut.from_camera_to_tree(tree_view.camera, tree_view.camera_to_points)
    profile = leader_profile(extraction.skeleton, tree_view)
    trunk_m = extraction.traits.trunk_diameter_cm / 100
    return seen_tree(extraction.skeleton, cut, trunk_diameter_m=trunk_m, profile=profile), cut


def infer_crown(
    extraction,
    view: CameraView,
    *,
    points_per_m2: float,
    config: CrownConfig = CrownConfig(),
    traits: TraitConfig = TraitConfig(),
) -> CrownResult:
    """Infer the crown the frame cut off a tree from what its trait extraction found.

    Parameters
    ----------
    extraction : datr_tools.traits.extract.ExtractionResult
        The traits measured on the reconstruction (skeleton, trunk diameter, height, count).
    view : CameraView
        The capture view, in the frame of the points given to the extraction.
    points_per_m2 : float
        Surface density of the inferred points (the reconstruction's points over the seen
        skeleton's surface, so that the crown is sampled as densely as the rest of the tree).
    config : CrownConfig
    traits : TraitConfig
        The trait definitions the whole tree is measured with.

    Returns
    -------
    CrownResult
    """
    start = time.perf_counter()
    seen, cut, skeleton, warnings = leader_as_asked(extraction, view, config)
    measured = extraction.traits
    # "missed_primaries" is what a camera's view misses below the cut: it adds to the camera's
    # own count, not to a completion's, which found some of them already
    base_count = measured.branch_count if extraction.measured_branch_count is None else extraction.measured_branch_count
    samples = []
    leaders = plausible_leaders(seen, config, traits)
    share = max(2, config.samples // len(leaders))
    for leader, tokens in ((one, t) for one in leaders for t in prior_crowns(one, config, samples=share)):
        joined = join_crown(skeleton, leader, tokens, cut, config.build)
        inferred = sum(branch_traits(joined.skeleton, b, traits).counted for b in joined.inferred_branch_ids)
        missed = max(0, int(round(float(tokens.leader[LEADER_FIELDS.index("missed_primaries")]))))
        top = joined.skeleton.positions_m[joined.inferred, 2] + joined.skeleton.radii_m[joined.inferred]
        height = max(measured.tree_height_m, float(top.max()) if len(top) else 0.0)
        samples.append(CrownSample(joined, height, int(base_count) + missed + int(inferred), missed))
    heights = np.array([s.tree_height_m for s in samples])
    counts = np.array([s.branch_count for s in samples], dtype=float)
    chosen = crown_medoid([s.joined for s in samples]) if config.choice == "medoid" else _chosen(heights, counts)
    points = inferred_surface(samples[chosen].joined, cut, points_per_m2=points_per_m2, seed=config.seed)
    height_sd, count_sd = seen_sd(measured.tree_height_m, measured.branch_count, config)
    whole = WholeTree(
        tree_height_seen_m=float(measured.tree_height_m),
        branch_count_seen=int(measured.branch_count),
        tree_height_sd_m=float(np.hypot(config.spread_scale * heights.std(), height_sd)),
        branch_count_sd=float(np.hypot(config.spread_scale * counts.std(), count_sd)),
        crown_inferred=True,
        samples=len(samples),
    )
    return CrownResult(
        samples=tuple(samples),
        chosen=chosen,
        points_m=transform_points(np.linalg.inv(extraction.transform), points),
        whole=whole,
        tree_height_m=float(heights.mean()),
        branch_count=int(round(float(counts.mean()))),
        seconds=time.perf_counter() - start,
        warnings=warnings,
    )


def _whole_in_frame(traits: TreeTraits, config: CrownConfig, reading: CountReading) -> TreeTraits:
    """A tree the frame holds whole: its measured height with the measurement's spread, and its
    count as :func:`seen_count` reads it (a status warning says what was added to the count)."""
    seen = int(traits.branch_count)
    height_sd = seen_sd(traits.tree_height_m, seen, config)[0]
    count, count_sd = seen_count(traits, config, reading)
    whole = WholeTree(traits.tree_height_m, seen, height_sd, count_sd, crown_inferred=False)
    estimate, quality = int(round(count)), traits.quality
    if estimate != seen and quality is not None:
        warning = (
            f"branch_count estimated: {estimate - seen:+d} primaries on the {seen} measured (branch_count_seen), "
            f"for those this method's extraction was measured to miss or read too short, +- {count_sd:.1f}"
        )
        quality = dataclasses.replace(quality, warnings=(*quality.warnings, warning))
    return dataclasses.replace(traits, branch_count=estimate, whole=whole, quality=quality)


def whole_tree_traits(
    traits: TreeTraits,
    crown: CrownResult | None,
    config: CrownConfig = CrownConfig(),
    *,
    reading: CountReading = CountReading(),
) -> TreeTraits:
    """The tree's traits with the whole tree's height and count.

    With a crown: its estimates, its chosen sample's branches added (``inferred``), and the
    quality's truncation warning saying which traits are inferred. Without one (the frame holds
    the whole tree): the measured height with the measurement's own spread, and the count as
    :func:`seen_count` reads it with the method's ``reading`` (:data:`COUNT_READINGS`); the
    measured count stays ``branch_count_seen``, and where the two differ the status says by how
    many.
    """
    if crown is None:
        if traits.quality is not None and traits.quality.height_truncated:
            return traits  # cut, and no crown: the measured lower bounds, with no spread to give
        return _whole_in_frame(traits, config, reading)
    joined = crown.samples[crown.chosen].joined
    inferred = tuple(
        dataclasses.replace(
            branch_traits(joined.skeleton, b, traits.config), inferred=True, basal_diameter_source="inferred"
        )
        for b in joined.inferred_branch_ids
    )
    quality = traits.quality
    if quality is not None:
        note = (
            f"{TRUNCATED_PREFIX} the tree reaches the frame's top edge; tree_height_m and branch_count are inferred "
            f"for the whole tree (crown prior, {crown.whole.samples} samples; tree_height_seen_m and branch_count_seen "
            "are the measured lower bounds)"
        )
        warnings = tuple(note if w.startswith(TRUNCATED_PREFIX) else w for w in quality.warnings)
        quality = dataclasses.replace(quality, warnings=warnings)
    return dataclasses.replace(
        traits,
        tree_height_m=crown.tree_height_m,
        branch_count=crown.branch_count,
        branches=traits.branches + inferred,
        quality=quality,
        whole=crown.whole,
    )
