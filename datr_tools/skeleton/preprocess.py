"""Pre-processing of a tree cloud: clean it, remove the ground, turn it z up, base at the origin.

Steps, in order (each one is a field of :class:`PreprocessConfig`):

1. voxel down-sampling (``voxel_size_mm``), so that later steps cost the same on 10k or 1M points;
2. statistical outlier removal (open3d; ``outlier_neighbours``, ``outlier_std_ratio``);
3. connectivity clean-up: clusters of the neighbour graph (``cluster_gap_cm``) that are not
   chained to the largest one across gaps of at most ``max_gap_cm`` are dropped (flying
   pixels, stray returns);
4. the up axis (``up_axis``), by this stated rule unless declared (``"+z"``, ``"-y"``...):
   the normal of a RANSAC ground plane when one is found at an end of the tree; else, when the
   principal axis lies within ``snap_to_file_axis_deg`` of the input's z axis, +z (z-up input:
   scanners, LAS files, world frames); else, when it lies that near the input's y axis and
   the cloud lies in front of the origin (a camera-frame cloud: OpenCV's y points down), -y;
   else the input axis nearest the principal axis (or the principal axis itself when none is
   that near), pointing so that the thicker end — the trunk base, not the leader's top — is
   down;
5. ground removal: points within ``ground_distance_mm`` of the plane or below it;
6. the trunk's foot (:func:`~datr_tools.geometry.trunk_axis.trunk_foot`): the lowest point of
   the main structure (clusters holding at least ``trunk.min_fraction`` of the points); points
   below it are strays and go. Unless the up axis came from a ground plane or is the input's z
   axis (gravity in scanner and world frames), it is then refined to the trunk's own axis
   (``refine_up_to_trunk``), so that a declared axis and the one found give the same tree
   frame, and heights run along the trunk;
7. translation: the foot is at z = 0 and the centre of the lowest ``base_slice_cm`` of points
   at x = y = 0 — unless the input's origin is the base already (``keep_origin``: the pipeline's
   tree frame, from the capture's own points, shared by every reconstruction method).

Trait extraction checks the result once more on the skeleton: a trunk thicker at its top than
at its base is a tree upside down (:func:`datr_tools.traits.extract.extract_traits`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.geometry.neighbours import components, gap_links, knn_graph
from datr_tools.geometry.trunk_axis import TrunkAxisConfig, trunk_axis, trunk_foot
from datr_tools.io.clouds import check_cloud

AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}
UP_AXIS_CHOICES = ("auto", "ground", "pca", *AXES)


@dataclass(frozen=True)
class PreprocessConfig(Config):
    """Options of :func:`preprocess_cloud` (see the module docstring for the order of steps).

    Attributes
    ----------
    voxel_size_mm : float
        Voxel edge of the down-sampling (0 keeps every point).
    outlier_neighbours : int
        Neighbours of the statistical outlier test (0 skips it).
    outlier_std_ratio : float
        Points farther from their neighbours than the mean + this many standard deviations are removed.
    up_axis : str
        ``"auto"``, ``"ground"``, ``"pca"`` or a declared axis of the input (``"+z"``, ``"-y"``...).
    snap_to_file_axis_deg : float
        In ``"auto"`` and ``"pca"``: use the input's nearest coordinate axis when the principal
        axis is within this angle of it (files are usually written upright; trees lean).
    end_slab_cm : float
        Length of the end slabs compared to tell the trunk base (thicker) from the top.
    ground_distance_mm : float
        RANSAC inlier distance of the ground plane.
    min_ground_fraction : float
        A plane is ground only if it holds at least this fraction of the points, ...
    max_ground_tilt_deg : float
        ... its normal is within this angle of the principal axis, and almost all other points
        lie on one side of it.
    cluster_gap_cm : float
        Points closer than this are in one cluster.
    max_gap_cm : float
        Clusters farther than this from the tree are dropped.
    base_slice_cm : float
        Height of the bottom slice whose centre becomes x = y = 0.
    refine_up_to_trunk : bool
        Turn the up axis (declared or found, not a ground plane's) to the trunk's axis.
    check_upright : bool
        Trait extraction checks on the skeleton that the trunk tapers upwards: a tree found
        upside down is turned over (found up axis) or refused (declared one).
    keep_origin : bool
        The input's origin is the trunk's base already (a tree frame made from the capture's
        own points): keep it instead of finding the foot, and drop points more than
        ``below_origin_cm`` below it (a completion's points under the ground).
    below_origin_cm : float
        See ``keep_origin``.
    trunk : TrunkAxisConfig
        The trunk's foot and axis.
    seed : int
        Seed of the RANSAC ground search.
    """

    voxel_size_mm: float = 4.0
    outlier_neighbours: int = 16
    outlier_std_ratio: float = 2.5
    up_axis: str = "auto"
    snap_to_file_axis_deg: float = 20.0
    end_slab_cm: float = 3.0
    ground_distance_mm: float = 15.0
    min_ground_fraction: float = 0.05
    max_ground_tilt_deg: float = 35.0
    cluster_gap_cm: float = 3.0
    max_gap_cm: float = 30.0
    base_slice_cm: float = 3.0
    refine_up_to_trunk: bool = True
    check_upright: bool = True
    keep_origin: bool = False
    below_origin_cm: float = 1.0
    trunk: TrunkAxisConfig = field(default_factory=TrunkAxisConfig)
    seed: int = 0

    def __post_init__(self):
        if self.up_axis not in UP_AXIS_CHOICES:
            raise DatrInputError(f"up_axis must be one of {', '.join(UP_AXIS_CHOICES)}, got {self.up_axis!r}")
        check_range(self, "voxel_size_mm", low=0)
        check_range(self, "outlier_neighbours", low=0)
        check_range(self, "outlier_std_ratio", low=0, low_open=True)


@dataclass(frozen=True)
class PreprocessResult:
    """A cleaned tree cloud in the tree frame and how it was obtained.

    Attributes
    ----------
    points_m : ndarray, shape (M, 3), float64
        Cleaned, down-sampled points in the tree frame (metres, z up, trunk base at the origin).
    transform : ndarray, shape (4, 4), float64
        Rigid transform from the input frame to the tree frame (``p_tree = R p + t``).
    up_source : str
        How the up axis was found, in words.
    ground_plane : ndarray, shape (4,), or None
        The ground plane ``a x + b y + c z + d = 0`` in the input frame, unit normal pointing up.
    counts : dict
        Points left after each step (``input``, ``voxel``, ``outliers``, ``clusters``, ``ground``,
        ``foot``: strays below the trunk's foot dropped).
    """

    points_m: np.ndarray
    transform: np.ndarray
    up_source: str
    ground_plane: np.ndarray | None
    counts: dict = field(default_factory=dict)

    def to_tree_frame(self, points_m: np.ndarray) -> np.ndarray:
        """Input-frame points (N, 3) in the tree frame."""
        return np.asarray(points_m, dtype=np.float64) @ self.transform[:3, :3].T + self.transform[:3, 3]

    @property
    def ground_height_m(self) -> float | None:
        """Height of the ground plane in the tree frame (a little below 0), None without ground."""
        if self.ground_plane is None:
            return None
        origin_in_input = -self.transform[:3, :3].T @ self.transform[:3, 3]
        return float(-self.ground_plane[3] - self.ground_plane[:3] @ origin_in_input)


def rotation_to_z(up: np.ndarray) -> np.ndarray:
    """The smallest rotation (3x3) taking the unit vector ``up`` to +z."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(up, z)
    sine, cosine = np.linalg.norm(axis), float(up @ z)
    if sine < 1e-12:
        return np.eye(3) if cosine > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / sine
    skew = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + sine * skew + (1 - cosine) * skew @ skew


def principal_axis(points: np.ndarray) -> np.ndarray:
    """Unit direction of largest spread of (N, 3) points (sign arbitrary)."""
    centred = points - points.mean(axis=0)
    return np.linalg.svd(centred, full_matrices=False)[2][0]


def _end_thickness(points: np.ndarray, axis: np.ndarray, slab_m: float) -> tuple[float, float]:
    """RMS distance across ``axis`` of the largest piece in the low and the high end slab."""
    heights = points @ axis
    thickness = []
    for mask in (heights <= heights.min() + slab_m, heights >= heights.max() - slab_m):
        end = points[mask]
        if len(end) < 3:
            thickness.append(0.0)
            continue
        labels = components(knn_graph(end, neighbours=8, max_edge_m=slab_m / 2))
        piece = end[labels == np.argmax(np.bincount(labels))]
        lateral = piece - np.outer(piece @ axis, axis)
        thickness.append(float(np.sqrt(np.mean(np.sum((lateral - lateral.mean(axis=0)) ** 2, axis=1)))))
    return thickness[0], thickness[1]


def _thick_end_down(points: np.ndarray, axis: np.ndarray, slab_m: float) -> np.ndarray:
    """Flip ``axis`` so that its low end is the thicker one: the trunk base, not the leader's top."""
    low, high = _end_thickness(points, axis, slab_m)
    return axis if low >= high else -axis


def _find_ground(points: np.ndarray, config: PreprocessConfig, axis: np.ndarray) -> np.ndarray | None:
    import open3d as o3d

    o3d.utility.random.seed(config.seed)
    # RANSAC on at most 20k points (a plane needs few); the test below uses them all
    sample = (
        points
        if len(points) <= 20000
        else points[np.random.default_rng(config.seed).choice(len(points), 20000, replace=False)]
    )
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(sample, dtype=np.float64)))
    plane, _ = cloud.segment_plane(config.ground_distance_mm / 1000, 3, 500)
    plane = np.asarray(plane, dtype=np.float64)
    plane /= np.linalg.norm(plane[:3])
    distance = points @ plane[:3] + plane[3]
    off_plane = np.abs(distance) > config.ground_distance_mm / 1000
    if np.mean(~off_plane) < config.min_ground_fraction:
        return None
    if np.degrees(np.arccos(min(1.0, abs(plane[:3] @ axis)))) > config.max_ground_tilt_deg:
        return None
    above = np.mean(distance[off_plane] > 0) if off_plane.any() else 0.5
    if 0.1 < above < 0.9:
        return None  # points on both sides: a section through the tree, not the ground
    return plane if above >= 0.9 else -plane


def find_up_axis(
    points: np.ndarray, config: PreprocessConfig = PreprocessConfig()
) -> tuple[np.ndarray, np.ndarray | None, str]:
    """The tree's up direction in the input frame by the rule of ``config.up_axis`` (module docstring).

    Returns
    -------
    up : ndarray, shape (3,)
        Unit vector.
    ground_plane : ndarray, shape (4,), or None
        The RANSAC ground plane when it gave the axis.
    source : str
        How the axis was found, in words.
    """
    if config.up_axis in AXES:
        return np.asarray(AXES[config.up_axis], dtype=np.float64), None, f"declared {config.up_axis}"
    axis = principal_axis(points)
    if config.up_axis in ("auto", "ground"):
        plane = _find_ground(points, config, axis)
        if plane is not None:
            return plane[:3], plane, "ground plane (RANSAC)"
        if config.up_axis == "ground":
            raise DatrInputError("no ground plane found (up_axis='ground'): declare the up axis or use 'auto'")
    nearest = int(np.argmax(np.abs(axis)))
    angle = float(np.degrees(np.arccos(min(1.0, abs(axis[nearest])))))
    if angle <= config.snap_to_file_axis_deg:
        if config.up_axis == "auto" and nearest == 2:
            return np.array([0.0, 0.0, 1.0]), None, f"input axis +z (principal axis {angle:.1f} deg from z; z-up input)"
        if config.up_axis == "auto" and nearest == 1 and _in_front_of_a_camera(points):
            return (
                np.array([0.0, -1.0, 0.0]),
                None,
                f"input axis -y (principal axis {angle:.1f} deg from y; a camera-frame cloud, y down)",
            )
        axis = np.eye(3)[nearest]
        axis = _thick_end_down(points, axis, config.end_slab_cm / 100)
        name = ("+" if axis[nearest] > 0 else "-") + "xyz"[nearest]
        return axis, None, f"input axis {name} (principal axis {angle:.1f} deg from it; thicker end down)"
    return _thick_end_down(points, axis, config.end_slab_cm / 100), None, "principal axis (thicker end down)"


def _in_front_of_a_camera(points: np.ndarray) -> bool:
    """True for a cloud seen by a camera at the origin looking along +z (OpenCV camera frame)."""
    z = points[:, 2]
    return bool(
        np.mean(z > 0) >= 0.99
        and np.median(z) > 0.3
        and np.percentile(np.abs(points[:, :2]) / np.maximum(z, 1e-9)[:, None], 99) < 2.0
    )


def _connected_to_largest(points: np.ndarray, config: PreprocessConfig) -> np.ndarray:
    """The largest cluster and the clusters chained to it across gaps of at most ``max_gap_cm``."""
    labels = components(knn_graph(points, neighbours=8, max_edge_m=config.cluster_gap_cm / 100))
    main = int(np.argmax(np.bincount(labels)))
    linked = [main] + [
        int(labels[j]) for _, j, _ in gap_links(points, labels, start=main, max_gap_m=config.max_gap_cm / 100)
    ]
    return check_cloud(points[np.isin(labels, linked)])


def _kept_frame(
    points: np.ndarray, up: np.ndarray, up_source: str, plane, counts: dict, config: PreprocessConfig
) -> PreprocessResult:
    """The result for an input whose origin is the trunk's base: turned up, not moved."""
    rotation = rotation_to_z(up)
    rotated = points @ rotation.T
    rotated = check_cloud(rotated[rotated[:, 2] >= -config.below_origin_cm / 100])
    counts["foot"] = len(rotated)
    transform = np.eye(4)
    transform[:3, :3] = rotation
    rotated.setflags(write=False)
    return PreprocessResult(rotated, transform, f"{up_source}; base at the input's origin", plane, counts)


def _cleaned(points_m: np.ndarray, config: PreprocessConfig, counts: dict[str, int]) -> np.ndarray:
    """The cloud voxel down-sampled and without statistical outliers (``counts`` gets each step's size)."""
    import open3d as o3d

    points = check_cloud(points_m)
    counts["input"] = len(points)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(points, dtype=np.float64)))
    if config.voxel_size_mm > 0:
        cloud = cloud.voxel_down_sample(config.voxel_size_mm / 1000)
    counts["voxel"] = len(cloud.points)
    if config.outlier_neighbours > 0 and len(cloud.points) > config.outlier_neighbours:
        cloud, _ = cloud.remove_statistical_outlier(config.outlier_neighbours, config.outlier_std_ratio)
    points = np.asarray(cloud.points).copy()
    counts["outliers"] = len(points)
    check_cloud(points)
    return points


def _up_along_the_trunk(points: np.ndarray, up: np.ndarray, up_source: str, plane, config: PreprocessConfig):
    """The up direction turned onto the trunk's axis where that is asked and allowed, with the
    points above the trunk's foot: (up, above, up_source)."""
    foot, above = trunk_foot(points, up, config.trunk)
    # a file's z axis is taken as gravity (scanners, LAS, world frames); other axes only say
    # which way the tree stands and are turned onto the trunk
    if not (config.refine_up_to_trunk and plane is None and abs(up[2]) < 1 - 1e-9):
        return up, above, up_source
    first = up
    # twice: slabs across a first guess far from the trunk's axis cut it obliquely
    for _ in range(2):
        axis = trunk_axis(points[above], up, foot, config.trunk)
        if axis is None:
            break
        up = axis
        foot, above = trunk_foot(points, up, config.trunk)
    turn = float(np.degrees(np.arccos(np.clip(up @ first, -1, 1))))
    if turn > config.trunk.max_refine_deg:  # wandered off (from a crown, not a trunk): keep the first guess
        up, turn = first, 0.0
        foot, above = trunk_foot(points, up, config.trunk)
    if turn > 0:
        up_source = f"{up_source}; refined to the trunk axis ({turn:.1f} deg)"
    return up, above, up_source


def preprocess_cloud(
    points_m: np.ndarray,
    *,
    config: PreprocessConfig = PreprocessConfig(),
    up: np.ndarray | None = None,
    up_source: str = "given",
) -> PreprocessResult:
    """Clean a tree cloud and move it to the tree frame (metres, z up, trunk base at the origin).

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        The tree's points in metres, in any frame (camera, world, scanner). Not modified.
    config : PreprocessConfig
        See the module docstring.
    up : ndarray, shape (3,), optional
        An up direction in the input frame to use instead of ``config.up_axis`` (refined to the
        trunk's axis like a declared one); ``up_source`` says where it came from.

    Returns
    -------
    PreprocessResult
        The cleaned points in the tree frame, the transform used and how the up axis was found.
    """
    counts: dict[str, int] = {}
    points = _cleaned(points_m, config, counts)
    points = _connected_to_largest(points, config)
    counts["clusters"] = len(points)
    if up is None:
        up, plane, up_source = find_up_axis(points, config)
    else:
        up, plane = np.asarray(up, dtype=np.float64) / np.linalg.norm(up), None
    if plane is not None:
        points = points[points @ plane[:3] + plane[3] > config.ground_distance_mm / 1000]
        check_cloud(points)
        points = _connected_to_largest(points, config)
    counts["ground"] = len(points)
    if config.keep_origin:
        # the input's frame already stands on the trunk's foot: points below it are not the tree
        return _kept_frame(points, up, up_source, plane, counts, config)
    up, above, up_source = _up_along_the_trunk(points, up, up_source, plane, config)
    points = check_cloud(points[above])
    counts["foot"] = len(points)
    rotation = rotation_to_z(up)
    rotated = points @ rotation.T

    base_z = float(rotated[:, 2].min())
    base_slice = rotated[rotated[:, 2] <= base_z + config.base_slice_cm / 100]
    origin = np.array([*base_slice[:, :2].mean(axis=0), base_z])
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = -origin
    tree_points = rotated - origin
    tree_points.setflags(write=False)
    return PreprocessResult(tree_points, transform, up_source, plane, counts)
