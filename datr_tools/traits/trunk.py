"""Trunk diameter: a profile from 10 to 50 cm, three estimators, junctions avoided, an uncertainty.

At every height of the profile (``profile_from_cm`` to ``profile_to_cm`` above the trunk base,
every ``profile_step_cm``) the trunk axis is followed up the points from the skeleton's base
(:func:`trunk_centreline`, kept to the skeleton's own trunk line; the skeleton's trunk nodes
where too few points are found), and up to three estimators measure the diameter across it:

- ``circle``: a RANSAC circle (scikit-image) on a thin slice of raw points across the axis,
  refitted by robust least squares to all the points of a noisy arc. It rings the trunk on
  complete clouds, fused trajectories and completed reconstructions; on a one-sided arc it is
  clean when its points lie on it (a noise-free surface), and it carries its own standard
  error.
- ``silhouette``: the width of the camera's mask across the trunk's image axis times depth over
  focal length (:func:`datr_tools.traits.view.silhouette_width`), when a
  :class:`~datr_tools.traits.view.CameraView` comes with the points. From one view this is what
  the camera measures well; the depth of the front surface is not (stereo noise along the
  viewing rays bends the visible arc, so a circle fitted to it can be far off).
- ``extent``: the slice's extent across the viewing direction (across the line from the camera
  when a view is known, else the slice's major axis), plus the sensor's edge loss for a stereo
  view (the outer pixels of each edge have no depth).

With a view the estimator used at a height is the first that applies of: silhouette (when it
agrees with the points), ring circle, extent. Without one it is chosen by measured agreement: a
trusted circle (ringing the trunk, or a clean arc) wherever there is one; elsewhere the
estimator whose profile scatters least about its own trend (:func:`_steadier_estimator`).
Heights are then set aside for what their measurement shows (:func:`_set_aside`): a branch
across the trunk (the silhouette wider than the points by more than the agreement allows), the
graft union, a swelling, and a departure from the trend of the clean heights — at a height near
a branch's attachment, or anywhere for a circle held to its own standard error. A height near
a branch whose value follows the trunk is kept: the clean heights between two branches count.
The diameter at the measuring height is the median of the clean heights within ``band_cm`` of
it, or, when too few are clean there (or their own errors are large: a noisy surface), read
from the clean heights within ``interpolation_reach_cm`` (``interpolated`` when none lies in
the band: a line where they lie on both sides, clamped to their values; their median where
they lie on one side), never from below a graft union when a clean height lies above it. Its
uncertainty combines the pixel size and mask edge error, the depth noise, the scatter of the
clean heights and the disagreement of the silhouette and the 3-D extent.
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
        Clean heights within this distance of the measuring height give its diameter directly ...
    min_band_circles : int
        ... when there are at least this many and they are circles (a silhouette or an extent
        counts from one): a one-sided arc's circle where a branch's surface merges into the
        slice reads a few per cent off however clean, so one such circle is not trusted alone;
        with fewer, the clean heights within ``interpolation_reach_cm`` give it.
    slice_thickness_cm : float
        Thickness of each slice of points along the trunk axis (circle and extent).
    axis_span_cm : float
        The skeleton's trunk line at a height is a RANSAC line through its trunk nodes this close
        to it (the slices' direction, and what keeps the centreline to the trunk).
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
        A one-sided arc whose inliers make up at least this share of the slice's points near its
        circle (within ``clean_band_fraction`` of its radius), with an RMS residual under
        ``clean_rms_mm`` and a diameter pinned down to ``junction_ratio`` at ``noise_sigmas``
        standard errors, is clean: its circle is the diameter. (A branch leaving at that height
        puts its points farther out: they do not make the trunk's arc unclean.)
    clean_band_fraction : float
        See ``clean_inlier_fraction``.
    clean_rms_mm : float
        See ``clean_inlier_fraction``.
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
        A value more than this fraction above the median of the clean heights away from branches
        is a swelling; the graft union's test uses it too (``union_top_cm``).
    noise_sigmas : float
        See ``junction_ratio``.
    junction_ratio : float
        A height near a junction (see ``junction_clearance_cm``) is set aside when it departs
        from the trunk's own level (the trend of the clean heights above ``union_top_cm`` away
        from branches; where every one lies near a branch, their lower envelope) by more than
        this fraction, and by more than ``noise_sigmas`` standard errors of a circle's own fit
        (a noisy arc's circle is not set aside for its own noise).
    min_clean_heights : int
        A profile where clean circles (see ``clean_inlier_fraction``) make up at least half of the
        circles, and at least this many, is of a noise-free surface: there, a circle that is not
        clean has a branch's or an occluder's points on it and is set aside.
    junction_point_fraction : float
        A slice with a clean circle is near a junction when this share of its points lies just
        outside the circle (beyond ``clean_band_fraction`` of the radius, within
        ``junction_clearance_cm``): a branch leaving there that the skeleton did not find.
    union_top_cm : float
        Heights below this are set aside as a graft union where swollen when they are, together,
        more than ``swelling_ratio`` wider than the clean heights above the measuring height;
        the trunk is never read below a graft union when a clean height lies above it.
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
    min_band_circles: int = 2
    slice_thickness_cm: float = 2.0
    axis_span_cm: float = 15.0
    search_radius_cm: float = 8.0
    search_radius_factor: float = 2.0
    residual_mm: float = 2.0
    min_inliers: int = 12
    min_arc_deg: float = 75.0
    full_ring_deg: float = 270.0
    clean_inlier_fraction: float = 0.8
    clean_band_fraction: float = 0.3
    clean_rms_mm: float = 0.5
    extent_percentile: float = 1.0
    junction_clearance_cm: float = 3.0
    junction_branch_cm: float = 10.0
    junction_below_cm: float = 3.0
    swelling_ratio: float = 0.12
    noise_sigmas: float = 3.0
    junction_ratio: float = 0.03
    junction_point_fraction: float = 0.1
    min_clean_heights: int = 3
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
        ``""`` for a clean height (or one that measured nothing), else why it was set aside
        (``"junction"``, ``"branch across"``, ``"swelling"``, ``"graft union"``, ``"unclean arc"``).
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


def trunk_axis_line(
    skeleton: TreeSkeleton, height_m: float, *, span_m: float, residual_m: float = 0.01
) -> tuple[np.ndarray, np.ndarray, float]:
    """A line through the trunk nodes within ``span_m`` of ``height_m`` above the base.

    The line is fitted by RANSAC (nodes farther than ``residual_m`` from it are left out): a
    node that strays onto a branch leaving the trunk, or a junction's node pulled between the
    two, does not tilt it.

    Returns
    -------
    point : ndarray, shape (3,)
        The line's point at that height.
    direction : ndarray, shape (3,)
        Its unit direction, pointing up.
    radius_m : float
        The median skeleton radius of the inlier nodes.

    Raises
    ------
    DatrInputError
        When the trunk does not reach ``height_m``.
    """
    nodes = skeleton.branch_nodes(TRUNK_BRANCH_ID)
    trunk = skeleton.positions_m[nodes]
    z = trunk[:, 2] - trunk[0, 2]
    if z.max() < height_m:
        raise DatrInputError(f"the trunk is lower than {100 * height_m:.0f} cm: no trunk diameter there")
    near = np.abs(z - height_m) <= span_m
    if near.sum() < 2:
        near = np.isin(np.arange(len(z)), np.argsort(np.abs(z - height_m))[:2])
    if near.sum() >= 3:
        near[near] = _line_inliers(trunk[near], residual_m)
    centre = trunk[near].mean(axis=0)
    direction = np.linalg.svd(trunk[near] - centre, full_matrices=False)[2][0]
    direction = direction if direction[2] >= 0 else -direction
    if direction[2] < 1e-6:
        direction = np.array([0.0, 0.0, 1.0])
    point = centre + direction * (height_m + trunk[0, 2] - centre[2]) / direction[2]
    return point, direction, float(np.median(skeleton.radii_m[nodes][near]))


def _line_inliers(points: np.ndarray, residual_m: float) -> np.ndarray:
    """Boolean (N,): the points within ``residual_m`` of the RANSAC line through them (scikit-image)."""
    from skimage.measure import LineModelND, ransac

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # degenerate draws (two equal nodes) are skipped by RANSAC
        model, inliers = ransac(
            points, LineModelND, min_samples=2, residual_threshold=residual_m, max_trials=100, rng=0
        )
    return inliers if model is not None and inliers is not None and inliers.sum() >= 2 else np.ones(len(points), bool)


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
    elif circle and sigma >= config.residual_mm / 4000:
        refit = _noisy_circle(xy, np.asarray(model.center, dtype=np.float64), float(model.radius), config)
        if refit is not None and 0.002 <= refit[1] <= search_m and np.linalg.norm(refit[0]) <= search_m:
            centre, radius, inliers = refit
            residuals = np.linalg.norm(xy[inliers] - centre, axis=1) - radius
            return centre, radius, inliers, residuals
    return np.asarray(model.center, dtype=np.float64), radius_of(model), inliers, model.residuals(xy[inliers])


def _noisy_circle(xy: np.ndarray, centre: np.ndarray, radius: float, config: TrunkFitConfig):
    """A noisy arc's circle refitted to all its points, not only those within the RANSAC band.

    A band of ``residual_mm`` cuts the noise of a noisy surface short and leaves the circle to
    the few points it keeps: the noise is measured on the points near the RANSAC circle (robust
    standard deviation of their distances to it), and the circle is refitted by robust least
    squares (scipy, soft-L1 loss at that scale) to the points within ``noise_sigmas`` of it.

    Returns
    -------
    (centre (2,), radius, inliers (N,) bool) or None when too few points remain.
    """
    from scipy.optimize import least_squares

    def distances(params, points):
        return np.linalg.norm(points - params[:2], axis=1) - params[2]

    params = np.array([*centre, radius])
    off = distances(params, xy)
    near = np.abs(off) <= 3 * config.residual_mm / 1000
    if near.sum() < config.min_inliers:
        return None
    sigma = max(_robust_sigma(off[near]), config.residual_mm / 4000)
    inliers = np.abs(off) <= config.noise_sigmas * sigma
    if inliers.sum() < config.min_inliers:
        return None
    fitted = least_squares(distances, params, args=(xy[inliers],), loss="soft_l1", f_scale=sigma)
    if not fitted.success:
        return None
    inliers = np.abs(distances(fitted.x, xy)) <= config.noise_sigmas * sigma
    return fitted.x[:2], float(fitted.x[2]), inliers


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
    clean: bool = False
    outside_fraction: float = 0.0
    standard_error_m: float = 0.0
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
    span_m: float = 0.15,
    step_m: float = 0.02,
    reach_m: float = 0.06,
    leash_m: float = 0.05,
    window: int = 5,
):
    """The trunk's axis near the base, followed up the points themselves, or None.

    From the skeleton's base, slab by slab (``step_m`` thick) up to ``top_m``, the centre is the
    median of the slab's points within ``reach_m`` of the centre below (a branch leaving the
    trunk does not pull it), kept to the skeleton's trunk line: a centre that lands farther
    than ``leash_m`` from that line (:func:`trunk_axis_line` over ``span_m``, robust to a node
    strayed onto a branch) is taken again around the line
    (:func:`~datr_tools.geometry.trunk_axis.slab_centres`), so that a branch that hides the trunk
    from the camera, or runs beside it, does not lead the next slabs away along it. The centres
    are smoothed by a running median over ``window`` slabs; the direction is that of a line
    fitted through them.

    Returns
    -------
    callable or None
        ``line(height_m) -> (point (3,), unit direction (3,))``; None when fewer than five slabs
        hold points.
    """
    from datr_tools.geometry.trunk_axis import slab_centres

    base = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID)[0]]
    reached = float(np.ptp(skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID), 2]))
    lows, centres = slab_centres(
        points,
        np.array([0.0, 0.0, 1.0]),
        start_m=float(base[2]),
        length_m=top_m,
        step_m=step_m,
        reach_m=reach_m,
        centre=base,
        guide=lambda height: trunk_axis_line(skeleton, min(height, reached), span_m=span_m)[0],
        leash_m=leash_m,
    )
    if len(lows) < 5:
        return None
    heights, centres = lows + step_m / 2, centres[:, :2]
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
    """Every estimator's value at one height (the slice across the trunk's axis there)."""
    point, axis, search = _slice_frame(skeleton, height_m, config, centreline)
    basis = plane_basis(axis)
    relative = points - point
    along = relative @ axis
    near = np.abs(along) <= config.slice_thickness_cm / 200
    lateral = relative[near] - np.outer(along[near], axis)
    xy = lateral[np.linalg.norm(lateral, axis=1) <= search] @ basis.T
    found = _Slice(height_m, point, axis, basis, xy)
    edge_loss_m = _measure_silhouette(found, view, search, config) if view is not None else 0.0
    if len(xy) >= config.min_inliers:
        across = xy @ _extent_direction(point, axis, xy, basis, view)
        found.raw_extent_m = float(
            np.percentile(across, 100 - config.extent_percentile) - np.percentile(across, config.extent_percentile)
        )
        found.values["extent"] = found.raw_extent_m + edge_loss_m
        _measure_circle(found, search, config)
    if "silhouette" in found.values and "extent" in found.values:
        _check_silhouette_against_points(found, config)
    return found


def _measure_silhouette(found: _Slice, view: CameraView, search: float, config: TrunkFitConfig) -> float:
    """The silhouette's width at the slice (into ``found``); the sensor's edge loss there (m)."""
    seen = silhouette_width(view, found.point, found.axis, reach_m=max(0.12, 3 * search))
    if seen is not None and not seen.touches_edge:
        found.pixel_m = view.pixel_size_m(seen.axis_depth_m)
        found.sensor_pixel_m = view.sensor_pixel_size_m(seen.axis_depth_m)
        found.depth_noise_mm = 1000 * seen.depth_noise_m
        found.edge_loss_px = float(np.mean(seen.edge_loss_px))
        edge_loss_m = 2 * config.sensor_edge_loss_px * found.sensor_pixel_m
        found.values["silhouette"] = seen.width_m + (edge_loss_m if view.mask_kind == "valid_depth" else 0.0)
        return edge_loss_m
    if not len(found.xy):
        return 0.0
    depth = float(np.linalg.norm(found.point - view.camera_centre))
    found.pixel_m = view.pixel_size_m(depth)
    found.sensor_pixel_m = view.sensor_pixel_size_m(depth)
    return 2 * config.sensor_edge_loss_px * found.sensor_pixel_m


def _measure_circle(found: _Slice, search: float, config: TrunkFitConfig) -> None:
    """The RANSAC circle of the slice (into ``found``), when its inliers cover ``min_arc_deg``.

    The circle is clean when its inliers lie within ``clean_rms_mm`` (RMS) of it, make up
    ``clean_inlier_fraction`` of the points near it (within ``clean_band_fraction`` of its
    radius) and pin its diameter down to ``junction_ratio`` at ``noise_sigmas`` standard errors:
    the points of a branch leaving at that height lie farther out and do not make an arc
    unclean; a noisy or flattened arc has points near the circle but off it; a short arc leaves
    the radius loose."""
    circle = _fit_slice(found.xy, search, config)
    if circle is None:
        return
    centre, radius, inliers, residuals = circle
    coverage = _arc_coverage_deg(found.xy[inliers] - centre)
    if coverage < config.min_arc_deg:
        return
    found.circle, found.coverage = circle, coverage
    found.inlier_fraction = float(inliers.mean())
    found.rms_mm = 1000 * float(np.sqrt(np.mean(residuals**2)))
    off = np.linalg.norm(found.xy - centre, axis=1) - radius
    near = np.abs(off) <= config.clean_band_fraction * radius
    found.standard_error_m = _diameter_standard_error(found.xy[inliers], centre, radius)
    # clean: the points on the circle, and an arc long enough to pin its diameter down to the
    # junction test's tolerance (a short arc of a clean surface does not)
    found.clean = bool(
        found.rms_mm <= config.clean_rms_mm
        and inliers.sum() >= config.clean_inlier_fraction * max(near.sum(), 1)
        and config.noise_sigmas * found.standard_error_m <= config.junction_ratio * 2 * radius
    )
    found.outside_fraction = float(
        np.mean((off > config.clean_band_fraction * radius) & (off <= config.junction_clearance_cm / 100))
    )
    found.values["circle"] = 2 * radius


def _diameter_standard_error(xy: np.ndarray, centre: np.ndarray, radius: float) -> float:
    """Standard error (m) of a least-squares circle's diameter fitted to ``xy`` (from the fit's
    covariance: the residual variance times the inverse of the Jacobian's normal matrix). An
    open arc pins its radius down less than a full ring of as many points."""
    offset = xy - centre
    distance = np.maximum(np.linalg.norm(offset, axis=1), 1e-12)
    jacobian = np.column_stack([-offset / distance[:, None], -np.ones(len(xy))])
    dof = len(xy) - 3
    if dof <= 0:
        return float("inf")
    variance = float(np.sum((distance - radius) ** 2)) / dof
    try:
        covariance = variance * np.linalg.inv(jacobian.T @ jacobian)
    except np.linalg.LinAlgError:
        return float("inf")
    return 2 * float(np.sqrt(max(covariance[2, 2], 0.0)))


def _check_silhouette_against_points(found: _Slice, config: TrunkFitConfig) -> None:
    """Where the camera saw the trunk's front (the slice holds about the points its silhouette
    would give), a mask run much narrower than those points (the line crossed a branch in
    front) or much wider (a branch leaving sideways) is not the trunk's: the silhouette is set
    aside; where it did not (a branch in front hides it), the points say nothing and the
    silhouette stands alone."""
    width, extent = found.values["silhouette"], found.values["extent"]
    thickness_px = config.slice_thickness_cm / 100 / found.pixel_m
    seen_front = len(found.xy) >= config.min_front_fraction * (width / found.pixel_m) * thickness_px
    if not seen_front:
        del found.values["extent"]
    elif width < config.silhouette_agreement[0] * found.raw_extent_m or width > config.silhouette_agreement[1] * extent:
        del found.values["silhouette"]
        found.silhouette_rejected_m = width


def _choose(slices: list[_Slice], config: TrunkFitConfig, with_view: bool) -> list[str]:
    """The estimator used at each height (see the module docstring), ``""`` where none applies.

    With a view: the silhouette, else a circle ringing the trunk, else the extent. Without one:
    a trusted circle (ringing the trunk, or a clean arc) where there is one; elsewhere the
    estimator whose profile agrees best with itself (:func:`_steadier_estimator`)."""
    if with_view:
        return [
            "silhouette"
            if "silhouette" in s.values
            else "circle"
            if "circle" in s.values and s.coverage >= config.full_ring_deg
            else "extent"
            if "extent" in s.values
            else ""
            for s in slices
        ]
    trusted = [_trusted_circle(s, config) for s in slices]
    others = [s for s, t in zip(slices, trusted, strict=True) if not t]
    steadier = _steadier_estimator(others) if others else "circle"
    return ["circle" if t else steadier if steadier in s.values else "" for s, t in zip(slices, trusted, strict=True)]


def _trusted_circle(found: _Slice, config: TrunkFitConfig) -> bool:
    """A circle that is the trunk's diameter whatever the other estimators say: one ringing the
    trunk (complete clouds, completed reconstructions) or a clean arc (a noise-free surface)."""
    return "circle" in found.values and (found.coverage >= config.full_ring_deg or found.clean)


def _steadier_estimator(slices: list[_Slice], *, min_heights: int = 3) -> str:
    """``"circle"`` or ``"extent"``: the one whose values along the heights scatter least about
    their own trend (relative robust scatter: a trunk's diameter changes smoothly with height,
    so the estimator that follows a smooth line measures it; one that jumps measures branches,
    occlusions and noise too). An estimator with values at fewer than ``min_heights`` heights
    loses to the other."""
    scatter = {}
    for name in ("circle", "extent"):
        measured = [s for s in slices if name in s.values]
        if len(measured) < min_heights:
            continue
        heights = np.array([s.height_m for s in measured])
        values = np.array([s.values[name] for s in measured])
        residual = values - np.polyval(_trend(heights, values), heights)
        scatter[name] = _robust_sigma(residual) / float(np.median(values))
    if not scatter:
        return "extent"
    return min(scatter, key=lambda name: scatter[name])


def _robust_sigma(residual: np.ndarray) -> float:
    """The standard deviation of residuals from their median absolute deviation (robust to a few outliers)."""
    return float(1.4826 * np.median(np.abs(residual - np.median(residual)))) if len(residual) else 0.0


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


def _set_aside(
    heights: np.ndarray, values: np.ndarray, slices: list[_Slice], skeleton: TreeSkeleton, height_m: float, config
) -> list[str]:
    """Why each height is set aside (``""``: clean; ``"no value"``: nothing measured), in this order.

    A branch across the trunk (the silhouette much wider than the points); the graft union (the
    lowest heights together swollen against those above the measuring height); a swelling (more
    than ``swelling_ratio`` above the level of the clean heights away from branches); then the
    heights that depart from the trend of the clean heights (:func:`_mark_departures`). A
    junction is set aside where it shows in the measurement, not for lying near a branch: on
    clean geometry a circle through the trunk's own arc is the trunk's, branch or not."""
    spoiled = ["" if np.isfinite(v) else "no value" for v in values]
    for k, found in enumerate(slices):
        rejected, extent = found.silhouette_rejected_m, found.values.get("extent", np.inf)
        if np.isfinite(rejected) and rejected > config.silhouette_agreement[1] * extent:
            spoiled[k] = "branch across"
    near_branch = _near_branches(heights, slices, skeleton, config)
    _mark_graft_union(heights, values, spoiled, height_m, config, among=~near_branch)
    clean = np.array([not why for why in spoiled])
    judged = clean & ~near_branch if (clean & ~near_branch).sum() >= 3 else np.isfinite(values)
    level = float(np.median(values[judged]))
    for swollen in np.flatnonzero(clean & (values > (1 + config.swelling_ratio) * level)):
        spoiled[swollen] = "junction" if near_branch[swollen] else "swelling"
    _mark_departures(heights, values, slices, spoiled, near_branch, config)
    # once the junctions have shown themselves, the clean heights near branches are the scion's too
    _mark_graft_union(heights, values, spoiled, height_m, config, among=np.ones(len(heights), bool))
    return spoiled


def _mark_departures(heights, values, slices: list[_Slice], spoiled: list[str], near_branch, config) -> None:
    """Set aside the clean heights that show a branch's or an occluder's mark.

    On a noise-free surface (clean circles at half the heights measured by a circle, and at
    least ``min_clean_heights``), a circle that is not clean has a branch's or an occluder's
    points on it: set aside. Near a branch, a value departing from the trunk's own level (the
    trend of the clean heights that no branch widens: :func:`_lower_trend`) by more than
    ``junction_ratio`` of it, and by more than ``noise_sigmas`` standard errors of a circle's
    own fit, shows the junction: set aside; one that follows the trunk is kept."""
    clean = np.array([not why for why in spoiled])
    scion = clean & (heights >= config.union_top_cm / 100)
    away = scion & ~near_branch
    if away.sum() >= 3:
        expected = np.polyval(_trend(heights[away], values[away]), heights)
    elif scion.sum() >= 2:
        expected = np.polyval(_lower_trend(heights[scion], values[scion]), heights)
    else:
        return
    by_circle = np.array([v == s.values.get("circle") for v, s in zip(values, slices, strict=True)])
    trusted = np.array([_trusted_circle(s, config) for s in slices]) & by_circle
    clean_surface = trusted.sum() >= max(config.min_clean_heights, 0.5 * (clean & by_circle).sum())
    for k in np.flatnonzero(clean):
        if clean_surface and by_circle[k] and not trusted[k]:
            spoiled[k] = "junction" if near_branch[k] else "unclean arc"
        elif near_branch[k]:
            error = slices[k].standard_error_m if by_circle[k] else 0.0
            if abs(values[k] - expected[k]) > max(config.junction_ratio * expected[k], config.noise_sigmas * error):
                spoiled[k] = "junction"


def _lower_trend(heights: np.ndarray, values: np.ndarray) -> np.ndarray:
    """A Theil-Sen line through the values at or below a first Theil-Sen line through all of them.

    A branch's base only widens the trunk: where most heights lie near branches, the trunk's
    own level is the lower envelope of the profile, not its middle."""
    first = _trend(heights, values)
    lower = values <= np.polyval(first, heights)
    return _trend(heights[lower], values[lower]) if lower.sum() >= 2 else first


def _near_branches(heights: np.ndarray, slices: list[_Slice], skeleton: TreeSkeleton, config) -> np.ndarray:
    """Boolean per height: a branch leaves the trunk there. Within ``junction_clearance_cm`` (plus
    the branch's radius) of a skeleton branch's attachment, and down to ``junction_below_cm``
    further below it (a branch leaving upwards widens the trunk below the point where the
    skeleton finds it); or, where the slice's circle is clean, ``junction_point_fraction`` of
    the slice's points lie just outside it (a branch the skeleton did not see: one hidden behind
    the trunk from a single side)."""
    windows = _junction_heights(skeleton, config)
    return np.array(
        [
            any(-reach - config.junction_below_cm / 100 <= h - at <= reach for at, reach in windows)
            or (found.clean and found.outside_fraction >= config.junction_point_fraction)
            for h, found in zip(heights, slices, strict=True)
        ]
    )


def _mark_graft_union(
    heights, values, spoiled: list[str], height_m: float, config: TrunkFitConfig, *, among: np.ndarray
) -> None:
    """The graft union: the clean heights (of those ``among``) below ``union_top_cm``, together
    more than ``swelling_ratio`` wider than those above the measuring height, are set aside
    where they are swollen."""
    clean = np.array([not s for s in spoiled]) & among
    low, high = clean & (heights < config.union_top_cm / 100), clean & (heights > height_m)
    if low.sum() < 2 or high.sum() < 2:
        return
    above = float(np.median(values[high]))
    if np.median(values[low]) > (1 + config.swelling_ratio) * above:
        for swollen in np.flatnonzero(low & (values > (1 + config.swelling_ratio / 2) * above)):
            spoiled[swollen] = "graft union"


def _union_top(heights: np.ndarray, spoiled: list[str]) -> float:
    """The highest height set aside as the graft union, -inf when there is none: the trunk below
    it is the rootstock."""
    swollen = [h for h, why in zip(heights, spoiled, strict=True) if why == "graft union"]
    return max(swollen) if swollen else -np.inf


def _diameter_at(
    heights: np.ndarray,
    values: np.ndarray,
    errors: np.ndarray,
    circles: np.ndarray,
    spoiled: list[str],
    height_m: float,
    config: TrunkFitConfig,
) -> tuple[float, np.ndarray, bool, float, str]:
    """The diameter at ``height_m`` from the clean heights: (diameter, heights used, interpolated,
    scatter, how in words).

    The median of the clean heights within ``band_cm`` when there are enough of them (one, or
    ``min_band_circles`` when they are all ``circles``) and their own standard errors (``errors``,
    m) are within ``junction_ratio`` of their values; otherwise the clean heights within ``interpolation_reach_cm`` (at least the nearest)
    give it: a line through them where they lie on both sides of the measuring height (clamped
    to their values), their median where they lie on one side only (no extrapolated slope) —
    across a junction, or more heights against a noisy surface's scatter. ``interpolated`` when
    no clean height lies within the band. The trunk is never read below a graft union when a
    clean height lies above it."""
    clean = np.array([not s for s in spoiled])
    in_band = np.abs(heights - height_m) <= config.band_cm / 100 + 1e-9
    direct = clean & in_band
    precise = direct.any() and np.median(errors[direct]) <= config.junction_ratio * np.median(values[direct])
    needed = config.min_band_circles if circles[direct].all() else 1
    if direct.sum() >= needed and precise:
        scatter = float(np.std(values[direct]) / np.sqrt(direct.sum()))
        how = f"median of {int(direct.sum())} clean heights within {config.band_cm:g} cm"
        return float(np.median(values[direct])), direct, False, scatter, how
    interpolated = not direct.any()
    pool = clean if clean.any() else np.isfinite(values)
    above_union = pool & (heights > _union_top(heights, spoiled))
    pool = above_union if above_union.any() else pool
    distance = np.abs(heights - height_m)
    used = pool & (distance <= max(config.interpolation_reach_cm / 100, np.min(distance[pool]) + 1e-9))
    both_sides = (heights[used] < height_m).any() and (heights[used] > height_m).any()
    if both_sides and used.sum() >= 3:
        line = _trend(heights[used], values[used])
        diameter = float(np.clip(np.polyval(line, height_m), values[used].min(), values[used].max()))
        residual = values[used] - np.polyval(line, heights[used])
        how = "a line through"
    else:
        diameter = float(np.median(values[used]))
        residual = values[used] - diameter
        how = "the median of"
    span = f"{100 * heights[used].min():g}-{100 * heights[used].max():g} cm"
    how = f"{'interpolated' if interpolated else 'read'} by {how} {int(used.sum())} clean heights at {span}"
    # across a gap the value there may differ from the line (a prediction); on a noisy surface
    # the line is the mean of its heights
    spread = np.sqrt(1 + 1 / used.sum()) if interpolated else np.sqrt(1 / used.sum())
    scatter = float(np.std(residual) * spread) if used.sum() > 1 else 0.0
    return diameter, used, interpolated, scatter, how


def _uncertainty(
    slices: list[_Slice], used: np.ndarray, estimator: str, diameter: float, scatter: float, view, config
) -> tuple[float, float]:
    """One standard deviation of the diameter (m) and the silhouette - extent difference there (m).

    In quadrature: the scatter of the heights used, the mask's edge error at the trunk's pixel
    size (silhouette; the sensor's edge loss for a single view's extent), half the
    silhouette-extent disagreement (unless a circle measured it) and the depth noise across the
    trunk relative to its depth (silhouette)."""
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
    return float(np.sqrt(np.sum(np.square(parts)))), difference


def _profile(heights, values, chosen, slices, spoiled) -> tuple[ProfilePoint, ...]:
    """Every height of the profile, as kept in ``traits.json``."""
    return tuple(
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
            spoiled="" if why == "no value" else why,
        )
        for h, v, c, s, why in zip(heights, values, chosen, slices, spoiled, strict=True)
    )


def _shown_slice(shown: _Slice, diameter: float) -> dict:
    """The slice drawn for the measuring height: its circle, points and inliers (TrunkFit fields)."""
    if shown.circle is None:
        return {
            "centre_m": np.asarray(shown.point),
            "slice_diameter_cm": 100 * diameter,
            "slice_xy_m": shown.xy,
            "inliers": np.zeros(len(shown.xy), bool),
            "arc_coverage_deg": 0.0,
            "rms_residual_mm": float("nan"),
        }
    centre2d, radius, inliers, residuals = shown.circle
    return {
        "centre_m": np.asarray(shown.point + centre2d @ shown.basis),
        "slice_diameter_cm": 200 * radius,
        "slice_xy_m": shown.xy - centre2d,
        "inliers": inliers,
        "arc_coverage_deg": float(shown.coverage),
        "rms_residual_mm": 1000 * float(np.sqrt(np.mean(residuals**2))),
    }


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
        Measuring height above the trunk base (m).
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
    heights, slices = _profile_slices(points, skeleton, height_m, view, config)
    chosen = _choose(slices, config, view is not None)
    values = np.array([s.values[c] if c else np.nan for s, c in zip(slices, chosen, strict=True)])
    if not np.isfinite(values).any():
        raise DatrInputError(
            f"no height between {config.profile_from_cm:g} and {config.profile_to_cm:g} cm gives a trunk diameter"
        )
    spoiled = _set_aside(heights, values, slices, skeleton, height_m, config)
    circles = np.array([c == "circle" for c in chosen])
    errors = np.array([s.standard_error_m if c else 0.0 for s, c in zip(slices, circles, strict=True)])
    diameter, used, interpolated, scatter, how = _diameter_at(
        heights, values, errors, circles, spoiled, height_m, config
    )
    estimators = [chosen[k] for k in np.flatnonzero(used)]
    estimator = max(set(estimators), key=estimators.count)
    uncertainty, difference = _uncertainty(slices, used, estimator, diameter, scatter, view, config)
    in_band = np.abs(heights - height_m) <= config.band_cm / 100 + 1e-9
    how = f"{how} of {100 * height_m:g} cm, by {estimator}"
    shown = slices[int(np.argmin(np.abs(heights - height_m)))]
    return TrunkFit(
        diameter_cm=100 * diameter,
        uncertainty_cm=100 * uncertainty,
        estimator=estimator,
        interpolated=interpolated,
        junction_near=bool(any(why not in ("", "no value") and b for why, b in zip(spoiled, in_band, strict=True))),
        silhouette_3d_difference_cm=100 * difference,
        profile=_profile(heights, values, chosen, slices, spoiled),
        height_m=float(height_m),
        axis=shown.axis,
        basis=shown.basis,
        method=how,
        **_shown_slice(shown, diameter),
    )


def _profile_slices(
    points: np.ndarray, skeleton: TreeSkeleton, height_m: float, view: CameraView | None, config: TrunkFitConfig
) -> tuple[np.ndarray, list[_Slice]]:
    """The heights of the profile (those the trunk reaches, and the measuring height) and their slices."""
    trunk_axis_line(skeleton, height_m, span_m=config.axis_span_cm / 100)  # the trunk must reach the height
    trunk_z = skeleton.positions_m[skeleton.branch_nodes(TRUNK_BRANCH_ID), 2]
    top = trunk_z.max() - trunk_z[0]
    heights = (
        np.arange(config.profile_from_cm, config.profile_to_cm + config.profile_step_cm / 2, config.profile_step_cm)
        / 100
    )
    heights = np.union1d(heights[heights <= top], [height_m])
    centreline = trunk_centreline(
        points, skeleton, top_m=config.profile_to_cm / 100 + config.axis_span_cm / 100, span_m=config.axis_span_cm / 100
    )
    near = _near_slices(points, skeleton, heights, config, centreline)
    return heights, [_measure_slice(near, skeleton, float(h), view, config, centreline) for h in heights]
