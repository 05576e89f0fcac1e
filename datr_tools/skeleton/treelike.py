"""Is this a tree? A quick look at a cloud before the expensive steps.

Trait extraction takes a cloud of one tree, scale retrieval a reconstruction of one tree and a
capture with a tree in it. A cloud that is none of these (random points, a plane: a wall or
the ground alone, an empty scene) would take minutes to clean, skeletonise and measure, and end
in figures that mean nothing. :func:`check_tree_like` refuses it in about a second whatever its
size: it looks at a random sample of at most ``sample_points`` points, down-sampled to voxels of
``voxel_fraction`` of the sample's size, and asks in turn:

1. Is there something besides a plane? A RANSAC plane (open3d) that is wide both ways, fills
   its own extent (the ground, a wall; not the branches of a tree trained flat, which cross a
   plane without filling it, nor a thin trunk standing in one) and holds ``plane_fraction`` of
   the voxels is set aside: the tree is what stands on it.
2. Is it made of thin parts? Trunks and branches are linear a few voxels across: at least
   ``min_linear_fraction`` of the neighbourhoods (``neighbours`` nearest voxels) of what is left
   must be linear — their covariance's largest eigenvalue dominating, Weinmann et al. (2015)'s
   linearity the largest of the three dimensionality features; random points are scattered,
   surfaces planar.
3. (metric clouds) Is it tall enough to be a tree: at least ``min_height_m`` along the up axis?
4. (one tree) Does it stand on a trunk? Somewhere in the lowest ``base_fraction`` of its height
   it is narrow: at most ``max_trunk_width_fraction`` of the height across.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.clouds import check_cloud
from datr_tools.skeleton.preprocess import PreprocessConfig, find_up_axis


@dataclass(frozen=True)
class TreeLikeConfig(Config):
    """Options of :func:`check_tree_like` (fractions are of the sample's size unless said otherwise).

    Attributes
    ----------
    sample_points : int
        The check looks at a random sample of at most this many points.
    voxel_fraction : float
        Voxel edge of the sample's down-sampling, as a fraction of its size (the largest of its
        0.5-99.5 percentile extents).
    neighbours : int
        Voxels of each neighbourhood whose shape is judged ...
    queries : int
        ... at this many voxels at most (a random subset); ...
    max_reach_voxels : float
        ... a neighbourhood reaching farther than this many voxels is of isolated points.
    plane_distance_fraction : float
        RANSAC inlier distance of the plane, as a fraction of the sample's size.
    plane_fraction : float
        A plane holding at least this share of the voxels ...
    plane_fill : float
        ... filling at least this share of its own extent (voxels over the cells of their
        bounding rectangle in the plane) ...
    plane_min_side_fraction : float
        ... and at least this share of the sample's size wide both ways is set aside.
    min_linear_fraction : float
        Of the neighbourhoods off that plane, at least this share must be linear.
    min_height_m : float
        A metric cloud must reach at least this high along its up axis.
    base_fraction : float
        The trunk is looked for in the lowest this share of the height, ...
    slab_fraction : float
        ... in slabs this share of the height thick: the narrowest ...
    max_trunk_width_fraction : float
        ... must be at most this share of the height across (a trunk, not a bush, a hedge or a
        row; lenient, as a tree whose low branches droop round its foot is still a tree).
    seed : int
        Seed of the sample and of RANSAC.
    """

    sample_points: int = 200_000
    voxel_fraction: float = 0.01
    neighbours: int = 30
    queries: int = 4000
    max_reach_voxels: float = 20.0
    plane_distance_fraction: float = 0.01
    plane_fraction: float = 0.2
    plane_fill: float = 0.4
    plane_min_side_fraction: float = 0.2
    min_linear_fraction: float = 0.3
    min_height_m: float = 0.3
    base_fraction: float = 0.2
    slab_fraction: float = 0.02
    max_trunk_width_fraction: float = 0.25
    seed: int = 0

    def __post_init__(self):
        check_range(self, "sample_points", low=100)
        check_range(self, "voxel_fraction", low=0, high=0.1, low_open=True)
        check_range(self, "neighbours", low=5)


DEFAULT_PREPROCESS = PreprocessConfig()


def check_tree_like(
    points: np.ndarray,
    *,
    preprocess: PreprocessConfig = DEFAULT_PREPROCESS,
    metric: bool = True,
    single_tree: bool = True,
    config: TreeLikeConfig = TreeLikeConfig(),
) -> None:
    """Refuse a cloud that holds no tree (see the module docstring for the questions asked).

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        The cloud, in metres when ``metric``, else in any unit. Not modified.
    preprocess : PreprocessConfig
        Its ``up_axis`` (declared or ``auto``) gives the up axis, found by the same rule as
        pre-processing (:func:`~datr_tools.skeleton.preprocess.find_up_axis`) on the sample.
    metric : bool
        The cloud is in metres: its height is checked.
    single_tree : bool
        The cloud is one tree (trait extraction, a reconstruction): it must stand on a trunk.
        False for a capture that may hold the ground, neighbours and posts.
    config : TreeLikeConfig

    Raises
    ------
    DatrInputError
        Saying what the cloud looks like instead of a tree (or that its sample is empty,
        degenerate or not finite: :func:`~datr_tools.io.clouds.check_cloud`).
    """
    voxels, voxel_m = _voxel_sample(np.asarray(points), config)
    up, _, up_source = find_up_axis(voxels, preprocess)
    standing = _off_the_plane(voxels, voxel_m, config)
    if standing.sum() < config.neighbours + 1:
        raise DatrInputError("no tree: the points lie on a plane (a wall, or the ground alone)")
    shapes = _neighbourhood_shapes(voxels, standing, voxel_m, config)
    linear = float(np.mean(shapes == 0))
    if linear < config.min_linear_fraction:
        looks = (
            "are scattered in 3-D, as noise is"
            if np.mean(shapes == 2) > np.mean(shapes == 1)
            else "form surfaces (planes, the ground)"
        )
        raise DatrInputError(
            f"no tree: {100 * linear:.0f}% of the cloud is thin like a trunk or a branch (a tree: at least "
            f"{100 * config.min_linear_fraction:.0f}%); its points {looks}"
        )
    heights = voxels[standing] @ up
    foot, top = np.percentile(heights, [0.5, 99.5])
    if metric and top - foot < config.min_height_m:
        raise DatrInputError(
            f"no tree-like extent: {top - foot:.2f} m tall along the up axis (a tree: at least {config.min_height_m:g} m)"
        )
    if single_tree:
        try:
            _check_trunk(voxels[standing], up, heights, foot, top - foot, config)
        except DatrInputError as error:
            # a tree lying along another axis than the one found looks like no tree: say which was used
            raise DatrInputError(f"{error} [up axis: {up_source}]") from None


def _voxel_sample(points: np.ndarray, config: TreeLikeConfig) -> tuple[np.ndarray, float]:
    """A random sample of the points down-sampled to voxels (open3d), and the voxel edge."""
    import open3d as o3d

    if len(points) > config.sample_points:
        # drawn with replacement (the voxels merge repeats): fast on tens of millions of points
        points = points[np.random.default_rng(config.seed).integers(0, len(points), config.sample_points)]
    points = check_cloud(np.array(points, dtype=np.float64))  # a writeable copy for open3d
    low, high = np.percentile(points, [0.5, 99.5], axis=0)
    voxel_m = config.voxel_fraction * float(np.max(high - low))
    if not voxel_m > 0:
        raise DatrInputError("no tree: the points lie on one spot")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).voxel_down_sample(voxel_m)
    return np.asarray(cloud.points), voxel_m


def _off_the_plane(voxels: np.ndarray, voxel_m: float, config: TreeLikeConfig) -> np.ndarray:
    """Boolean (V,): the voxels off a plane that fills its extent and holds ``plane_fraction`` of them."""
    import open3d as o3d

    o3d.utility.random.seed(config.seed)
    rng = np.random.default_rng(config.seed)
    # RANSAC on at most 20k voxels (a plane needs few); its inliers are counted over all of them
    fitted = voxels if len(voxels) <= 20000 else voxels[rng.choice(len(voxels), 20000, replace=False)]
    distance = max(config.plane_distance_fraction * voxel_m / config.voxel_fraction, 1e-12)
    plane, _ = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(fitted)).segment_plane(distance, 3, 200)
    normal = np.asarray(plane[:3]) / np.linalg.norm(plane[:3])
    on_plane = np.abs(voxels @ normal + plane[3] / np.linalg.norm(plane[:3])) <= distance
    if on_plane.mean() < config.plane_fraction:
        return np.ones(len(voxels), bool)
    helper = np.eye(3)[int(np.argmin(np.abs(normal)))]
    across = np.cross(normal, helper)
    across /= np.linalg.norm(across)
    in_plane = voxels[on_plane] @ np.stack([across, np.cross(normal, across)]).T
    cells = np.unique(np.floor(in_plane / voxel_m).astype(np.int64), axis=0)
    sides = cells.max(axis=0) - cells.min(axis=0) + 1
    # a wall or the ground is wide both ways and filled; a thin trunk standing in a plane is not
    wide = sides.min() * config.voxel_fraction >= config.plane_min_side_fraction
    return ~on_plane if wide and len(cells) >= config.plane_fill * np.prod(sides) else np.ones(len(voxels), bool)


def _neighbourhood_shapes(voxels: np.ndarray, among: np.ndarray, voxel_m: float, config: TreeLikeConfig) -> np.ndarray:
    """Shape of the neighbourhoods of (at most ``queries``) voxels ``among``: 0 linear, 1 planar,
    2 scattered. A neighbourhood reaching farther than ``max_reach_voxels`` voxels is of isolated
    points, scattered whatever its shape (a few far-apart points line up by chance)."""
    kept = voxels[among]
    rng = np.random.default_rng(config.seed)
    centres = kept if len(kept) <= config.queries else kept[rng.choice(len(kept), config.queries, replace=False)]
    k = min(config.neighbours, len(kept))
    reach, index = cKDTree(kept).query(centres, k=k)
    neighbourhoods = kept[index] - kept[index].mean(axis=1, keepdims=True)
    covariance = np.einsum("nki,nkj->nij", neighbourhoods, neighbourhoods) / k
    eigen = np.maximum(np.linalg.eigvalsh(covariance)[:, ::-1], 1e-30)  # largest first
    features = np.stack([(eigen[:, 0] - eigen[:, 1]), (eigen[:, 1] - eigen[:, 2]), eigen[:, 2]], axis=1) / eigen[:, :1]
    return np.where(reach[:, -1] > config.max_reach_voxels * voxel_m, 2, np.argmax(features, axis=1))


def _check_trunk(
    voxels: np.ndarray, up: np.ndarray, heights: np.ndarray, foot: float, height: float, config: TreeLikeConfig
) -> None:
    """Refuse one tree's cloud that does not stand on a trunk.

    The narrowest of the slabs (``slab_fraction`` of the height thick, and holding at least half
    the median slab's voxels) in the lowest ``base_fraction`` of the height — low branches widen
    some of them, not all — must be at most
    ``max_trunk_width_fraction`` of the height across. A slab's width is twice the median
    distance of its points from their median, across the up axis: a branch tip drooping to the
    ground beside the trunk does not widen it. (Whether it branches out is not asked: a young
    whip, or a capture whose thin branches fell below a pixel, is still a tree.)"""
    lateral = voxels - np.outer(heights, up)
    step = config.slab_fraction * height
    slabs = [
        lateral[(heights >= low) & (heights < low + step)]
        for low in np.arange(foot, foot + config.base_fraction * height, step)
    ]
    # a slab that a few stray voxels cross says nothing of the width there
    enough = max(3.0, 0.5 * float(np.median([len(slab) for slab in slabs])))
    narrowest = min(
        (
            2 * float(np.median(np.linalg.norm(slab - np.median(slab, axis=0), axis=1)))
            for slab in slabs
            if len(slab) >= enough
        ),
        default=np.inf,
    )
    if not np.isfinite(narrowest):
        raise DatrInputError(f"no tree: no trunk near its base (its lowest {100 * config.base_fraction:.0f}% is empty)")
    if narrowest > config.max_trunk_width_fraction * height:
        raise DatrInputError(
            f"no tree: no trunk near its base (its lowest {100 * config.base_fraction:.0f}% is nowhere narrower than "
            f"{narrowest / height:.2f} of its height; a trunk: at most {config.max_trunk_width_fraction:g})"
        )
