"""Trunk diameter from RANSAC circle (or ellipse) fits on thin slices of raw points.

A slice is cut across the trunk axis (a line fitted to the skeleton's trunk nodes around the
measuring height), keeps only points near the axis (so that most of a branch leaving there
stays out), and is projected on the plane across the axis. RANSAC (scikit-image) fits a circle
to the projected points; an arc — the half of the trunk one camera sees — determines the
circle as well as the full ring does when the points are clean. On an open arc the circle is
checked against the arc's chord width (the trunk's visible width) unless the arc is clean
(most points on the circle): stereo depth noise, which lies along the viewing rays, flattens
or bulges the arc and so the circle, but hardly moves the silhouette; when the two disagree
by more than ``width_tolerance`` the width is used.

One slice can be spoiled: a branch leaving at that height, or a branch in front of the trunk
hiding it from the camera. So slices are fitted every ``step_cm`` within ``window_cm`` of the
measuring height (the trunk's taper over a few centimetres is well under a millimetre), the
fits that cover too short an arc, hold too few inliers or a much smaller share of inliers than
the best slice are dropped, and the trunk diameter is the median of the rest. The fit shown (:class:`TrunkFit`) is the one nearest the measuring
height among those within 2 % of that median.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton
from datr_tools.skeleton.levelsets import plane_basis


@dataclass(frozen=True)
class TrunkFitConfig:
    """Options of :func:`fit_trunk_section` (the height itself is ``TraitConfig.trunk_diameter_height_cm``).

    Attributes
    ----------
    slice_thickness_cm : float
        Thickness of each slice along the trunk axis.
    window_cm : float
        Slices are cut within this distance of the measuring height (0: one slice) ...
    step_cm : float
        ... every this many centimetres.
    axis_span_cm : float
        The trunk axis is a line fitted to the skeleton's trunk nodes this close to the height.
    search_radius_cm : float
        Points farther than this from the skeleton's trunk axis are left out of the slice ...
    search_radius_factor : float
        ... unless this many skeleton radii is larger.
    residual_mm : float
        RANSAC inlier distance from the circle.
    min_inliers : int
        A slice fit with fewer inliers is dropped ...
    min_arc_deg : float
        ... and so is one whose inliers cover a shorter arc around the centre.
    full_ring_deg : float
        A fit whose inliers cover at least this arc is a closed ring: its circle is the diameter.
    clean_inlier_fraction : float
        A fit with at least this share of the slice's points as inliers is a clean arc: its
        circle is the diameter, however short the arc.
    width_tolerance : float
        On a noisy open arc (one side of the trunk), the circle is kept when its diameter
        agrees with the arc's chord width within this fraction; otherwise the chord width is
        the diameter. Stereo depth noise lies along the viewing rays: it flattens or bulges the
        visible half of the trunk (and so the circle) but hardly moves its silhouette.
    width_percentile : float
        The chord width runs between these percentiles of the points along the arc's major axis.
    width_band_fraction : float
        ... of the points within this fraction of the radius from the fitted circle.
    relative_inlier_fraction : float
        Slices whose inlier share is below this fraction of the best slice's are left out of
        the median (a branch leaving there, or hiding the trunk).
    max_trials : int
        RANSAC iterations.
    model : {"circle", "ellipse"}
        ``"ellipse"`` reports the mean of the semi-axes (AppleQSM's choice).
    seed : int
        RANSAC seed.
    """

    slice_thickness_cm: float = 2.0
    window_cm: float = 5.0
    step_cm: float = 1.0
    axis_span_cm: float = 15.0
    search_radius_cm: float = 8.0
    search_radius_factor: float = 2.0
    residual_mm: float = 2.0
    min_inliers: int = 12
    min_arc_deg: float = 75.0
    full_ring_deg: float = 270.0
    clean_inlier_fraction: float = 0.8
    width_tolerance: float = 0.1
    width_percentile: float = 1.0
    width_band_fraction: float = 0.3
    relative_inlier_fraction: float = 0.5
    max_trials: int = 200
    model: str = "circle"
    seed: int = 0

    def __post_init__(self):
        if self.model not in ("circle", "ellipse"):
            raise DatrInputError(f"trunk fit model must be 'circle' or 'ellipse', got {self.model!r}")


@dataclass(frozen=True)
class TrunkFit:
    """A fitted trunk section.

    Attributes
    ----------
    diameter_cm : float
        The trunk diameter: median of the accepted slices' diameters (each the fitted circle's —
        for an ellipse twice the mean semi-axis — or, on an open arc that disagrees with it, the
        chord width).
    height_m : float
        Height above the base of the slice shown (the accepted fit nearest the measuring height
        among those within 2 % of the median).
    slice_diameter_cm : float
        Diameter of the circle fitted to the slice shown.
    centre_m : ndarray, shape (3,)
        Centre of the fitted circle in the tree frame.
    axis : ndarray, shape (3,)
        Unit trunk axis at the slice (the slice plane's normal).
    basis : ndarray, shape (2, 3)
        Unit vectors spanning the slice plane; ``slice_xy_m`` are coordinates along them.
    slice_xy_m : ndarray, shape (K, 2)
        The slice's points in the slice plane, relative to ``centre_m``.
    inliers : ndarray, shape (K,), bool
        RANSAC inliers.
    arc_coverage_deg : float
        Angle around the centre covered by inliers (360 for a full ring, ~180 for one side).
    rms_residual_mm : float
        RMS distance of the inliers from the fitted curve.
    method : str
        How the diameter was measured, in words.
    slice_diameters_cm : dict
        Height above the base (cm, rounded) -> diameter of every slice fitted (nan where the
        fit was dropped).
    """

    diameter_cm: float
    height_m: float
    slice_diameter_cm: float
    centre_m: np.ndarray
    axis: np.ndarray
    basis: np.ndarray
    slice_xy_m: np.ndarray
    inliers: np.ndarray
    arc_coverage_deg: float
    rms_residual_mm: float
    method: str
    slice_diameters_cm: dict

    def circle_points_m(self, count: int = 64) -> np.ndarray:
        """Points on the fitted circle in the tree frame, shape (count, 3) (for drawing)."""
        angle = np.linspace(0, 2 * np.pi, count)
        ring = 0.005 * self.slice_diameter_cm * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return self.centre_m + ring @ self.basis


def trunk_axis_line(skeleton: TreeSkeleton, height_m: float, *, span_m: float) -> tuple[np.ndarray, np.ndarray, float]:
    """A line fitted to the trunk nodes within ``span_m`` of ``height_m`` above the base.

    Returns the line's point at that height, its unit direction (pointing up) and the median
    skeleton radius of those nodes.
    """
    nodes = skeleton.branch_nodes(TRUNK_BRANCH_ID)
    trunk = skeleton.positions_m[nodes]
    z = trunk[:, 2] - trunk[0, 2]
    if z.max() < height_m:
        raise DatrInputError(f"the trunk is lower than {100 * height_m:.0f} cm: no trunk diameter there")
    near = np.abs(z - height_m) <= span_m
    if near.sum() < 2:
        near = np.argsort(np.abs(z - height_m))[:2]
    centre = trunk[near].mean(axis=0)
    direction = np.linalg.svd(trunk[near] - centre, full_matrices=False)[2][0] if np.sum(near) > 1 else np.array([0.0, 0.0, 1.0])
    direction = direction if direction[2] >= 0 else -direction
    if direction[2] < 1e-6:
        direction = np.array([0.0, 0.0, 1.0])
    point = centre + direction * (height_m + trunk[0, 2] - centre[2]) / direction[2]
    return point, direction, float(np.median(skeleton.radii_m[nodes][near]))


def _arc_coverage_deg(xy: np.ndarray) -> float:
    if len(xy) < 2:
        return 0.0
    angles = np.sort(np.arctan2(xy[:, 1], xy[:, 0]))
    gaps = np.diff(np.concatenate([angles, [angles[0] + 2 * np.pi]]))
    return float(np.degrees(2 * np.pi - gaps.max()))


def _fit_slice(xy: np.ndarray, search_m: float, config: TrunkFitConfig):
    """RANSAC circle/ellipse on slice points (2-D, relative to the axis): (centre, radius, inliers, residuals) or None."""
    from skimage.measure import CircleModel, EllipseModel, ransac

    circle = config.model == "circle"

    def radius_of(model) -> float:
        return float(model.radius) if circle else float(np.mean(model.axis_lengths))

    def plausible(model, *_):
        return bool(0.002 <= radius_of(model) <= search_m and np.linalg.norm(model.center) <= search_m)

    if len(xy) < max(config.min_inliers, 5):
        return None
    model, inliers = ransac(xy, CircleModel if circle else EllipseModel, min_samples=3 if circle else 5,
                            residual_threshold=config.residual_mm / 1000, max_trials=config.max_trials,
                            is_model_valid=plausible, rng=config.seed)
    if model is None or inliers is None or inliers.sum() < config.min_inliers:
        return None
    # on an arc much cleaner than the RANSAC band, refit on the points within 3 robust sigmas:
    # this drops the points just inside the surface (a branch's base, a mesh's inner faces)
    residuals = np.abs(model.residuals(xy))
    sigma = 1.4826 * float(np.median(residuals[inliers]))
    tight = residuals <= max(3 * sigma, 0.1 * config.residual_mm / 1000)
    if sigma < config.residual_mm / 4000 and config.min_inliers <= tight.sum() < inliers.sum():
        refined = (CircleModel if circle else EllipseModel).from_estimate(xy[tight])
        if refined and plausible(refined):
            model, inliers = refined, tight
    return np.asarray(model.center, dtype=np.float64), radius_of(model), inliers, model.residuals(xy[inliers])


def fit_trunk_section(points_m: np.ndarray, skeleton: TreeSkeleton, *, height_m: float, config: TrunkFitConfig = TrunkFitConfig()) -> TrunkFit:
    """Trunk diameter ``height_m`` above the base from RANSAC fits on slices of raw points.

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Tree-frame points (metres), at full resolution preferably; outliers are tolerated.
    skeleton : TreeSkeleton
        Gives the trunk axis and a first radius there.
    height_m : float
        Measuring height above the trunk base.
    config : TrunkFitConfig

    Returns
    -------
    TrunkFit
        The median diameter of the accepted slices and the slice nearest it.

    Raises
    ------
    DatrInputError
        When the trunk is lower than ``height_m`` or no slice gives an acceptable fit.
    """
    points = np.asarray(points_m, dtype=np.float64)
    point, axis, skeleton_radius = trunk_axis_line(skeleton, height_m, span_m=config.axis_span_cm / 100)
    basis = plane_basis(axis)
    search = max(config.search_radius_cm / 100, config.search_radius_factor * skeleton_radius)
    relative = points - point
    along = relative @ axis
    window = config.window_cm / 100
    candidate = (np.abs(along) <= window + config.slice_thickness_cm / 200)
    relative, along = relative[candidate], along[candidate]
    lateral = relative - np.outer(along, axis)
    candidate = np.linalg.norm(lateral, axis=1) <= search
    xy_all, along = (lateral[candidate] @ basis.T), along[candidate]

    steps = int(round(window / (config.step_cm / 100))) if config.step_cm > 0 else 0
    offsets = np.concatenate([[0.0], *[[k, -k] for k in range(1, steps + 1)]]) * config.step_cm / 100 if steps else np.array([0.0])
    fits, diameters = [], {}
    for offset in offsets:
        xy = xy_all[np.abs(along - offset) <= config.slice_thickness_cm / 200]
        key = round(100 * float(height_m + offset), 1)
        diameters[key] = float("nan")
        found = _fit_slice(xy, search, config)
        if found is None:
            continue
        centre, radius, inliers, residuals = found
        coverage = _arc_coverage_deg(xy[inliers] - centre)
        if coverage < config.min_arc_deg:
            continue
        # the width of the points about the circle (a band, for noisy arcs), not of a branch leaving there
        band = np.abs(np.linalg.norm(xy - centre, axis=1) - radius) <= max(config.width_band_fraction * radius, config.residual_mm / 1000)
        width = _chord_width(xy[band], config.width_percentile)
        clean = inliers.mean() >= config.clean_inlier_fraction
        ring = coverage >= config.full_ring_deg or clean or abs(2 * radius - width) <= config.width_tolerance * width
        diameter = 2 * radius if ring else width
        diameters[key] = 100 * diameter
        fits.append({"offset": offset, "xy": xy, "centre": centre, "radius": radius, "inliers": inliers, "fraction": float(inliers.mean()),
                     "residuals": residuals, "coverage": coverage, "diameter": diameter, "circle": ring})
    if not fits:
        raise DatrInputError(f"no slice within {config.window_cm:g} cm of {100 * height_m:.0f} cm gives a trunk circle fit")
    # slices spoilt by a branch leaving (or hiding the trunk) have a smaller share of points on their circle
    best = max(f["fraction"] for f in fits)
    fits = [f for f in fits if f["fraction"] >= config.relative_inlier_fraction * best]
    median = float(np.median([f["diameter"] for f in fits]))
    # show the slice nearest the measuring height among those close to the median
    shown = min(fits, key=lambda f: (abs(f["diameter"] - median) > 0.02 * median, abs(f["offset"]), abs(f["diameter"] - median)))
    circles = sum(f["circle"] for f in fits)
    return TrunkFit(
        diameter_cm=100 * median,
        height_m=float(height_m + shown["offset"] * axis[2]),
        slice_diameter_cm=200 * shown["radius"],
        centre_m=point + shown["offset"] * axis + shown["centre"] @ basis,
        axis=axis,
        basis=basis,
        slice_xy_m=shown["xy"] - shown["centre"],
        inliers=shown["inliers"],
        arc_coverage_deg=shown["coverage"],
        rms_residual_mm=1000 * float(np.sqrt(np.mean(shown["residuals"] ** 2))),
        method=(f"median over {len(fits)} slices of {config.slice_thickness_cm:g} cm within {config.window_cm:g} cm: "
                f"{circles} RANSAC {config.model} fits, {len(fits) - circles} chord widths"),
        slice_diameters_cm=diameters,
    )


def _chord_width(xy: np.ndarray, percentile: float) -> float:
    """Extent of slice points along their major axis (robust percentiles): the visible width."""
    centred = xy - xy.mean(axis=0)
    major = np.linalg.svd(centred, full_matrices=False)[2][0]
    along = centred @ major
    return float(np.percentile(along, 100 - percentile) - np.percentile(along, percentile))
