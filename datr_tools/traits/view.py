"""What one camera saw of a tree, for single-view traits: the silhouette and its depth.

From one view the camera measures a stem's *width* well (a pixel is about 1.1 mm at 1.4 m) and
the depth of its front surface poorly (stereo noise of millimetres to centimetres, no depth at
all on the outer pixels of each edge). :class:`CameraView` carries the image evidence into trait
extraction: the tree's mask, the depth image, the camera and where the camera sits relative to
the points being measured; :func:`silhouette_width` reads a stem's width across its axis from
the mask.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera, sensor_scale, transform_points

# What the mask's edges are: a segmentation follows the stem's outline; a valid-depth mask (the
# pixels of a stereo cloud) stops short of it by the pixels whose match failed at each edge.
MASK_KINDS = ("segmentation", "valid_depth")


@dataclass(frozen=True)
class CameraView:
    """The image evidence of a single-view capture.

    Attributes
    ----------
    mask : ndarray of bool, shape (H, W)
        The tree's pixels.
    camera : Camera
        Intrinsics of the mask's image.
    depth_m : ndarray, shape (H, W), float32
        Depth along the optical axis in metres, NaN where invalid.
    camera_to_points : ndarray, shape (4, 4)
        Rigid transform from the camera frame to the frame of the points being measured.
    mask_kind : {"segmentation", "valid_depth"}
        ``"segmentation"`` when the mask follows the outline (DATR's alpha, the masking stage);
        ``"valid_depth"`` when it is only the pixels that have a depth, so that widths read
        short by the sensor's edge loss.
    frame_known : bool
        The image is the camera's whole frame, so that a mask reaching its top edge means a
        tree cut by the frame (False for an image rebuilt from a cloud alone).
    """

    mask: np.ndarray
    camera: Camera
    depth_m: np.ndarray
    camera_to_points: np.ndarray
    mask_kind: str = "segmentation"
    frame_known: bool = True

    def __post_init__(self):
        mask = np.asarray(self.mask, dtype=bool)
        depth = np.asarray(self.depth_m, dtype=np.float32)
        if mask.shape != self.camera.shape or depth.shape != self.camera.shape:
            raise DatrInputError(
                f"view: mask {mask.shape} and depth {depth.shape} must match the camera {self.camera.shape}"
            )
        if self.mask_kind not in MASK_KINDS:
            raise DatrInputError(f"view: mask_kind must be one of {', '.join(MASK_KINDS)}, got {self.mask_kind!r}")
        transform = np.asarray(self.camera_to_points, dtype=np.float64)
        if transform.shape != (4, 4) or not np.all(np.isfinite(transform)):
            raise DatrInputError("view: camera_to_points must be a finite 4x4 transform")
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "depth_m", depth)
        object.__setattr__(self, "camera_to_points", transform)

    def moved(self, points_to_new: np.ndarray) -> CameraView:
        """The same view for points moved by the rigid transform ``points_to_new`` (4x4)."""
        return CameraView(
            self.mask,
            self.camera,
            self.depth_m,
            np.asarray(points_to_new) @ self.camera_to_points,
            self.mask_kind,
            self.frame_known,
        )

    @property
    def points_to_camera(self) -> np.ndarray:
        return np.linalg.inv(self.camera_to_points)

    @property
    def camera_centre(self) -> np.ndarray:
        """The camera's centre in the points' frame, shape (3,)."""
        return self.camera_to_points[:3, 3].copy()

    def top_margin_px(self) -> int:
        """Rows between the image's top edge and the mask's highest pixel (0: the mask touches it)."""
        rows = np.flatnonzero(self.mask.any(axis=1))
        return int(rows[0]) if len(rows) else self.camera.height

    def pixel_size_m(self, depth_m: float) -> float:
        """Size of one pixel (metres) on a surface ``depth_m`` from the camera."""
        return float(depth_m) / float(np.sqrt(self.camera.fx * self.camera.fy))

    def sensor_pixel_size_m(self, depth_m: float) -> float:
        """Size of one pixel of the full 1920x1200 sensor (metres) at ``depth_m``: the unit of the
        stereo matcher's edge loss, whatever the image's resolution (an image rebuilt from a cloud
        is taken at full resolution)."""
        return self.pixel_size_m(depth_m) * (sensor_scale(self.camera.shape) if self.frame_known else 1.0)


def _axis_rotations() -> list[np.ndarray]:
    """The 24 rotations that map coordinate axes onto coordinate axes (identity first)."""
    import itertools

    rotations = []
    for order in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            rotation = np.zeros((3, 3))
            rotation[range(3), order] = signs
            if np.linalg.det(rotation) > 0:
                rotations.append(rotation)
    return sorted(rotations, key=lambda r: -np.trace(r))


LATTICE_SAMPLE_POINTS = 100_000


def view_from_cloud(points_m: np.ndarray, *, mask: np.ndarray | None = None, margin_px: int = 8) -> CameraView | None:
    """The camera view of a stereo cloud that is a back-projected depth map (a ZED cloud as
    written, or turned by a multiple of 90 degrees about its axes), or None for any other cloud.

    The intrinsics come from the cloud's pixel lattice (:func:`datr_tools.io.frames.lattice_intrinsics`).
    With ``mask`` (the frame's own tree mask, e.g. the alpha of DATR's colour frame) the view
    has that segmentation and the camera's frame; without it, the image is rebuilt from the
    points (``mask_kind="valid_depth"``, ``frame_known=False``).

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        The cloud in metres, in the frame the traits will be measured in.
    mask : ndarray of bool, shape (H, W), optional
    margin_px : int
        Border around a rebuilt image.
    """
    from datr_tools.io.intrinsics import lattice_axis, lattice_intrinsics
    from datr_tools.io.zed_cloud import cloud_to_depth

    points = np.asarray(points_m, dtype=np.float64)
    if len(points) >= 2 * LATTICE_SAMPLE_POINTS:
        # a cloud whose evenly spread sample is no depth map is none (a TLS scan: seconds saved)
        sample = points[:: len(points) // LATTICE_SAMPLE_POINTS]
        if view_from_cloud(sample, mask=mask, margin_px=margin_px) is None:
            return None
    in_front_of: dict[tuple[int, int], np.ndarray] = {}  # 24 rotations, 6 optical axes (axis, sign)
    for rotation in _axis_rotations():
        # rotation maps camera axes to the cloud's; a depth map lies in front of its camera
        axis = int(np.flatnonzero(rotation[:, 2])[0])
        sign = int(rotation[axis, 2])
        if (axis, sign) not in in_front_of:
            in_front_of[axis, sign] = sign * points[:, axis] > 0
        in_front = in_front_of[axis, sign]
        if np.mean(in_front) < 0.999:
            continue
        camera_points = points[in_front] @ rotation
        transform = np.eye(4)
        transform[:3, :3] = rotation
        if mask is not None:
            fit = lattice_intrinsics(camera_points, mask)
            if fit is None or fit.inside_fraction < 0.99:
                continue
            camera = fit.camera
            return CameraView(mask, camera, cloud_to_depth(camera_points, camera), transform)
        ratios = camera_points[:, :2] / camera_points[:, 2:3]
        x_axis, y_axis = (lattice_axis(ratios[:, k], 0.01) for k in (0, 1))
        if x_axis is None or y_axis is None:
            continue
        axes = [x_axis, y_axis]
        pixels = [np.rint(f * ratios[:, k] + offset) for k, (f, offset) in enumerate(axes)]
        lows = [float(p.min()) for p in pixels]
        size = [int(p.max() - low) + 1 + 2 * margin_px for p, low in zip(pixels, lows, strict=True)]
        camera = Camera(
            fx=axes[0][0],
            fy=axes[1][0],
            cx=axes[0][1] - lows[0] + margin_px,
            cy=axes[1][1] - lows[1] + margin_px,
            width=size[0],
            height=size[1],
        )
        depth = cloud_to_depth(camera_points, camera)
        return CameraView(np.isfinite(depth), camera, depth, transform, mask_kind="valid_depth", frame_known=False)
    return None


def strays_behind(
    points_m: np.ndarray, view: CameraView, *, jump_m: float = 0.05, block_px: float = 16.0, min_behind: float = 0.7
) -> np.ndarray:
    """Boolean (N,): the strays of a single stereo view among ``points_m`` (the view's points frame);
    see :func:`datr_tools.geometry.trunk_axis.strays_behind`."""
    from datr_tools.geometry.trunk_axis import strays_behind as behind

    local = transform_points(view.points_to_camera, np.asarray(points_m, dtype=np.float64))
    scale = sensor_scale(view.camera.shape) if view.frame_known else 1.0
    return behind(local, view.camera, sensor_scale=scale, jump_m=jump_m, block_px=block_px, min_behind=min_behind)


@dataclass(frozen=True)
class SilhouetteWidth:
    """A stem's width read from the mask across its axis at one point.

    Attributes
    ----------
    width_m : float
        The stem's diameter seen (metres): the distances of the two edge rays from its axis; for
        a ``valid_depth`` mask, before any edge-loss correction.
    width_px : float
        The same in pixels.
    axis_depth_m : float
        Depth of the stem's axis used for the conversion (front-surface depth + half the width).
    depth_noise_m : float
        Standard deviation of the valid depths across the stem about a quadratic (NaN when
        fewer than 6 are valid).
    edge_loss_px : tuple of float
        Pixels without depth inside the run at each end.
    touches_edge : bool
        The run reaches the end of the sampled line or the image border (the width is a bound).
    """

    width_m: float
    width_px: float
    axis_depth_m: float
    depth_noise_m: float
    edge_loss_px: tuple[float, float]
    touches_edge: bool


def _project(camera: Camera, point: np.ndarray) -> np.ndarray:
    return np.array([camera.fx * point[0] / point[2] + camera.cx, camera.fy * point[1] / point[2] + camera.cy])


def silhouette_width(
    view: CameraView,
    centre: np.ndarray,
    axis: np.ndarray,
    *,
    reach_m: float = 0.12,
    step_px: float = 0.25,
    band_px: int = 2,
    max_gap_px: float = 1.0,
    own_depth_m: float = 0.05,
) -> SilhouetteWidth | None:
    """The width of the mask across a stem at one point of its axis.

    The axis point and direction (in the view's points frame) are projected into the image; the
    mask is sampled along the image normal of the axis through that point (``2 * band_px + 1``
    parallel lines one pixel apart along the axis, median taken), and the run of mask pixels
    holding the axis point (gaps up to ``max_gap_px`` bridged) gives the edges. The depth of the
    axis is the median of the valid depths inside the run within ``own_depth_m`` of the axis
    point's (a branch crossing in front is nearer) plus half the width (the camera sees the front
    surface); the edges are rays tangent to the stem, and its diameter is the sum of their
    distances from the axis at that depth (exact for a cylinder, off the optical axis too).

    Parameters
    ----------
    view : CameraView
    centre : ndarray, shape (3,)
        A point on the stem's axis (metres, the view's points frame).
    axis : ndarray, shape (3,)
        The stem's direction there.
    reach_m : float
        Half-length of the sampled line, metres at the axis depth.

    Returns
    -------
    SilhouetteWidth or None
        None when the point is behind the camera or outside the image, or no mask run holds it.
    """
    camera = view.camera
    to_camera = view.points_to_camera
    centre_c = transform_points(to_camera, np.asarray(centre, dtype=np.float64)[None])[0]
    if centre_c[2] <= 0:
        return None
    direction_c = to_camera[:3, :3] @ (np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis))
    centre_px = _project(camera, centre_c)
    ahead = centre_c + 0.05 * direction_c
    if ahead[2] <= 0:
        return None
    along = _project(camera, ahead) - centre_px
    if np.linalg.norm(along) < 1e-6:
        return None  # the stem points at the camera: no width across it in the image
    along /= np.linalg.norm(along)
    normal = np.array([-along[1], along[0]])
    reach_px = reach_m / view.pixel_size_m(centre_c[2])
    t = np.arange(-reach_px, reach_px + step_px / 2, step_px)
    height, width = camera.shape
    runs, depths, touches = [], [], False
    for shift in range(-band_px, band_px + 1):
        line = centre_px + shift * along + t[:, None] * normal
        cols, rows = np.rint(line[:, 0]).astype(np.int64), np.rint(line[:, 1]).astype(np.int64)
        inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
        on = np.zeros(len(t), bool)
        on[inside] = view.mask[rows[inside], cols[inside]]
        run = _run_at_centre(on, int(np.argmin(np.abs(t))), int(round(max_gap_px / step_px)))
        if run is None:
            continue
        start, stop = run
        touches |= start == 0 or stop == len(t) - 1 or not inside[start] or not inside[stop]
        runs.append((t[start], t[stop]))
        depths.append(_depths_along(view.depth_m, rows[start : stop + 1], cols[start : stop + 1], t[start : stop + 1]))
    if not runs:
        return None
    width_px = float(np.median([stop - start + step_px for start, stop in runs]))
    valid = [d for d in depths if len(d[1])]
    # the stem's own front: depths near the axis point's (a branch crossing in front of the stem
    # lies in the run too, nearer)
    own = np.concatenate([d[1] for d in valid]) if valid else np.zeros(0)
    own = own[np.abs(own - centre_c[2]) <= own_depth_m]
    front = float(np.median(own)) if len(own) else float(centre_c[2])
    axis_depth = front + 0.5 * width_px * view.pixel_size_m(front)
    # the silhouette's two edges are rays tangent to the stem: the diameter is the sum of their
    # distances from its axis (off the optical axis a stem looks wider in pixels than D f / z)
    edges = [np.median([start for start, _ in runs]) - step_px / 2, np.median([stop for _, stop in runs]) + step_px / 2]
    axis_point = centre_c * axis_depth / centre_c[2]
    width_m = sum(_ray_to_line(camera, centre_px + t * normal, axis_point, direction_c) for t in edges)
    noise = [_quadratic_residual(d[0], d[1]) for d in valid if len(d[1]) >= 6]
    noise = [n for n in noise if np.isfinite(n)]
    losses = [d[2] for d in valid if np.all(np.isfinite(d[2]))] or [(np.nan, np.nan)]
    return SilhouetteWidth(
        width_m=float(width_m),
        width_px=width_px,
        axis_depth_m=axis_depth,
        depth_noise_m=float(np.median(noise)) if noise else float("nan"),
        edge_loss_px=(float(np.median([loss[0] for loss in losses])), float(np.median([loss[1] for loss in losses]))),
        touches_edge=bool(touches),
    )


def _ray_to_line(camera: Camera, pixel: np.ndarray, point: np.ndarray, direction: np.ndarray) -> float:
    """Distance (metres) between the camera ray through ``pixel`` (u, v) and the line through
    ``point`` along ``direction`` (camera frame)."""
    ray = np.array([(pixel[0] - camera.cx) / camera.fx, (pixel[1] - camera.cy) / camera.fy, 1.0])
    normal = np.cross(ray, direction)
    norm = np.linalg.norm(normal)
    if norm < 1e-12:
        return float(np.linalg.norm(np.cross(point, ray)) / np.linalg.norm(ray))
    return float(abs(point @ normal) / norm)


def _run_at_centre(on: np.ndarray, centre: int, max_gap: int) -> tuple[int, int] | None:
    """First and last index of the run of True holding ``centre`` (or the run nearest it within
    ``4 * max_gap`` samples), bridging gaps of at most ``max_gap`` samples."""
    if not on.any():
        return None
    indices = np.flatnonzero(on)
    nearest = int(indices[np.argmin(np.abs(indices - centre))])
    if abs(nearest - centre) > max(4 * max_gap, 4):
        return None
    breaks = np.flatnonzero(np.diff(indices) > max_gap + 1)
    starts = np.concatenate([[0], breaks + 1])
    stops = np.concatenate([breaks, [len(indices) - 1]])
    k = int(np.searchsorted(stops, np.searchsorted(indices, nearest)))
    return int(indices[starts[k]]), int(indices[stops[k]])


def _depths_along(depth: np.ndarray, rows: np.ndarray, cols: np.ndarray, t: np.ndarray):
    """(positions, valid depths, (pixels without depth at the start, at the end)) along a run."""
    values = depth[rows, cols]
    valid = np.isfinite(values)
    if not valid.any():
        return t[:0], values[:0], (np.nan, np.nan)
    first, last = np.flatnonzero(valid)[[0, -1]]
    return t[valid], values[valid].astype(np.float64), (float(t[first] - t[0]), float(t[-1] - t[last]))


def _quadratic_residual(position: np.ndarray, depth: np.ndarray) -> float:
    """Standard deviation of depths about a quadratic in position (the stem's curved front)."""
    # samples 0.25 px apart repeat pixels: one value per distinct depth position
    _, unique = np.unique(np.round(position), return_index=True)
    position, depth = position[unique], depth[unique]
    if len(depth) < 6:
        return float("nan")
    coefficients = np.polyfit(position, depth, 2)
    residual = depth - np.polyval(coefficients, position)
    # robust spread: a flying pixel at an edge is not the surface's noise
    keep = (
        np.abs(residual - np.median(residual)) <= 3 * 1.4826 * np.median(np.abs(residual - np.median(residual))) + 1e-6
    )
    if keep.sum() >= 6 and not keep.all():
        coefficients = np.polyfit(position[keep], depth[keep], 2)
        residual = depth[keep] - np.polyval(coefficients, position[keep])
    return float(np.std(residual, ddof=3))
