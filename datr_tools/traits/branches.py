"""Per-branch traits measured on what the camera saw: basal diameters from the silhouette.

The trait definitions (:func:`datr_tools.traits.traits_from_skeleton`) read a branch's basal
diameter off the skeleton's radii, which for a single view come from circles fitted to noisy
half arcs and run large near a junction, where a level set holds part of the parent. Here the
basal diameter is measured where the definition places it — ``basal_diameter_offset_cm`` beyond
the parent's surface, median over a few positions from there — by the first that applies of:

1. ``silhouette``: the mask's width across the branch's image axis
   (:func:`~datr_tools.traits.view.silhouette_width`; a tube's width across its projected axis
   is its diameter however it is inclined), unless the branch points within
   ``min_side_angle_deg`` of the viewing ray, or the run is not the branch's own: as wide as the
   parent (the branch seen in front of it) or at another depth;
2. ``extent``: with a view, the branch's points near the position, their extent across the
   branch and the viewing ray, plus the sensor's edge loss;
3. ``skeleton``: the skeleton's radii there.

No branch is thicker than its parent: a measurement above the parent's diameter at the
attachment is set to it (``capped``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from datr_tools.config import Config
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton
from datr_tools.traits.definitions import BranchTraits, TraitConfig, initial_direction
from datr_tools.traits.view import CameraView, silhouette_width


@dataclass(frozen=True)
class BranchMeasureConfig(Config):
    """Options of :func:`measure_branches`.

    Attributes
    ----------
    min_side_angle_deg : float
        A branch whose first centimetres lie closer than this to the viewing ray points at the
        camera: its silhouette is a disc, with no axis to measure across.
    positions_cm : tuple of float
        Offsets beyond the basal position (along the branch) of the measurements.
    reach_cm : float
        Half-length of the line across the branch sampled in the mask.
    max_parent_fraction : float
        A mask run at least this fraction of the parent's diameter wide is the parent's.
    max_depth_step_cm : float
        A mask run whose depth differs from the branch's by more is not the branch's.
    extent_radius_cm : float
        Points within this distance of the branch's centreline make its extent.
    sensor_edge_loss_px : float
        Full-sensor pixels without depth at each edge of a stem (added to an extent from a single view).
    """

    min_side_angle_deg: float = 15.0
    positions_cm: tuple[float, ...] = (0.0, 1.5, 3.0)
    reach_cm: float = 5.0
    max_parent_fraction: float = 0.8
    max_depth_step_cm: float = 5.0
    extent_radius_cm: float = 3.0
    sensor_edge_loss_px: float = 3.0


def _polyline(skeleton: TreeSkeleton, branch: int) -> np.ndarray:
    return skeleton.positions_m[np.concatenate([[skeleton.attachment_node(branch)], skeleton.branch_nodes(branch)])]


def _at_arc(polyline: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))])
    s = min(s, arc[-1])
    point = np.array([np.interp(s, arc, polyline[:, k]) for k in range(3)])
    k = int(np.clip(np.searchsorted(arc, s), 1, len(polyline) - 1))
    tangent = polyline[k] - polyline[k - 1]
    return point, tangent / max(np.linalg.norm(tangent), 1e-12)


def _skeleton_diameter(skeleton: TreeSkeleton, branch: int, offsets_m: list[float]) -> float:
    nodes = np.concatenate([[skeleton.attachment_node(branch)], skeleton.branch_nodes(branch)])
    polyline = skeleton.positions_m[nodes]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(polyline, axis=0), axis=1))])
    radii = skeleton.radii_m[nodes]
    return float(
        2
        * np.median([np.interp(min(s, arc[-1]), arc[1:], radii[1:]) if len(arc) > 1 else radii[-1] for s in offsets_m])
    )


def _silhouette_diameter(
    view: CameraView, polyline: np.ndarray, offsets: list[float], parent_m: float, config: BranchMeasureConfig
) -> float | None:
    """Median mask width across the branch at the offsets (None when no run is the branch's own)."""
    from datr_tools.io.camera import transform_points

    widths = []
    for s in offsets:
        at, tangent = _at_arc(polyline, s)
        seen = silhouette_width(view, at, tangent, reach_m=config.reach_cm / 100)
        if seen is None or seen.touches_edge:
            continue
        depth = transform_points(view.points_to_camera, at[None])[0, 2]
        own_depth = abs(seen.axis_depth_m - depth) <= config.max_depth_step_cm / 100
        if own_depth and seen.width_m < config.max_parent_fraction * parent_m:
            widths.append(seen.width_m)
    return float(np.median(widths)) if widths else None


def _extent_diameter(
    points: np.ndarray, view: CameraView, polyline: np.ndarray, offsets: list[float], config: BranchMeasureConfig
) -> float | None:
    """Median extent of the branch's points across the branch and the viewing ray, plus the edge loss."""
    widths = []
    for s in offsets:
        at, tangent = _at_arc(polyline, s)
        relative = points - at
        along = relative @ tangent
        lateral = relative - np.outer(along, tangent)
        near = (np.abs(along) <= 0.01) & (np.linalg.norm(lateral, axis=1) <= config.extent_radius_cm / 100)
        across = np.cross(tangent, at - view.camera_centre)
        if near.sum() < 8 or np.linalg.norm(across) < 1e-9:
            continue
        values = lateral[near] @ (across / np.linalg.norm(across))
        pixel = view.sensor_pixel_size_m(float(np.linalg.norm(at - view.camera_centre)))
        widths.append(
            float(np.percentile(values, 98) - np.percentile(values, 2)) + 2 * config.sensor_edge_loss_px * pixel
        )
    return float(np.median(widths)) if widths else None


def measure_branches(
    branches: tuple[BranchTraits, ...],
    skeleton: TreeSkeleton,
    *,
    trunk_diameter_m: float,
    points_m: np.ndarray | None = None,
    view: CameraView | None = None,
    traits: TraitConfig = TraitConfig(),
    config: BranchMeasureConfig = BranchMeasureConfig(),
) -> tuple[BranchTraits, ...]:
    """The branches with their basal diameters measured (module docstring).

    Parameters
    ----------
    branches : tuple of BranchTraits
        From :func:`~datr_tools.traits.traits_from_skeleton` on ``skeleton``.
    skeleton : TreeSkeleton
        Tree frame, metres.
    trunk_diameter_m : float
        The measured trunk diameter: the largest a primary branch can be.
    points_m : ndarray, shape (N, 3), optional
        The tree's points in the skeleton's frame (for the extent).
    view : CameraView, optional
        The camera's view in the skeleton's frame.
    traits : TraitConfig
        Gives the basal position (``basal_diameter_offset_cm``).

    Returns
    -------
    tuple of BranchTraits
        Same order; ``basal_diameter_mm`` and ``basal_diameter_source`` replaced.
    """
    by_id = {b.branch_id: b for b in branches}
    measured: dict[int, BranchTraits] = {}
    for branch in sorted(branches, key=lambda b: b.order):  # parents before their children
        attachment = skeleton.attachment_node(branch.branch_id)
        start = float(skeleton.radii_m[attachment]) + traits.basal_diameter_offset_cm / 100
        offsets = [start + p / 100 for p in config.positions_cm]
        polyline = _polyline(skeleton, branch.branch_id)
        parent_id = branch.parent_branch_id
        if parent_id == TRUNK_BRANCH_ID:
            cap = trunk_diameter_m
        else:
            parent = measured.get(parent_id, by_id.get(parent_id))
            cap = parent.basal_diameter_mm / 1000 if parent is not None else np.inf
        diameter, source = _skeleton_diameter(skeleton, branch.branch_id, offsets), "skeleton"
        if view is not None:
            point, _ = _at_arc(polyline, offsets[0])
            direction = initial_direction(polyline, traits.crotch_segment_cm / 100)
            ray = point - view.camera_centre
            side = np.degrees(np.arccos(min(1.0, abs(direction @ ray) / max(np.linalg.norm(ray), 1e-12))))
            seen = None
            if np.all(np.isfinite(direction)) and side >= config.min_side_angle_deg:
                seen = _silhouette_diameter(view, polyline, offsets, cap, config)
            if seen is not None:
                diameter, source = seen, "silhouette"
            elif (
                points_m is not None
                and (found := _extent_diameter(points_m, view, polyline, offsets, config)) is not None
            ):
                diameter, source = found, "extent"
        if np.isfinite(cap) and diameter > cap:
            diameter, source = cap, "capped"
        measured[branch.branch_id] = dataclasses.replace(
            branch, basal_diameter_mm=1000 * diameter, basal_diameter_source=source
        )
    return tuple(measured[b.branch_id] for b in branches)
