"""``zed-planar``: the robot's trajectory frames fused with their camera poses (the paper's
ZED-Planar baseline, R2S-NeRF's 15-30 views along the row).

Each frame is masked (distance, sky and ground stages of :func:`datr_tools.mask.pipeline.mask_capture`;
the image-space neighbour pick and its clean-up assume the target tree in the centre of the
frame, which a frame along the trajectory does not have), unprojected, and brought into the
capture view's camera frame through the poses (``inv(pose_capture) @ pose_k``). Its points are
then judged against the capture view (:func:`classify_against_view`):

- points that project into the capture view's mask and lie on the surface it saw (within
  ``same_surface_m`` of its depth there) re-observe that surface: their depths are averaged
  into the capture view's depth per pixel, which averages the frames' independent stereo noise
  (the depth-map fusion of KinectFusion-style integration, in the capture view's image);
- points behind that surface (flanks and backs of branches, parts hidden behind others) are
  new: they are kept where several frames agree (:func:`supported_voxel_means`), as voxel means;
- points in front of it, outside its mask, or far from its cloud are not the target tree;
- points the capture view cannot judge — outside its image (flanks beside it, which frames
  farther along the row see), or on pixels where it has neither tree nor depth (thin
  branches whose stereo match failed there and that the masking dropped with the sky). Those
  within ``max_crown_radius_m`` of the trunk axis, above the ground, are kept as voxel means
  where several frames agree, and only where they connect to the tree
  (:func:`connected_to_tree`: chains of points at most ``max_link_m`` apart reaching the
  capture view's tree cloud) — the tree grows from what the view saw; a neighbour's
  branches, not connected, stay out.

The result is the averaged capture view plus the new points.
Why depth fusion rather than a TSDF volume: open3d 0.20's ``ScalableTSDFVolume`` and
``VoxelBlockGrid`` returned no surface here even for a flat wall integrated five times, and a
dense volume at the 5 mm a 1-3 cm branch needs does not fit a 3 m tree in memory.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import transform_points
from datr_tools.recon.base import CrownOption, Reconstruction, register_method

SAME_SURFACE, BEHIND, REJECTED, UNJUDGED = 0, 1, 2, 3


@dataclass(frozen=True)
class ZedPlanarConfig(CrownOption):
    """Parameters of ``zed-planar`` (and ``infer_crown``, :class:`~datr_tools.recon.base.CrownOption`).

    Attributes
    ----------
    max_frames : int
        At most this many trajectory frames are fused (evenly spaced along the trajectory).
    same_surface_m : float
        A trajectory point within this depth of the capture view's surface on its pixel is a
        re-observation of that surface (about 3 sigma of the stereo noise at 2 m).
    free_space_margin_m : float
        A point this much nearer the capture camera than the nearest surface the capture view
        saw around its pixel lies in space the capture view saw empty: rejected.
    mask_dilation_px : int
        Radius of the neighbourhood whose nearest seen surface bounds that test (stereo edges wander).
    max_distance_from_view_m : float
        Points farther than this from the capture view's masked cloud are rejected (whatever
        stands behind the tree, such as the next row, projects into the mask too).
    new_surface_voxel_mm : float
        Voxel of the new points (those behind the capture view's surface).
    new_surface_min_frames : int
        A voxel of new points is kept when at least this many frames put a point in it.
    max_crown_radius_m : float
        Points the capture view cannot judge farther than this from the trunk axis
        (horizontally, tree frame) are rejected: the next tree of the row stands 0.6-1.2 m away.
    max_link_m : float
        Points the capture view cannot judge are kept where a chain of points at most this far
        apart links them to the capture view's tree cloud (0 keeps none of them).
    outlier_neighbours : int
        Neighbours of an optional statistical outlier removal of the result (0, the default,
        skips it: the new points already passed the several-frames test and the capture view's
        own points are those ``zed-single`` keeps; on tuning trees the removal cost more
        coverage, sparse twigs at the top of the frame, than it saved in noise).
    outlier_std_ratio : float
        Points farther from their neighbours than the mean + this many standard deviations go.
    """

    max_frames: int = 30
    same_surface_m: float = 0.03
    free_space_margin_m: float = 0.05
    mask_dilation_px: int = 2
    max_distance_from_view_m: float = 0.10
    new_surface_voxel_mm: float = 10.0
    new_surface_min_frames: int = 3
    max_crown_radius_m: float = 0.6
    max_link_m: float = 0.04
    outlier_neighbours: int = 0
    outlier_std_ratio: float = 2.5

    def __post_init__(self):
        if (
            self.max_frames < 1
            or self.new_surface_voxel_mm <= 0
            or self.same_surface_m <= 0
            or self.new_surface_min_frames < 1
        ):
            raise DatrInputError(
                "zed-planar needs max_frames >= 1, new_surface_min_frames >= 1, a positive voxel and same_surface_m"
            )


def trajectory_mask_config(config):
    """The capture view's masking configuration for a frame along the trajectory (no image-space
    neighbour pick, no clean-up from its trunk pixel: the tests against the capture view replace them)."""
    return config.with_values({"neighbours.enabled": False, "cleanup.enabled": False})


def evenly_spaced(items: tuple, count: int) -> tuple:
    """At most ``count`` items, evenly spaced, first and last included."""
    if len(items) <= count:
        return tuple(items)
    return tuple(items[i] for i in np.unique(np.round(np.linspace(0, len(items) - 1, count)).astype(int)))


def classify_against_view(
    points_camera_m: np.ndarray, masked, config: ZedPlanarConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Judge points of another frame (capture camera frame) against the capture view.

    A point of the tree, seen from the capture camera, falls on a tree pixel of the capture
    view: either on the surface seen there (a re-observation) or behind it (hidden by the tree).
    A point that falls beside the mask lay in space the capture view saw through to the
    background (the halo that stereo "fattening" leaves around thin branches, for instance), a
    point nearer than the surface seen around its pixel in space it saw empty, a point below
    the ground clearance of the masking's ground stage on the ground: none of these is tree.

    Returns
    -------
    kind : ndarray of int, shape (N,)
        ``SAME_SURFACE`` (within ``same_surface_m`` of the depth seen at its pixel), ``BEHIND``
        (farther than that, on a tree pixel), ``UNJUDGED`` (in front of the camera, outside its
        image or on a pixel without tree and without depth, above the ground and within
        ``max_crown_radius_m`` of the trunk axis: the view cannot judge it) or ``REJECTED``.
    rows, cols : ndarray of int, shape (N,)
        The capture-view pixel of each point (meaningful where not rejected).
    """
    import cv2
    from scipy.spatial import cKDTree

    points = np.asarray(points_camera_m, dtype=np.float64)
    camera = masked.camera
    uv, z = camera.project(points, world=False)
    cols, rows = np.rint(uv[:, 0]), np.rint(uv[:, 1])
    inside = (z > 0) & (cols >= 0) & (cols < camera.width) & (rows >= 0) & (rows < camera.height)
    cols, rows = np.where(inside, cols, 0).astype(np.int64), np.where(inside, rows, 0).astype(np.int64)

    no_depth = np.float32(1e6)  # tree pixels without depth put no bound on what lies along them
    depth = np.where(masked.mask & np.isfinite(masked.capture.depth_m), masked.capture.depth_m, no_depth).astype(
        np.float32
    )
    nearest: np.ndarray = depth
    if config.mask_dilation_px > 0:
        kernel = np.ones((2 * config.mask_dilation_px + 1,) * 2, np.uint8)
        nearest = cv2.erode(depth, kernel)  # the nearest surface around each pixel: stereo edges wander
    in_tree_frame = transform_points(masked.camera_to_tree, points)
    above_ground = in_tree_frame[:, 2] >= masked.config.ground.min_height_m
    near_view = np.isfinite(
        cKDTree(masked.points_camera_m).query(points, k=1, distance_upper_bound=config.max_distance_from_view_m)[0]
    )
    candidate = (
        inside
        & masked.mask[rows, cols]
        & (z >= nearest[rows, cols] - config.free_space_margin_m)
        & above_ground
        & near_view
    )

    seen = depth[rows, cols]
    same = candidate & (seen < no_depth) & (np.abs(z - seen) <= config.same_surface_m)
    kind = np.full(len(points), REJECTED, dtype=np.int64)
    kind[candidate] = BEHIND
    kind[same] = SAME_SURFACE
    in_crown = np.hypot(in_tree_frame[:, 0], in_tree_frame[:, 1]) <= config.max_crown_radius_m
    no_view = ~inside | (~masked.mask[rows, cols] & ~np.isfinite(masked.capture.depth_m[rows, cols]))
    kind[(z > 0) & no_view & above_ground & in_crown] = UNJUDGED
    return kind, rows, cols


def supported_voxel_means(point_sets: list[np.ndarray], voxel_m: float, min_frames: int) -> np.ndarray:
    """Voxel means of the points of several frames, kept where at least ``min_frames`` frames put
    a point into the voxel: surface seen again and again survives, stereo noise and what one
    frame alone saw (a flying pixel, a sliver of background) does not.

    Parameters
    ----------
    point_sets : list of ndarray, shape (N_k, 3)
        One cloud per frame (same frame of reference).
    voxel_m : float
        Voxel edge.
    min_frames : int
        Distinct frames needed in a voxel.

    Returns
    -------
    ndarray, shape (M, 3)
        Mean of each supported voxel's points.
    """
    sizes = [len(p) for p in point_sets]
    if sum(sizes) == 0:
        return np.zeros((0, 3))
    points = np.concatenate(point_sets)
    frames = np.repeat(np.arange(len(point_sets)), sizes)
    _, voxel, counts = np.unique(
        np.floor(points / voxel_m).astype(np.int64), axis=0, return_inverse=True, return_counts=True
    )
    voxel = voxel.ravel()
    pairs = np.unique(np.stack([voxel, frames], axis=1), axis=0)
    support = np.bincount(pairs[:, 0], minlength=len(counts))
    sums = np.stack([np.bincount(voxel, weights=points[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    keep = support >= min_frames
    return sums[keep] / counts[keep, None]


def connected_to_tree(candidates_m: np.ndarray, tree_m: np.ndarray, max_link_m: float) -> np.ndarray:
    """Which candidate points a chain of points at most ``max_link_m`` apart (through other
    candidates) links to the tree cloud.

    Parameters
    ----------
    candidates_m : ndarray, shape (N, 3)
    tree_m : ndarray, shape (M, 3)
        The cloud already accepted as the tree (same frame, metres).
    max_link_m : float

    Returns
    -------
    ndarray of bool, shape (N,)
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    if len(candidates_m) == 0 or len(tree_m) == 0 or max_link_m <= 0:
        return np.zeros(len(candidates_m), dtype=bool)
    pairs = cKDTree(candidates_m).query_pairs(max_link_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(candidates_m),) * 2)
    _, component = connected_components(graph, directed=False)
    touching = np.isfinite(cKDTree(tree_m).query(candidates_m, k=1, distance_upper_bound=max_link_m)[0])
    return np.isin(component, np.unique(component[touching]))


def _remove_outliers(points: np.ndarray, config: ZedPlanarConfig) -> np.ndarray:
    import open3d as o3d

    if config.outlier_neighbours <= 0 or len(points) <= config.outlier_neighbours:
        return points
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    _, kept = cloud.remove_statistical_outlier(config.outlier_neighbours, config.outlier_std_ratio)
    return points[np.asarray(kept, dtype=np.int64)]


@register_method(
    "zed-planar",
    config_type=ZedPlanarConfig,
    description="15-30 trajectory frames masked and fused with their camera poses (depth fusion into the capture view + new surface)",
)
def reconstruct_zed_planar(tree, masked, *, config: ZedPlanarConfig, debug: bool = False) -> Reconstruction:
    """Fuse the tree's trajectory frames into the capture view's camera frame (metres)."""
    from datr_tools.mask.pipeline import mask_capture

    if not tree.trajectory:
        raise DatrInputError(
            f"tree {tree.tree_id}: zed-planar needs trajectory frames with camera poses (a datr synth tree with --frames > 1)"
        )
    mask_config = trajectory_mask_config(masked.config)
    shape = masked.mask.shape
    valid = masked.mask & np.isfinite(masked.capture.depth_m)
    depth_sum = np.where(valid, masked.capture.depth_m, 0.0).astype(np.float64)
    depth_count = valid.astype(np.float64)
    new_points, unjudged_points, per_frame = [], [], []
    for files in evenly_spaced(tree.trajectory, config.max_frames):
        frame = files.load()
        points, _ = frame.camera.unproject(frame.depth_m, mask_capture(frame, mask_config, require_tree=False).mask)
        in_capture = transform_points(np.linalg.inv(tree.camera.pose) @ frame.camera.pose, points)
        kind, rows, cols = classify_against_view(in_capture, masked, config)
        same = kind == SAME_SURFACE
        np.add.at(depth_sum, (rows[same], cols[same]), in_capture[same, 2])
        np.add.at(depth_count, (rows[same], cols[same]), 1.0)
        new_points.append(in_capture[kind == BEHIND])
        unjudged_points.append(in_capture[kind == UNJUDGED])
        per_frame.append(
            {
                "same_surface": int(same.sum()),
                "behind": int((kind == BEHIND).sum()),
                "unjudged": int((kind == UNJUDGED).sum()),
                "rejected": int((kind == REJECTED).sum()),
            }
        )
    averaged = np.full(shape, np.nan)
    np.divide(depth_sum, depth_count, out=averaged, where=valid)
    surface, _ = masked.camera.unproject(averaged, valid)
    voxel_m = config.new_surface_voxel_mm / 1000
    behind = supported_voxel_means(new_points, voxel_m, config.new_surface_min_frames)
    unjudged = supported_voxel_means(unjudged_points, voxel_m, config.new_surface_min_frames)
    unjudged = unjudged[connected_to_tree(unjudged, np.concatenate([surface, behind]), config.max_link_m)]
    points = _remove_outliers(np.concatenate([surface, behind, unjudged]), config)
    if len(points) == 0:
        raise DatrInputError(f"tree {tree.tree_id}: zed-planar fused no point (empty masks)")
    debug_info = {
        "frames": per_frame,
        "observations_per_pixel": depth_count,
        "new_points": len(behind),
        "unjudged_points": len(unjudged),
        "mask_config": dataclasses.asdict(mask_config),
    }
    return Reconstruction(points_m=points, method="zed-planar", metric=True, debug=debug_info if debug else {})
