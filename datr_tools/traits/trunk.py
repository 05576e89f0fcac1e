"""Trunk diameter: a profile from 10 to 50 cm, three estimators, junctions avoided, an uncertainty.

At every height of the profile (``profile_from_cm`` to ``profile_to_cm`` above the trunk base,
every ``profile_step_cm``) the trunk axis is followed up the points from the skeleton's base
(:func:`trunk_centreline`; the skeleton's trunk nodes where too few points are found), and up to
three estimators measure the diameter across it:

- ``circle``: a RANSAC circle (scikit-image) on a thin slice of raw points across the axis. It
  is trusted when the slice's points ring the trunk (``full_ring_deg``: complete clouds, fused
  trajectories, completed reconstructions), or when a one-sided arc is clean (most points on
  the circle, noise-free surfaces).
- ``silhouette``: the width of the camera's mask across the trunk's image axis times depth over
  focal length (:func:`datr_tools.traits.view.silhouette_width`), when a
  :class:`~datr_tools.traits.view.CameraView` comes with the points. From one view this is what
  the camera measures well; the depth of the front surface is not (stereo noise along the
  viewing rays bends the visible arc, so a circle fitted to it can be far off).
- ``extent``: the slice's extent across the viewing direction (across the line from the camera
  when a view is known, else the slice's major axis), plus the sensor's edge loss for a stereo
  view (the outer pixels of each edge have no depth).

The estimator used at a height is the first that applies of: silhouette, ring circle, clean arc
circle, extent (with a view, the silhouette is what was measured; a ring of points around a
single view's trunk is partly generated, by a completion method). Heights spoiled by a branch
junction (a skeleton branch attached within ``junction_clearance_cm`` plus its radius), by a
branch across the trunk (the silhouette wider than the points by more than the agreement
allows: the branch widens the mask and hides part of the trunk's points) or by a
swelling (a value more than ``swelling_ratio`` above the median of the clean heights: a knot, a
branch's base seen toward the camera, the graft union) are set aside. The diameter at the
measuring height is the median of the clean heights within ``band_cm`` of it, or, when none is
clean there, interpolated from the clean heights within ``interpolation_reach_cm``
(``interpolated``: a line where they lie on both sides, clamped to their values; their median
where they lie on one side). Its uncertainty combines the pixel size and mask edge error, the
depth noise, the scatter of the clean heights and the disagreement of the silhouette and the
3-D extent.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID, TreeSkeleton
from datr_tools.skeleton.levelsets import plane_basis
from datr_tools.traits.view import CameraView, silhouette_width

ESTIMATORS = ("circle", "silhouette", "extent")


@dataclass(frozen=True)
class TrunkFitConfig(Config):
    """Options of :func:`fit_trunk_section` (the height itself is ``TraitConfig.trunk_diameter_height_cm``).

    Attributes
    ----------
    profile_from_cm, profile_to_cm, profile_step_cm : float
        Heights above the trunk base of the diameter profile.
    band_cm : float
        Clean heights within this distance of the measuring height give its diameter directly.
    slice_thickness_cm : float
        Thickness of each slice of points along the trunk axis (circle and extent).
    axis_span_cm : float
        The trunk axis at a height is a line fitted to the skeleton's trunk nodes this close to it.
    search_radius_cm : float
        Points farther than this from the skeleton's trunk axis are left out of a slice ...
    search_radius_factor : float
        ... unless this many skeleton radii is larger.
    residual_mm : float
        RANSAC inlier distance from the circle.
    min_inliers : int
        A circle with fewer inliers is not used ...
    min_arc_deg : float
        ... nor one whose inliers cover a shorter arc around its centre.
    full_ring_deg : float
        A circle whose inliers cover at least this arc rings the trunk: it is the diameter.
    clean_inlier_fraction : float
        A one-sided arc with at least this share of the slice's points on its circle (and an RMS
        residual under ``clean_rms_mm``) is clean: its circle is the diameter.
    clean_rms_mm : float
        See ``clean_inlier_fraction``.
    width_tolerance : float
        Without a view, a noisy open arc's circle is used when it agrees with the slice's extent
        within this fraction; otherwise the extent is the diameter.
    extent_percentile : float
        The extent runs between this percentile and its complement of the slice's points.
    junction_clearance_cm : float
        A height within this distance plus a branch's basal radius of that branch's attachment
        on the trunk is a junction ...
    junction_branch_cm : float
        ... for branches at least this long; heights down to ``junction_below_cm`` further
        below the attachment are junctions too (an upward branch widens the trunk below the
        point where it parts from it).
    swelling_ratio : float
        A value more than this fraction above the median of the clean heights is a swelling.
    union_top_cm : float
        Heights below this are set aside as a graft union when they are, together, swollen
        against the heights above the measuring height.
    interpolation_reach_cm : float
        Without a clean height within ``band_cm``, the clean heights this close to the measuring
        height (at least the nearest one) give its diameter.
    silhouette_agreement : tuple of float
        A silhouette narrower than the first factor times the slice's raw 3-D extent, or wider
        than the second times its extent with the edge loss, is not the trunk's (a branch in
        front of it, or leaving sideways): that height falls back on the extent ...
    min_front_fraction : float
        ... when the slice holds at least this share of the points the silhouette's pixels would
        give (the trunk's front was seen); with fewer, the extent is not used there.
    mask_edge_error_px : float
        Standard error of a segmentation mask's edge (pixels, each side).
    sensor_edge_loss_px : float
        Full-sensor pixels without stereo depth at each edge of a stem (the ZED X Mini's; added
        to 3-D extents and valid-depth masks of a single stereo view) ...
    sensor_edge_loss_spread_px : float
        ... and its spread from frame to frame (one standard deviation, pixels per edge).
    min_depth_noise_mm : float
        Floor of the depth uncertainty of the axis.
    max_trials : int
        RANSAC iterations.
    model : {"circle", "ellipse"}
        ``"ellipse"`` reports the mean of the semi-axes (AppleQSM's choice).
    seed : int
        RANSAC seed.
    """

    profile_from_cm: float = 10.0
    profile_to_cm: float = 50.0
    profile_step_cm: float = 2.0
    band_cm: float = 2.0
    slice_thickness_cm: float = 2.0
    axis_span_cm: float = 15.0
    search_radius_cm: float = 8.0
    search_radius_factor: float = 2.0
    residual_mm: float = 2.0
    min_inliers: int = 12
    min_arc_deg: float = 75.0
    full_ring_deg: float = 270.0
    clean_inlier_fraction: float = 0.8
    clean_rms_mm: float = 0.5
    width_tolerance: float = 0.1
    extent_percentile: float = 1.0
    junction_clearance_cm: float = 3.0
    junction_branch_cm: float = 10.0
    junction_below_cm: float = 3.0
    swelling_ratio: float = 0.12
    union_top_cm: float = 25.0
    interpolation_reach_cm: float = 12.0
    silhouette_agreement: tuple[float, float] = (0.75, 1.6)
    min_front_fraction: float = 0.3
    mask_edge_error_px: float = 0.5
    sensor_edge_loss_px: float = 3.0
    sensor_edge_loss_spread_px: float = 1.0
    min_depth_noise_mm: float = 2.0
    max_trials: int = 200
    model: str = "circle"
    seed: int = 0

    def __post_init__(self):
        if self.model not in ("circle", "ellipse"):
            raise DatrInputError(f"trunk fit model must be 'circle' or 'ellipse', got {self.model!r}")
        if not 0 <= self.profile_from_cm < self.profile_to_cm or self.profile_step_cm <= 0:
            raise DatrInputError("trunk profile needs 0 <= profile_from_cm < profile_to_cm and profile_step_cm > 0")


@dataclass(frozen=True)
class ProfilePoint:
    """The trunk measured at one height.

    Attributes
    ----------
    height_cm : float
        Height above the trunk base.
    diameter_cm : float
        The estimate used there (NaN when no estimator gave one).
    estimator : str
        Which estimator gave ``diameter_cm`` (``""`` when none).
    circle_cm, silhouette_cm, extent_cm : float
        Every estimator's value (NaN when it did not apply); ``extent_cm`` as measured, before
        the sensor's edge loss is added for the ``extent`` estimator; ``silhouette_cm`` also
        when it was set aside for disagreeing with the extent (``estimator`` says what was used).
    arc_coverage_deg : float
        Angle around the circle's centre covered by its inliers (NaN without a circle).
    depth_noise_mm : float
        Depth noise across the trunk in the view (NaN without one).
    edge_loss_px : float
        Mask pixels without depth at the trunk's edges, mean of the two sides (NaN without a view).
    spoiled : str
        ``""`` for a clean height, else why it was set aside (``"junction"``, ``"branch across"``,
        ``"swelling"``).
    """

    height_cm: float
    diameter_cm: float
    estimator: str
    circle_cm: float
    silhouette_cm: float
    extent_cm: float
    arc_coverage_deg: float
    depth_noise_mm: float
    edge_loss_px: float
    spoiled: str


@dataclass(frozen=True)
class TrunkFit:
    """The trunk diameter at the measuring height and how it was measured.

    Attributes
    ----------
    diameter_cm : float
        The trunk diameter at the measuring height.
    uncertainty_cm : float
        One standard deviation of ``diameter_cm`` (pixel size, depth noise, profile scatter,
        estimator disagreement).
    estimator : str
        The estimator of the heights that gave the value (``circle``, ``silhouette``, ``extent``).
    interpolated : bool
        No clean height lay within ``band_cm``: the value is interpolated from clean heights near it.
    junction_near : bool
        A junction or swelling lies within ``band_cm`` of the measuring height.
    silhouette_3d_difference_cm : float
        Silhouette minus 3-D extent (with the edge loss) on the heights the value came from
        (NaN unless both were measured there).
    profile : tuple of ProfilePoint
        Every height of the profile.
    height_m : float
        The measuring height above the base.
    slice_diameter_cm : float
        Diameter of the circle shown for the slice at the measuring height (for the views).
    centre_m : ndarray, shape (3,)
        Centre of that circle (the axis point when no circle was found), tree frame.
    axis : ndarray, shape (3,)
        Unit trunk axis there (the slice plane's normal).
    basis : ndarray, shape (2, 3)
        Unit vectors spanning the slice plane; ``slice_xy_m`` are coordinates along them.
    slice_xy_m : ndarray, shape (K, 2)
        The slice's points in the slice plane, relative to ``centre_m``.
    inliers : ndarray, shape (K,), bool
        The circle's inliers.
    arc_coverage_deg : float
        Arc covered by the inliers of the slice at the measuring height (0 without a circle).
    rms_residual_mm : float
        RMS distance of those inliers from the circle (NaN without a circle).
    method : str
        How the diameter was measured, in words.
    """

    diameter_cm: float
    uncertainty_cm: float
    estimator: str
    interpolated: bool
    junction_near: bool
    silhouette_3d_difference_cm: float
    profile: tuple[ProfilePoint, ...]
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

    @property
    def slice_diameters_cm(self) -> dict:
        """Height above the base (cm) -> the diameter used there (NaN where none)."""
        return {p.height_cm: p.diameter_cm for p in self.profile}

    def circle_points_m(self, count: int = 64) -> np.ndarray:
        """Points on the shown circle in the tree frame, shape (count, 3) (for drawing)."""
        angle = np.linspace(0, 2 * np.pi, count)
        ring = 0.005 * self.slice_diameter_cm * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return self.centre_m + ring @ self.basis

    def to_dict(self) -> dict:
        """The measurement as JSON-ready values (what ``traits.json`` keeps under ``trunk``)."""
        return {
            "diameter_cm": self.diameter_cm,
            "uncertainty_cm": self.uncertainty_cm,
            "estimator": self.estimator,
            "interpolated": self.interpolated,
            "junction_near": self.junction_near,
            "silhouette_3d_difference_cm": self.silhouette_3d_difference_cm,
            "height_m": self.height_m,
            "arc_coverage_deg": self.arc_coverage_deg,
            "method": self.method,
            "profile": [vars(p) for p in self.profile],
        }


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
    direction = (
        np.linalg.svd(trunk[near] - centre, full_matrices=False)[2][0]
        if np.sum(near) > 1
        else np.array([0.0, 0.0, 1.0])
    )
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
    circle = config.model == "circle"

    def radius_of(model) -> float:
        return float(model.radius) if circle else float(np.mean(model.axis_lengths))

    def plausible(model, *_):
        return bool(0.002 <= radius_of(model) <= search_m and np.linalg.norm(model.center) <= search_m)

    if len(xy) < max(config.min_inliers, 5):
        return None
    with warnings.catch_warnings():
        # degenerate draws are skipped by RANSAC (and a degenerate refit is refused below); their
        # warnings say nothing about the result
        warnings.simplefilter("ignore")
        return _ransac_slice(xy, search_m, config, circle, radius_of, plausible)


def _ransac_slice(xy, search_m, config, circle, radius_of, plausible):
    from skimage.measure import CircleModel, EllipseModel, ransac

    model, inliers = ransac(
        xy,
        CircleModel if circle else EllipseModel,
        min_samples=3 if circle else 5,
        residual_threshold=config.residual_mm / 1000,
        max_trials=config.max_trials,
        is_model_valid=plausible,
        rng=config.seed,
    )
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


@dataclass
class _Slice:
    """One height's measurements before the profile is judged."""

    height_m: float
    point: np.ndarray
    axis: np.ndarray
    basis: np.ndarray
    xy: np.ndarray
    circle: tuple | None = None
    coverage: float = float("nan")
    inlier_fraction: float = 0.0
    rms_mm: float = float("nan")
    values: dict = field(default_factory=dict)
    depth_noise_mm: float = float("nan")
    edge_loss_px: float = float("nan")
    pixel_m: float = float("nan")
    sensor_pixel_m: float = float("nan")
    raw_extent_m: float = float("nan")
    silhouette_rejected_m: float = float("nan")


def _extent_direction(
    point: np.ndarray, axis: np.ndarray, xy: np.ndarray, basis: np.ndarray, view: CameraView | None
) -> np.ndarray:
    """Unit direction in the slice plane (2-D, along ``basis``) across which the extent is read:
    perpendicular to the line from the camera when the view is known, else the points' major axis."""
    if view is not None:
        ray = point - view.camera_centre
        across = np.cross(axis, ray)
        if np.linalg.norm(across) > 1e-9:
            direction = basis @ across
            return direction / np.linalg.norm(direction)
    centred = xy - xy.mean(axis=0)
    return np.linalg.svd(centred, full_matrices=False)[2][0]


def trunk_centreline(
    points: np.ndarray,
    skeleton: TreeSkeleton,
    *,
    top_m: float,
    step_m: float = 0.02,
    reach_m: float = 0.06,
    window: int = 5,
):
    """The trunk's axis near the base, followed up the points themselves, or None.

    From the skeleton's base, slab by slab (``step_m`` thick) up to ``top_m``, the centre is the
    median of the slab's points within ``reach_m`` of the centre below (a branch leaving the
    trunk, or a skeleton that strays onto one, does not pull it), then smoothed by a running
    median over ``window`` slabs; the direction is that of a line fitted through the centres.

    Returns
    -------
    callable or None
        ``line(height_m) -> (point (3,), unit direction (3,))``; None when fewer than five slabs
        hold points.
    """
    base = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)[0]]
    slab_heights, slab_centres = [], []
    centre = base[:2].copy()
    # one cut to the heights the slabs span, then each slab from it: the same points, fewer passes over a large cloud
    points = points[(points[:, 2] >= base[2] - step_m) & (points[:, 2] < base[2] + top_m + 2 * step_m)]
    for low in np.arange(base[2], base[2] + top_m, step_m):
        slab = points[(points[:, 2] >= low) & (points[:, 2] < low + step_m)]
        slab = slab[np.linalg.norm(slab[:, :2] - centre, axis=1) <= reach_m]
        if len(slab) < 5:
            continue
        centre = np.median(slab[:, :2], axis=0)
        slab_heights.append(low + step_m / 2 - base[2])
        slab_centres.append(centre)
    if len(slab_centres) < 5:
        return None
    heights, centres = np.asarray(slab_heights), np.asarray(slab_centres)
    half = window // 2
    smooth = np.array([np.median(centres[max(0, k - half) : k + half + 1], axis=0) for k in range(len(centres))])
    # the direction of the whole stretch (a line through the centres): across a trunk a few
    # centimetres wide, a local direction tilted by the centres' scatter widens every measurement
    slope = np.polyfit(heights, smooth, 1)[0]
    direction = np.array([*slope, 1.0]) / np.linalg.norm([*slope, 1.0])

    def line(height_m: float) -> tuple[np.ndarray, np.ndarray]:
        xy = np.array([np.interp(height_m, heights, smooth[:, k]) for k in range(2)])
        return np.array([*xy, base[2] + height_m]), direction

    return line


def _slice_frame(
    skeleton: TreeSkeleton, height_m: float, config: TrunkFitConfig, centreline=None
) -> tuple[np.ndarray, np.ndarray, float]:
    """The trunk slice at ``height_m``: its centre (3,), unit axis (3,) and lateral search radius (m)."""
    point, axis, skeleton_radius = trunk_axis_line(skeleton, height_m, span_m=config.axis_span_cm / 100)
    if centreline is not None:
        point, axis = centreline(height_m)
    return point, axis, max(config.search_radius_cm / 100, config.search_radius_factor * skeleton_radius)


def _near_slices(
    points: np.ndarray, skeleton: TreeSkeleton, heights: np.ndarray, config: TrunkFitConfig, centreline
) -> np.ndarray:
    """The points inside the box around every slice's reach: a slice takes points within half its
    thickness along its axis and its search radius across it, so within that distance of its
    centre; the slices measure the same points from this subset of a large cloud."""
    frames = [_slice_frame(skeleton, float(h), config, centreline) for h in heights]
    centres = np.array([point for point, _, _ in frames])
    reach = max(float(np.hypot(config.slice_thickness_cm / 200, search)) for _, _, search in frames) + 1e-3
    low, high = centres.min(axis=0) - reach, centres.max(axis=0) + reach
    return points[np.all((points >= low) & (points <= high), axis=1)]


def _measure_slice(
    points: np.ndarray,
    skeleton: TreeSkeleton,
    height_m: float,
    view: CameraView | None,
    config: TrunkFitConfig,
    centreline=None,
) -> _Slice:
    point, axis, search = _slice_frame(skeleton, height_m, config, centreline)
    basis = plane_basis(axis)
    relative = points - point
    along = relative @ axis
    near = np.abs(along) <= config.slice_thickness_cm / 200
    lateral = relative[near] - np.outer(along[near], axis)
    xy = lateral[np.linalg.norm(lateral, axis=1) <= search] @ basis.T
    found = _Slice(height_m, point, axis, basis, xy)
    edge_loss_m = 0.0
    if view is not None:
        seen = silhouette_width(view, point, axis, reach_m=max(0.12, 3 * search))
        if seen is not None and not seen.touches_edge:
            found.pixel_m = view.pixel_size_m(seen.axis_depth_m)
            found.sensor_pixel_m = view.sensor_pixel_size_m(seen.axis_depth_m)
            found.depth_noise_mm = 1000 * seen.depth_noise_m
            found.edge_loss_px = float(np.mean(seen.edge_loss_px))
            edge_loss_m = 2 * config.sensor_edge_loss_px * found.sensor_pixel_m
            found.values["silhouette"] = seen.width_m + (edge_loss_m if view.mask_kind == "valid_depth" else 0.0)
        elif len(xy):
            depth = float(np.linalg.norm(point - view.camera_centre))
            found.pixel_m = view.pixel_size_m(depth)
            found.sensor_pixel_m = view.sensor_pixel_size_m(depth)
            edge_loss_m = 2 * config.sensor_edge_loss_px * found.sensor_pixel_m
    if len(xy) >= config.min_inliers:
        across = xy @ _extent_direction(point, axis, xy, basis, view)
        found.raw_extent_m = float(
            np.percentile(across, 100 - config.extent_percentile) - np.percentile(across, config.extent_percentile)
        )
        found.values["extent"] = found.raw_extent_m + edge_loss_m
        circle = _fit_slice(xy, search, config)
        if circle is not None:
            centre, radius, inliers, residuals = circle
            coverage = _arc_coverage_deg(xy[inliers] - centre)
            if coverage >= config.min_arc_deg:
                found.circle, found.coverage = circle, coverage
                found.inlier_fraction = float(inliers.mean())
                found.rms_mm = 1000 * float(np.sqrt(np.mean(residuals**2)))
                found.values["circle"] = 2 * radius
    if "silhouette" in found.values and "extent" in found.values:
        # where the camera saw the trunk's front (the slice holds about the points its silhouette
        # would give), a mask run much narrower than those points (the line crossed a branch in
        # front) or much wider (a branch leaving sideways) is not the trunk's; where it did not
        # (a branch in front hides it), the points say nothing and the silhouette stands
        width, extent = found.values["silhouette"], found.values["extent"]
        thickness_px = config.slice_thickness_cm / 100 / found.pixel_m
        seen_front = len(xy) >= config.min_front_fraction * (width / found.pixel_m) * thickness_px
        if not seen_front:
            del found.values["extent"]
        elif (
            width < config.silhouette_agreement[0] * found.raw_extent_m
            or width > config.silhouette_agreement[1] * extent
        ):
            del found.values["silhouette"]
            found.silhouette_rejected_m = width
    return found


def _choose(found: _Slice, config: TrunkFitConfig, with_view: bool) -> str:
    """The estimator used at a height (see the module docstring), ``""`` when none applies."""
    values = found.values
    if "silhouette" in values:
        return "silhouette"
    if "circle" in values and found.coverage >= config.full_ring_deg:
        return "circle"
    if with_view:
        return "extent" if "extent" in values else ""
    if "circle" in values:
        clean = found.inlier_fraction >= config.clean_inlier_fraction and found.rms_mm <= config.clean_rms_mm
        agrees = (
            "extent" in values and abs(values["circle"] - values["extent"]) <= config.width_tolerance * values["extent"]
        )
        if clean or agrees:
            return "circle"
    return "extent" if "extent" in values else ""


def _junction_heights(skeleton: TreeSkeleton, config: TrunkFitConfig) -> list[tuple[float, float]]:
    """(height above the base, reach) of every branch of at least ``junction_branch_cm`` attached
    to the trunk (metres); shorter side chains of a noisy skeleton are not junctions."""
    base_z = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)[0], 2]
    junctions = []
    for branch in np.unique(skeleton.branch_ids):
        if branch == TRUNK_BRANCH_ID or skeleton.parent_branch(int(branch)) != TRUNK_BRANCH_ID:
            continue
        attachment = skeleton.attachment_node(int(branch))
        polyline = skeleton.positions_m[np.concatenate([[attachment], skeleton.branch_nodes(int(branch))])]
        if np.linalg.norm(np.diff(polyline, axis=0), axis=1).sum() < config.junction_branch_cm / 100:
            continue
        reach = float(skeleton.radii_m[skeleton.branch_nodes(int(branch))[0]]) + config.junction_clearance_cm / 100
        junctions.append((float(skeleton.positions_m[attachment, 2] - base_z), reach))
    return junctions


def _trend(heights: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Coefficients (slope, intercept) of a Theil-Sen line through (height, value): robust to a
    few swollen or junction values among them."""
    from scipy.stats import theilslopes

    if len(heights) < 3 or np.ptp(heights) < 1e-6:
        return np.array([0.0, float(np.median(values))])
    slope, intercept, _, _ = theilslopes(values, heights)
    return np.array([slope, intercept])


def fit_trunk_section(
    points_m: np.ndarray,
    skeleton: TreeSkeleton,
    *,
    height_m: float,
    view: CameraView | None = None,
    config: TrunkFitConfig = TrunkFitConfig(),
) -> TrunkFit:
    """The trunk diameter ``height_m`` above the base from a profile of estimates (module docstring).

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Tree-frame points (metres), at full resolution preferably; outliers are tolerated.
    skeleton : TreeSkeleton
        Gives the trunk axis, its base and the branch junctions.
    height_m : float
        Measuring height above the trunk base.
    view : CameraView, optional
        The camera's mask and depth, its ``camera_to_points`` mapping to the tree frame of
        ``points_m``: enables the silhouette estimator and the view-aligned extent.
    config : TrunkFitConfig

    Returns
    -------
    TrunkFit

    Raises
    ------
    DatrInputError
        When the trunk is lower than the measuring height or no height gives an estimate.
    """
    points = np.asarray(points_m, dtype=np.float64)
    trunk_axis_line(skeleton, height_m, span_m=config.axis_span_cm / 100)  # the trunk must reach the height
    top = (
        skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID), 2].max()
        - skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)[0], 2]
    )
    heights = (
        np.arange(config.profile_from_cm, config.profile_to_cm + config.profile_step_cm / 2, config.profile_step_cm)
        / 100
    )
    heights = np.union1d(heights[heights <= top], [height_m])
    centreline = trunk_centreline(points, skeleton, top_m=config.profile_to_cm / 100 + config.axis_span_cm / 100)
    near = _near_slices(points, skeleton, heights, config, centreline)
    slices = [_measure_slice(near, skeleton, float(h), view, config, centreline) for h in heights]
    chosen = [_choose(s, config, view is not None) for s in slices]
    values = np.array([s.values[c] if c else np.nan for s, c in zip(slices, chosen, strict=True)])
    if not np.isfinite(values).any():
        raise DatrInputError(
            f"no height between {config.profile_from_cm:g} and {config.profile_to_cm:g} cm gives a trunk diameter"
        )

    spoiled = [""] * len(heights)
    junctions = _junction_heights(skeleton, config)
    for k, h in enumerate(heights):
        # a branch leaving upwards parts from the trunk above its attachment on the axis, and
        # widens the trunk below the point where the skeleton finds it
        if any(-reach - config.junction_below_cm / 100 <= h - at <= reach for at, reach in junctions):
            spoiled[k] = "junction"
    for k, found in enumerate(slices):
        # the mask wider than the points across it: a branch in front or beside the trunk, which
        # also hides part of the trunk's points, so that no estimator is the trunk's there
        if (
            not spoiled[k]
            and np.isfinite(found.silhouette_rejected_m)
            and "extent" in found.values
            and found.silhouette_rejected_m > config.silhouette_agreement[1] * found.values["extent"]
        ):
            spoiled[k] = "branch across"
    clean = np.isfinite(values) & np.array([not s for s in spoiled])
    # a graft union: the lowest heights swollen against those above the measuring height
    low, high = clean & (heights < config.union_top_cm / 100), clean & (heights > height_m)
    if low.sum() >= 2 and high.sum() >= 2:
        above = float(np.median(values[high]))
        if np.median(values[low]) > (1 + config.swelling_ratio) * above:
            for swollen in np.flatnonzero(low & (values > (1 + config.swelling_ratio / 2) * above)):
                spoiled[swollen] = "swelling"
    clean = np.isfinite(values) & np.array([not s for s in spoiled])
    # over 40 cm a trunk tapers by a few per cent: a run of swollen heights is judged against
    # the level of the clean ones, which a line through them would follow
    judged = clean if clean.sum() >= 3 else np.isfinite(values)
    level = float(np.median(values[judged]))
    for clean_k in np.flatnonzero(clean):
        if values[clean_k] > (1 + config.swelling_ratio) * level:
            spoiled[clean_k] = "swelling"
    clean = np.isfinite(values) & np.array([not s for s in spoiled])

    in_band = np.abs(heights - height_m) <= config.band_cm / 100 + 1e-9
    direct = clean & in_band
    interpolated = not direct.any()
    if direct.any():
        used = direct
        diameter = float(np.median(values[direct]))
        scatter = float(np.std(values[direct]) / np.sqrt(direct.sum())) if direct.sum() > 1 else 0.0
    else:
        # the nearest clean heights: a line through them where they lie on both sides of the
        # measuring height, their median where they lie on one side only (no extrapolated slope)
        pool = clean if clean.any() else np.isfinite(values)
        distance = np.abs(heights - height_m)
        used = pool & (distance <= max(config.interpolation_reach_cm / 100, np.min(distance[pool]) + 1e-9))
        both_sides = (heights[used] < height_m).any() and (heights[used] > height_m).any()
        if both_sides and used.sum() >= 3:
            line = _trend(heights[used], values[used])
            diameter = float(np.clip(np.polyval(line, height_m), values[used].min(), values[used].max()))
            residual = values[used] - np.polyval(line, heights[used])
        else:
            diameter = float(np.median(values[used]))
            residual = values[used] - diameter
        scatter = float(np.std(residual) * np.sqrt(1 + 1 / used.sum())) if used.sum() > 1 else 0.0
    estimators = [chosen[k] for k in np.flatnonzero(used)]
    estimator = max(set(estimators), key=estimators.count)

    # the two estimators compared on the heights the value came from, where both measured
    both = [k for k in np.flatnonzero(used) if {"silhouette", "extent"} <= set(slices[k].values)]
    difference = (
        float(np.median([slices[k].values["silhouette"] - slices[k].values["extent"] for k in both]))
        if both
        else float("nan")
    )
    measured = [s for s in slices if np.isfinite(s.pixel_m)]
    pixel = float(np.median([s.pixel_m for s in measured])) if measured else np.nan
    sensor_pixel = float(np.median([s.sensor_pixel_m for s in measured])) if measured else np.nan
    parts = [scatter]
    if estimator == "silhouette" and view is not None and np.isfinite(pixel):  # silhouettes come with a view
        edge = (
            config.mask_edge_error_px * pixel
            if view.mask_kind == "segmentation"
            else config.sensor_edge_loss_spread_px * sensor_pixel
        )
        parts.append(np.sqrt(2) * edge)
    if estimator == "extent" and view is not None and np.isfinite(pixel):
        parts.append(np.sqrt(2) * config.sensor_edge_loss_spread_px * sensor_pixel)
    if estimator != "circle" and np.isfinite(difference):
        parts.append(0.5 * abs(difference))
    noise = [s.depth_noise_mm for s in slices if np.isfinite(s.depth_noise_mm)]
    if estimator == "silhouette" and view is not None:
        depth = np.nanmedian([np.linalg.norm(s.point - view.camera_centre) for s in slices])
        parts.append(diameter * max(np.median(noise) if noise else 0.0, config.min_depth_noise_mm) / 1000 / depth)
    uncertainty = float(np.sqrt(np.sum(np.square(parts))))

    profile = tuple(
        ProfilePoint(
            height_cm=round(100 * float(h), 2),
            diameter_cm=100 * float(v) if np.isfinite(v) else float("nan"),
            estimator=c,
            circle_cm=100 * s.values.get("circle", np.nan),
            silhouette_cm=100 * s.values.get("silhouette", s.silhouette_rejected_m),
            extent_cm=100 * s.raw_extent_m,
            arc_coverage_deg=float(s.coverage),
            depth_noise_mm=float(s.depth_noise_mm),
            edge_loss_px=s.edge_loss_px,
            spoiled=why,
        )
        for h, v, c, s, why in zip(heights, values, chosen, slices, spoiled, strict=True)
    )
    shown = slices[int(np.argmin(np.abs(heights - height_m)))]
    if shown.circle is not None:
        centre2d, radius, inliers, residuals = shown.circle
        shown_fit = (
            shown.point + centre2d @ shown.basis,
            200 * radius,
            shown.xy - centre2d,
            inliers,
            shown.coverage,
            1000 * float(np.sqrt(np.mean(residuals**2))),
        )
    else:
        shown_fit = (shown.point, 100 * diameter, shown.xy, np.zeros(len(shown.xy), bool), 0.0, float("nan"))
    span = f"{100 * heights[used].min():g}-{100 * heights[used].max():g} cm"
    how = (
        f"interpolated from {int(used.sum())} clean heights at {span}"
        if interpolated
        else f"median of {int(used.sum())} clean heights within {config.band_cm:g} cm"
    ) + f" of {100 * height_m:g} cm, by {estimator}"
    return TrunkFit(
        diameter_cm=100 * diameter,
        uncertainty_cm=100 * uncertainty,
        estimator=estimator,
        interpolated=interpolated,
        junction_near=bool(any(s and b for s, b in zip(spoiled, in_band, strict=True))),
        silhouette_3d_difference_cm=100 * difference,
        profile=profile,
        height_m=float(height_m),
        slice_diameter_cm=float(shown_fit[1]),
        centre_m=np.asarray(shown_fit[0]),
        axis=shown.axis,
        basis=shown.basis,
        slice_xy_m=shown_fit[2],
        inliers=shown_fit[3],
        arc_coverage_deg=float(shown_fit[4]),
        rms_residual_mm=float(shown_fit[5]),
        method=how,
    )
