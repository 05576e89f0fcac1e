"""How a frame in DATR's release form looks to the sensor: the figures of the real-vs-synthetic table.

One release frame (``color/<frame>.png`` RGBA with the tree mask in alpha, ``point/<frame>.ply``
the ZED cloud) is read as ``datr run`` reads it (intrinsics from the cloud's pixel lattice), put
in its tree frame (trunk axis up, base at the foot of the main structure) and measured:

- ``trunk_depth_m``: distance of the trunk's axis at 30 cm; ``pixel_mm``: a pixel there;
- ``depth_noise_mm``: spread of the depths across the trunk about a quadratic, median over the
  heights 10-50 cm (per image line, flying pixels left out);
- ``edge_loss_px``: mask pixels without depth at each trunk edge (mean of both sides, median
  over the heights);
- ``silhouette_minus_extent_cm``: silhouette width less the 3-D extent of the cloud across the
  view at 30 cm (what the edge loss costs a width read from points alone);
- ``slice_coverage_deg``: angle around the trunk's axis covered by the points of the 2 cm slice at
  30 cm (the centre placed half the silhouette width behind the front surface);
- ``stray_fraction``, ``stray_median_cm``, ``stray_max_cm``: share of the points outside the
  main structure (clusters holding >= 2 % of the points, 3 cm gaps) and their distances to it;
- ``points_per_branch_m``: cloud points on the branches (mask pixels nearest a stretch of the
  mask's 2-D medial axis narrower than ``BRANCH_WIDTH_M``) per metre of that medial axis
  (pixels converted at the cloud's median depth); ``branch_width_px``: median width of those
  stretches; ``valid_fraction``: share of mask pixels with a point;
- ``mask_px``: pixels of the mask; ``visible_height_m``: the cloud's height above the base;
  ``top_margin_px``: rows between the mask and the image's top edge; ``base_margin_px``: rows
  between the mask's lowest pixel and the bottom edge; ``trunk_diameter_cm`` at 30 cm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from datr_tools.errors import DatrInputError

BRANCH_WIDTH_M = 0.025

FIGURES = (
    "trunk_depth_m",
    "pixel_mm",
    "depth_noise_mm",
    "edge_loss_px",
    "silhouette_minus_extent_cm",
    "slice_coverage_deg",
    "stray_fraction",
    "stray_median_cm",
    "stray_max_cm",
    "points_per_branch_m",
    "branch_width_px",
    "valid_fraction",
    "mask_px",
    "visible_height_m",
    "top_margin_px",
    "base_margin_px",
    "trunk_diameter_cm",
)


def _slice_coverage_deg(points_tree: np.ndarray, trunk, camera_centre: np.ndarray) -> float:
    """Angle around the trunk's axis covered by the 2 cm slice's points at the measuring height."""
    from datr_tools.traits.trunk import _arc_coverage_deg

    point, axis, basis = trunk.centre_m, trunk.axis, trunk.basis
    relative = points_tree - point
    along = relative @ axis
    near = (np.abs(along) <= 0.01) & (np.linalg.norm(relative - np.outer(along, axis), axis=1) <= 0.12)
    xy = (relative[near] - np.outer(along[near], axis)) @ basis.T
    if len(xy) < 5:
        return float("nan")
    away = basis @ (point - camera_centre)
    away /= np.linalg.norm(away)
    across = np.array([-away[1], away[0]])
    middle = 0.5 * (np.percentile(xy @ across, 2) + np.percentile(xy @ across, 98))
    front = np.percentile(xy @ away, 10)
    centre = middle * across + (front + trunk.diameter_cm / 200) * away
    return _arc_coverage_deg(xy - centre)


def _branch_density(mask: np.ndarray, has_point: np.ndarray, pixel_m: float) -> tuple[float, float]:
    """(points per metre of branch, median branch width in pixels) from the mask's medial axis."""
    from scipy import ndimage
    from skimage.morphology import skeletonize

    mask = np.array(mask, dtype=bool)
    medial = skeletonize(mask)
    _, (rows, cols) = ndimage.distance_transform_edt(~medial, return_indices=True)
    width = 2 * ndimage.distance_transform_edt(mask)
    branch_medial = medial & (width * pixel_m <= BRANCH_WIDTH_M)
    on_branch = mask & branch_medial[rows, cols]
    length_m = branch_medial.sum() * pixel_m
    if length_m <= 0:
        return float("nan"), float("nan")
    return float((on_branch & has_point).sum() / length_m), float(np.median(width[branch_medial]))


def measure_release_frame(folder: str | Path) -> dict:
    """The realism figures (module docstring) of one DATR release frame folder.

    Parameters
    ----------
    folder : path
        A folder with ``color/<frame>.png`` and ``point/<frame>.ply`` (one frame).

    Returns
    -------
    dict
        ``frame`` (the folder name) and every name of :data:`FIGURES`.
    """
    from datr_tools.geometry.trunk_axis import main_structure
    from datr_tools.io.camera import transform_points
    from datr_tools.mask.tree_frame import tree_frame_transform
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.recon.capture import capture_sources
    from datr_tools.traits.extract import extract_traits
    from datr_tools.traits.view import CameraView

    sources = capture_sources(folder)
    if len(sources) != 1:
        raise DatrInputError(f"expected one release frame, found {len(sources)}", folder)
    capture = sources[0][2].load()
    if capture.cloud_m is None or capture.prior_mask is None:
        raise DatrInputError("a release frame needs an RGBA mask and a ZED cloud", folder)
    points = np.asarray(capture.cloud_m)
    camera_to_tree, _ = tree_frame_transform(points, capture.camera, None)
    view = CameraView(capture.prior_mask, capture.camera, capture.depth_m, camera_to_tree)
    tree_points = transform_points(camera_to_tree, points)
    result = extract_traits(tree_points, config=PipelineConfig().traits, view=view)
    trunk = result.trunk
    in_profile = [p for p in trunk.profile if np.isfinite(p.depth_noise_mm)]
    near_30 = [p for p in trunk.profile if abs(p.height_cm - 100 * trunk.height_m) <= 2 + 1e-9]

    main = main_structure(points)
    stray_distance = cKDTree(points[main]).query(points[~main])[0] if (~main).any() else np.zeros(0)
    tree_view = view.moved(result.transform)
    extracted = result.transform[:3, :3] @ tree_points.T + result.transform[:3, 3:4]
    has_point = np.isfinite(capture.depth_m) & capture.prior_mask
    per_metre, branch_width = _branch_density(
        capture.prior_mask, has_point, view.pixel_size_m(float(np.median(points[:, 2])))
    )
    axis_camera = transform_points(tree_view.points_to_camera, trunk.centre_m[None])[0]
    rows = np.flatnonzero(capture.prior_mask.any(axis=1))
    median = lambda values: float(np.median(values)) if len(values) else float("nan")
    return {
        "frame": Path(folder).name,
        "trunk_depth_m": float(axis_camera[2]),
        "pixel_mm": 1000 * tree_view.pixel_size_m(axis_camera[2]),
        "depth_noise_mm": median([p.depth_noise_mm for p in in_profile]),
        "edge_loss_px": median([p.edge_loss_px for p in in_profile if np.isfinite(p.edge_loss_px)]),
        "silhouette_minus_extent_cm": median(
            [p.silhouette_cm - p.extent_cm for p in near_30 if np.isfinite(p.silhouette_cm - p.extent_cm)]
        ),
        "slice_coverage_deg": _slice_coverage_deg(extracted.T, trunk, tree_view.camera_centre),
        "stray_fraction": float(np.mean(~main)),
        "stray_median_cm": 100 * median(stray_distance),
        "stray_max_cm": 100 * float(stray_distance.max()) if len(stray_distance) else 0.0,
        "points_per_branch_m": per_metre,
        "branch_width_px": branch_width,
        "valid_fraction": float(has_point.sum() / capture.prior_mask.sum()),
        "mask_px": int(capture.prior_mask.sum()),
        "visible_height_m": float(result.traits.tree_height_m),
        "top_margin_px": int(rows[0]),
        "base_margin_px": int(capture.camera.height - 1 - rows[-1]),
        "trunk_diameter_cm": float(trunk.diameter_cm),
    }
