"""Trait extraction from a tree point cloud: pre-processing, skeleton, trunk fit, traits.

:func:`extract_traits` runs the whole stage on an array in metres; :func:`extract_traits_from_file`
reads a cloud or mesh first (units declared or from the file, see :mod:`datr_tools.io.clouds`).
Traits are those of :func:`datr_tools.traits.traits_from_skeleton` on the fitted skeleton, with
two measured on the points instead: ``trunk_diameter_cm`` (RANSAC circle on the trunk slice)
and ``tree_height_m`` (highest cleaned point above the base).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton
from datr_tools.skeleton.levelsets import SkeletonConfig, skeletonize
from datr_tools.skeleton.preprocess import PreprocessConfig, preprocess_cloud
from datr_tools.skeleton.treelike import TreeLikeConfig, check_tree_like
from datr_tools.traits.branches import BranchMeasureConfig, measure_branches
from datr_tools.traits.definitions import TraitConfig, TreeTraits, traits_from_skeleton
from datr_tools.traits.hidden import HiddenBranchConfig, with_hidden_primaries
from datr_tools.traits.quality import QualityConfig, assess_quality
from datr_tools.traits.trunk import TrunkFit, TrunkFitConfig, fit_trunk_section
from datr_tools.traits.view import CameraView, strays_behind

METHOD = "geodesic level-set skeleton; trunk from a 10-50 cm diameter profile"


@dataclass(frozen=True)
class ExtractionConfig(Config):
    """Every threshold of trait extraction, one frozen dataclass per step.

    Attributes
    ----------
    preprocess : PreprocessConfig
    skeleton : SkeletonConfig
    trunk : TrunkFitConfig
    traits : TraitConfig
        The trait definitions (defaults: those of the ground truth).
    branches : BranchMeasureConfig
        Per-branch measurement on the camera's view.
    quality : QualityConfig
        When a tree gets a warning.
    tree_like : TreeLikeConfig
        The quick look that refuses a cloud holding no tree before the expensive steps.
    hidden : HiddenBranchConfig
        The primaries a cloud seen from one side, without a camera, hides behind its trunk.
    """

    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    skeleton: SkeletonConfig = field(default_factory=SkeletonConfig)
    trunk: TrunkFitConfig = field(default_factory=TrunkFitConfig)
    traits: TraitConfig = field(default_factory=TraitConfig)
    branches: BranchMeasureConfig = field(default_factory=BranchMeasureConfig)
    quality: QualityConfig = field(default_factory=QualityConfig)
    tree_like: TreeLikeConfig = field(default_factory=TreeLikeConfig)
    hidden: HiddenBranchConfig = field(default_factory=HiddenBranchConfig)


# A camera's cloud measured without its view (a reconstruction's samples, a training view's
# completion): counted as measured, as the pipeline counts it with the view.
CAMERA_CLOUD = ExtractionConfig(hidden=HiddenBranchConfig(estimate=False))


@dataclass(frozen=True)
class ExtractionResult:
    """What trait extraction found, in the tree frame (metres, z up, trunk base at the origin).

    Attributes
    ----------
    traits : TreeTraits
        Per-tree and per-branch traits (``method`` names how they were extracted).
    skeleton : TreeSkeleton
    trunk : TrunkFit
        The trunk slice and its fitted circle.
    points_m : ndarray, shape (M, 3)
        The cleaned, down-sampled cloud the skeleton was fitted to.
    transform : ndarray, shape (4, 4)
        Input frame to tree frame.
    up_source : str
        How the up axis was found.
    config : ExtractionConfig
    counts : dict
        Points left after each pre-processing step.
    debug : dict or None
        With ``debug=True``: ``point_nodes`` (skeleton node of each point of ``points_m``) and
        ``geodesic_m`` (geodesic distance from the base).
    measured_branch_count : int or None
        When some points were generated (``measured`` flags): the primaries counted on the
        measured points' own skeleton, what the camera's view alone finds (the crown prior adds
        the primaries such a view misses to this count); None otherwise.
    """

    traits: TreeTraits
    skeleton: TreeSkeleton
    trunk: TrunkFit
    points_m: np.ndarray
    transform: np.ndarray
    up_source: str
    config: ExtractionConfig
    counts: dict
    debug: dict | None = None
    measured_branch_count: int | None = None


def extract_traits(
    points_m: np.ndarray,
    *,
    config: ExtractionConfig = ExtractionConfig(),
    view: CameraView | None = None,
    measured: np.ndarray | None = None,
    debug: bool = False,
    progress: Callable[[str], None] | None = None,
) -> ExtractionResult:
    """Extract tree traits from a point cloud of one tree.

    Parameters
    ----------
    points_m : ndarray, shape (N, 3), float
        The tree's points in metres, in any frame (the up axis is found as
        ``config.preprocess.up_axis`` says). Not modified.
    config : ExtractionConfig
        Thresholds of every step.
    view : CameraView, optional
        What the camera saw of a single-view capture (mask, depth, camera), with
        ``camera_to_points`` mapping its camera frame to the frame of ``points_m``: strays
        behind the tree along the camera's rays are dropped first
        (:func:`~datr_tools.traits.view.strays_behind`) and the trunk is measured on its
        silhouette. Without one, a cloud whose trunk is seen from one side gets the whole
        tree's estimated ``branch_count`` (:mod:`datr_tools.traits.hidden`).
    measured : ndarray of bool, shape (N,), optional
        Which points a sensor measured (a reconstruction's observed points; the rest were
        generated). When some were generated, the trunk section is fitted on the measured points
        alone, with their own skeleton for its junctions, while the skeleton, the branches and
        the height use every point: a completion's surface around the trunk is a guess where the
        camera's is a measurement (see docs/traits.md).
    debug : bool
        Keep the per-point skeleton assignment and geodesic distances.
    progress : callable, optional
        Called with a short line as each step starts (what a command shows on a large cloud).

    Returns
    -------
    ExtractionResult

    Raises
    ------
    DatrInputError
        When the cloud holds no tree (:func:`~datr_tools.skeleton.treelike.check_tree_like`,
        within about a second whatever its size), or no trunk can be measured.

    Examples
    --------
    A bundled synthetic tree's mesh (its true trunk: 4.7 cm at 30 cm):

    >>> from datr_tools.io.clouds import read_cloud
    >>> from datr_tools.sample_data import sample_path
    >>> tree = read_cloud(sample_path("synth", "r2s_4_0000", "tree.ply"), units="m", mesh_points=60_000)
    >>> result = extract_traits(tree.points_m)
    >>> round(result.traits.trunk_diameter_cm, 1), result.traits.branch_count, str(result.traits.quality.status)
    (4.7, 32, 'ok')
    """
    report = progress or (lambda line: None)
    points = np.asarray(points_m, dtype=np.float64)
    measured = _measured_flags(measured, len(points))
    report(f"checking that {len(points):,} points hold a tree")
    check_tree_like(points, preprocess=config.preprocess, config=config.tree_like)
    points, measured = _without_strays(points, measured, view, report)
    report(f"cleaning and down-sampling {len(points):,} points")
    prepared, fitted = _upright_skeleton(points, config, report)
    tree_view = None if view is None else view.moved(prepared.transform)
    raw_tree = prepared.to_tree_frame(points)
    trunk_cloud = _trunk_cloud(raw_tree, fitted.skeleton, measured, config, report)
    trunk, traits = _measured_traits(prepared, fitted.skeleton, raw_tree, tree_view, config, report, trunk_cloud)
    if view is None:
        traits = with_hidden_primaries(traits, trunk, config.hidden)
    extra = {"point_nodes": fitted.point_nodes, "geodesic_m": fitted.geodesic_m} if debug else None
    measured_count = None if measured is None else int(traits_from_skeleton(trunk_cloud[1], config.traits).branch_count)
    return ExtractionResult(
        traits,
        fitted.skeleton,
        trunk,
        prepared.points_m,
        prepared.transform,
        prepared.up_source,
        config,
        prepared.counts,
        extra,
        measured_count,
    )


def _without_strays(points: np.ndarray, measured, view: CameraView | None, report):
    """``points`` (and their ``measured`` flags) without the strays behind the tree along the view's rays."""
    if view is None:
        return points, measured
    report(f"dropping strays behind the tree ({len(points):,} points)")
    kept = ~strays_behind(points, view)
    return points[kept], None if measured is None else measured[kept]


def _measured_flags(measured: np.ndarray | None, count: int) -> np.ndarray | None:
    """``measured`` as bool flags, one per point; None when every point was measured."""
    if measured is None:
        return None
    flags = np.asarray(measured, dtype=bool)
    if flags.shape != (count,):
        raise DatrInputError(f"measured must hold one flag per point ({count}), got shape {flags.shape}")
    if not flags.any():
        raise DatrInputError("measured flags no point: the trunk needs the sensor's own points")
    return None if flags.all() else flags


def _trunk_cloud(raw_tree: np.ndarray, skeleton: TreeSkeleton, measured, config: ExtractionConfig, report):
    """(points, skeleton) the trunk section is fitted on: the measured points of ``raw_tree``
    (tree frame) with a skeleton of their own, or the whole cloud and its skeleton."""
    if measured is None:
        return raw_tree, skeleton
    report(f"fitting a skeleton to the {int(measured.sum()):,} measured points, for the trunk")
    own = raw_tree[measured]
    in_tree_frame = dataclasses.replace(
        config.preprocess, up_axis="+z", keep_origin=True, refine_up_to_trunk=False, check_upright=False
    )
    prepared = preprocess_cloud(own, config=in_tree_frame)
    return own, skeletonize(prepared.points_m, config=config.skeleton).skeleton


def _measured_traits(
    prepared, skeleton, raw_tree: np.ndarray, tree_view, config: ExtractionConfig, report, trunk_cloud
):
    """The trunk section and the tree's traits: the skeleton's, with every branch measured on
    the cloud in the tree frame (``raw_tree``, before down-sampling) and the view, and the trunk
    on ``trunk_cloud`` (:func:`_trunk_cloud`)."""
    report("fitting the trunk section")
    height_m = config.traits.trunk_diameter_height_cm / 100
    trunk_points, trunk_skeleton = trunk_cloud
    trunk = fit_trunk_section(trunk_points, trunk_skeleton, height_m=height_m, view=tree_view, config=config.trunk)
    from_skeleton = traits_from_skeleton(skeleton, config.traits, method=METHOD)
    report(f"measuring {len(from_skeleton.branches)} branches")
    branches = measure_branches(
        from_skeleton.branches,
        skeleton,
        trunk_diameter_m=trunk.diameter_cm / 100,
        points_m=raw_tree,
        view=tree_view,
        traits=config.traits,
        config=config.branches,
    )
    traits = dataclasses.replace(
        from_skeleton,
        trunk_diameter_cm=trunk.diameter_cm,
        tree_height_m=float(prepared.points_m[:, 2].max()),
        branches=branches,
        quality=assess_quality(trunk, branches, tree_view, config.quality),
        trunk=trunk.to_dict(),
    )
    return trunk, traits


def _upright_skeleton(points: np.ndarray, config: ExtractionConfig, report: Callable[[str], None]):
    """The prepared cloud and its skeleton, the tree's foot down: a skeleton thicker at its top
    than at its base is refitted with the opposite up axis (or refused, when the axis was declared)."""
    prepared = preprocess_cloud(points, config=config.preprocess)
    report(f"fitting the skeleton to {len(prepared.points_m):,} points")
    fitted = skeletonize(prepared.points_m, config=config.skeleton)
    if not config.preprocess.check_upright:
        return prepared, fitted
    upside_down, evidence = _thick_at_the_top(fitted, prepared.points_m)
    if not upside_down:
        return prepared, fitted
    if config.preprocess.up_axis not in ("auto", "pca"):
        raise DatrInputError(
            f"the declared up axis {config.preprocess.up_axis} stands the tree on its head ({evidence}); "
            "declare the opposite axis, or let the up axis be found (auto)"
        )
    down = prepared.transform[:3, :3].T @ np.array([0.0, 0.0, -1.0])
    prepared = preprocess_cloud(
        points, config=config.preprocess, up=down, up_source=f"the opposite of {prepared.up_source} ({evidence})"
    )
    return prepared, skeletonize(prepared.points_m, config=config.skeleton)


def _thick_at_the_top(
    fitted,
    points: np.ndarray,
    *,
    ratio: float = 1.5,
    weak_ratio: float = 1.2,
    crotch_deg: float = 95.0,
    min_length_m: float = 0.5,
) -> tuple[bool, str]:
    """Whether the tree stands upside down, and the evidence.

    Trunks taper upwards and branches leave them upwards: the tree is upside down when its
    trunk is ``ratio`` times wider at its top than at its base, or ``weak_ratio`` times wider
    and its counted primaries leave at a median crotch angle above ``crotch_deg`` (pointing
    down). Widths are the median over each quarter of the trunk's length of its nodes' point
    widths (the 5-95 % extent across the trunk, which one view measures as well as a complete
    cloud, unlike a circle fitted to a noisy half arc)."""
    skeleton = fitted.skeleton
    nodes = skeleton.branch_nodes(TRUNK_BRANCH_ID)
    heights = skeleton.positions_m[nodes, 2] - skeleton.positions_m[nodes[0], 2]
    if len(nodes) < 8 or heights.max() < min_length_m:
        return False, ""
    widths = np.full(len(nodes), np.nan)
    order = np.argsort(fitted.point_nodes, kind="stable")
    bounds = np.searchsorted(fitted.point_nodes[order], [nodes, nodes + 1])
    for k in range(len(nodes)):
        lateral = points[order[bounds[0, k] : bounds[1, k]], :2]
        if len(lateral) >= 5:
            centred = lateral - lateral.mean(axis=0)
            across = centred @ np.linalg.svd(centred, full_matrices=False)[2][0]
            widths[k] = np.percentile(across, 95) - np.percentile(across, 5)
    quarter = heights.max() / 4
    base, top = (
        np.nanmedian(widths[part]) if np.isfinite(widths[part]).any() else np.nan
        for part in (heights <= quarter, heights >= heights.max() - quarter)
    )
    if not (np.isfinite(base) and np.isfinite(top)):
        return False, ""
    angles = [
        b.crotch_angle_deg
        for b in traits_from_skeleton(skeleton).branches
        if b.counted and np.isfinite(b.crotch_angle_deg)
    ]
    crotch = float(np.median(angles)) if angles else float("nan")
    upside_down = top > ratio * base or (top > weak_ratio * base and crotch > crotch_deg)
    return bool(upside_down), (
        f"trunk {100 * top:.1f} cm wide at its top, {100 * base:.1f} cm at its base; "
        f"median crotch angle {crotch:.0f} deg"
    )


def extract_traits_from_file(
    path: str | Path, *, units: str | None = None, config: ExtractionConfig = ExtractionConfig(), debug: bool = False
) -> ExtractionResult:
    """:func:`extract_traits` on a cloud or mesh file (see :func:`datr_tools.io.clouds.read_cloud` for units)."""
    from datr_tools.io.clouds import read_cloud

    cloud = read_cloud(path, units=units)
    try:
        return extract_traits(cloud.points_m, config=config, debug=debug)
    except DatrInputError as error:
        if error.path is not None:
            raise
        raise DatrInputError(str(error), path) from None
