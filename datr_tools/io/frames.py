"""Reading field frames: RGB (with an optional alpha mask), metric depth, camera and ZED clouds.

A frame becomes one :class:`Capture`, the input of the masking stage. The readers accept

- RGB: 8- or 16-bit PNG/JPG, grey, RGB or RGBA. In DATR's released frames the alpha channel is
  the tree mask (255 = tree); an alpha channel that is not fully opaque is returned as a mask.
- Depth: 16-bit PNG (``depth_scale`` metres per unit: the camera JSON's, else 0.001, i.e.
  millimetres), float NPY in metres, EXR (float metres) when the installed OpenCV can read EXR.
  0, NaN, inf and negative values are invalid. In memory, depth is float32 metres with NaN
  for invalid pixels (so that no comparison ever mistakes an invalid pixel for a near one).
- Camera: the camera JSON of ``datr synth`` (:meth:`datr_tools.io.camera.Camera.load`). A frame
  without one gets the nominal ZED X Mini 4 mm intrinsics (:func:`datr_tools.io.camera.zed_x_mini_4mm`)
  when its size is a ZED X Mini size; when it also has a ZED cloud and an alpha mask, the
  intrinsics are read from the cloud's pixel lattice (:func:`lattice_intrinsics`: exact for a
  back-projected depth map, as DATR's released clouds are) or, for a cloud that is not on a
  lattice, fitted so that it projects onto the mask (:func:`fit_intrinsics_to_mask`), because
  DATR's released clouds do not follow the nominal focal length and principal point.
- ZED clouds (PLY, camera frame) in metres or millimetres: a declared unit (argument, or a PLY
  header comment ``comment unit mm``) or the rule of :func:`infer_cloud_unit`; the unit used and
  why is reported in :attr:`Capture.notes`.
- A frame with no depth image but a ZED cloud uses the cloud, projected through the camera
  (nearest point per pixel), as its (sparse) depth.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import ZED_X_MINI_SENSOR_PX, Camera, sensor_scale, zed_x_mini_4mm
from datr_tools.io.targets import TargetHint

RGB_SUFFIXES = (".png", ".jpg", ".jpeg")
DEPTH_SUFFIXES = (".png", ".npy", ".exr")
CLOUD_UNITS_M = {"m": 1.0, "mm": 0.001}
_UNIT_ALIASES = {
    "m": "m",
    "meter": "m",
    "meters": "m",
    "metre": "m",
    "metres": "m",
    "mm": "mm",
    "millimeter": "mm",
    "millimeters": "mm",
    "millimetre": "mm",
    "millimetres": "mm",
}
# Median depth of a ZED X Mini cloud: the camera ranges 0.1-15 m, so a median up to 25 units is
# metres and one of 100 units or more is millimetres (10 cm); between the two, nobody can tell.
CLOUD_MAX_MEDIAN_DEPTH_M = 25.0
CLOUD_MIN_MEDIAN_DEPTH_MM = 100.0


@dataclass(frozen=True)
class ZedCloud:
    """A ZED point cloud in the camera frame, converted to metres.

    Attributes
    ----------
    points_m : ndarray, shape (N, 3), float64
        Finite points with positive depth, metres, OpenCV camera axes.
    unit : str
        Unit of the file, ``"m"`` or ``"mm"``.
    unit_reason : str
        How the unit was decided (declared, or the inference rule and the median depth seen).
    path : Path
    """

    points_m: np.ndarray
    unit: str
    unit_reason: str
    path: Path


@dataclass(frozen=True)
class IntrinsicsFit:
    """Intrinsics fitted so that a cloud projects onto a mask (:func:`fit_intrinsics_to_mask`).

    Attributes
    ----------
    camera : Camera
        The fitted camera (square pixels not assumed: fx and fy are fitted separately).
    inside_fraction : float
        Fraction of the projected points that fall inside the mask.
    mask_coverage : float
        Fraction of mask pixels within 1 px of a projected point.
    """

    camera: Camera
    inside_fraction: float
    mask_coverage: float


@dataclass(frozen=True)
class Capture:
    """One field frame, ready for masking.

    Attributes
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
        Colour image, RGB channel order.
    depth_m : ndarray, shape (H, W), float32
        Depth along the optical axis in metres, NaN where invalid.
    camera : Camera
        Intrinsics (and pose, identity unless the frame came with one) of the RGB image.
    cloud_m : ndarray, shape (N, 3), float64, optional
        The ZED cloud of the frame, camera frame, metres.
    prior_mask : ndarray of bool, shape (H, W), optional
        A mask that came with the frame (the alpha channel of DATR's released RGBA images).
    sources : mapping of str to Path
        The files read (``rgb``, ``depth``, ``camera``, ``cloud``).
    depth_source : str
        ``"depth"`` (a depth image) or ``"cloud"`` (the ZED cloud projected: sparse).
    notes : tuple of str
        Decisions the reader took that a user should know (nominal intrinsics, inferred units).
    target_hint : TargetHint, optional
        Which tree the frame is of, from a ``target.json`` beside it (:mod:`datr_tools.io.targets`).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    camera: Camera
    cloud_m: np.ndarray | None = None
    prior_mask: np.ndarray | None = None
    sources: Mapping[str, Path] = field(default_factory=dict)
    depth_source: str = "depth"
    notes: tuple[str, ...] = ()
    target_hint: TargetHint | None = None

    def __post_init__(self):
        rgb = _read_only(np.asarray(self.rgb))
        depth = _read_only(np.asarray(self.depth_m, dtype=np.float32))
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise DatrInputError(f"capture rgb must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if depth.shape != rgb.shape[:2]:
            raise DatrInputError(f"capture depth has shape {depth.shape}, rgb has {rgb.shape[:2]}")
        if self.camera.shape != rgb.shape[:2]:
            raise DatrInputError(
                f"camera is {self.camera.width}x{self.camera.height}, rgb is {rgb.shape[1]}x{rgb.shape[0]}"
            )
        object.__setattr__(self, "rgb", rgb)
        object.__setattr__(self, "depth_m", depth)
        if self.prior_mask is not None:
            prior = _read_only(np.asarray(self.prior_mask, dtype=bool))
            if prior.shape != rgb.shape[:2]:
                raise DatrInputError(f"capture prior mask has shape {prior.shape}, rgb has {rgb.shape[:2]}")
            object.__setattr__(self, "prior_mask", prior)
        if self.cloud_m is not None:
            object.__setattr__(self, "cloud_m", _read_only(np.asarray(self.cloud_m, dtype=np.float64).reshape(-1, 3)))
        object.__setattr__(self, "sources", {key: Path(value) for key, value in dict(self.sources).items()})
        object.__setattr__(self, "notes", tuple(self.notes))

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape as (rows, columns)."""
        return self.rgb.shape[:2]

    @property
    def valid_depth(self) -> np.ndarray:
        """Boolean (H, W): pixels with a valid depth."""
        return np.isfinite(self.depth_m)


def _read_only(array: np.ndarray) -> np.ndarray:
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array


def _existing_file(path: str | Path, what: str) -> Path:
    path = Path(path)
    if path.is_dir():
        raise DatrInputError(f"is a folder, not a {what} file", path)
    if not path.is_file():
        raise DatrInputError(f"{what} file not found", path)
    return path


# Images larger than this are refused before decoding (a 24000x24000 PNG takes 3.4 GB and
# 80 s to decode); the ZED X Mini's frames are 2.3 megapixels.
MAX_IMAGE_PIXELS = 100_000_000


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) from an image file's header without decoding it (PNG, JPEG), or None."""
    import struct

    with open(path, "rb") as handle:
        head = handle.read(32)
        if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
            return struct.unpack(">II", head[16:24])
        if head[:2] != b"\xff\xd8":
            return None
        handle.seek(2)
        for _ in range(1000):  # JPEG: walk the segments to the first start-of-frame marker
            marker = handle.read(4)
            if len(marker) < 4 or marker[0] != 0xFF:
                return None
            length = struct.unpack(">H", marker[2:4])[0]
            if 0xC0 <= marker[1] <= 0xCF and marker[1] not in (0xC4, 0xC8, 0xCC):
                frame = handle.read(5)
                if len(frame) < 5:
                    return None
                height, width = struct.unpack(">HH", frame[1:5])
                return width, height
            handle.seek(length - 2, 1)
    return None


def _imread(path: Path, what: str) -> np.ndarray:
    import cv2

    try:
        size = image_size(path)
    except OSError as error:
        raise DatrInputError(f"cannot read the {what} image ({error})", path) from None
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        raise DatrInputError(
            f"the {what} image is {size[0]}x{size[1]} px ({size[0] * size[1] / 1e6:.0f} megapixels), "
            f"more than the {MAX_IMAGE_PIXELS / 1e6:.0f} megapixels accepted",
            path,
        )
    if size is not None and 0 in size:
        raise DatrInputError(f"the {what} image header declares a size of {size[0]}x{size[1]} px", path)
    decoder_error = ""
    with _captured_stderr() as captured:
        try:
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        except cv2.error as error:
            image, decoder_error = None, str(error)
    if image is None:
        said = "; ".join(line.strip() for line in [*captured.text.splitlines(), decoder_error] if line.strip())
        raise DatrInputError(
            f"cannot read the {what} image ({said[:300] or 'not an image OpenCV can decode'})", path
        ) from None
    if captured.text:  # a decoder's warnings about an image it did decode still reach stderr
        sys.stderr.write(captured.text)
    return image


@dataclass
class _Captured:
    text: str = ""


_STDERR_LOCK = threading.Lock()


@contextlib.contextmanager
def _captured_stderr() -> Iterator[_Captured]:
    """Catch what C libraries write to the process's standard error (``libpng error: ...``)
    inside the block; the text is in the yielded object's ``text`` afterwards."""
    captured = _Captured()
    sys.stderr.flush()
    with _STDERR_LOCK, tempfile.TemporaryFile() as capture:
        saved = os.dup(2)
        os.dup2(capture.fileno(), 2)
        try:
            yield captured
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            capture.seek(0)
            captured.text = capture.read().decode("utf-8", "replace")


def read_rgb(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a colour image and its alpha mask.

    Parameters
    ----------
    path : str or Path
        PNG or JPG; grey, RGB or RGBA; 8 or 16 bit.

    Returns
    -------
    rgb : ndarray, shape (H, W, 3), uint8
        RGB channel order.
    alpha_mask : ndarray of bool, shape (H, W), or None
        ``alpha > 127`` when the image has an alpha channel that is not fully opaque, else None.
    """
    path = _existing_file(path, "RGB")
    if path.suffix.lower() not in RGB_SUFFIXES:
        raise DatrInputError(f"RGB must be one of {', '.join(RGB_SUFFIXES)}, got '{path.suffix}'", path)
    image = _imread(path, "RGB")
    if image.dtype == np.uint16:
        image = (image // 257).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise DatrInputError(f"RGB must be 8- or 16-bit, got {image.dtype}", path)
    if image.ndim == 2:
        image = image[:, :, None]
    channels = image.shape[2]
    alpha_mask = None
    if channels == 4:
        alpha = image[:, :, 3]
        if alpha.min() < 255:
            alpha_mask = alpha > 127
        bgr = image[:, :, :3]
    elif channels == 3:
        bgr = image
    elif channels == 1:
        bgr = np.repeat(image, 3, axis=2)
    else:
        raise DatrInputError(f"RGB has {channels} channels; expected 1, 3 or 4", path)
    return np.ascontiguousarray(bgr[:, :, ::-1]), alpha_mask


def read_depth(path: str | Path, *, depth_scale_m: float = 0.001) -> np.ndarray:
    """Read a depth image as float32 metres with NaN for invalid pixels.

    Parameters
    ----------
    path : str or Path
        ``.png`` (16-bit unsigned integers), ``.npy`` (floating point, metres) or ``.exr``
        (floating point, metres; needs an OpenCV build with OpenEXR).
    depth_scale_m : float
        Metres per unit of a PNG (0.001: millimetres). Ignored for NPY and EXR, which are metres.

    Returns
    -------
    depth_m : ndarray, shape (H, W), float32
        0, NaN, inf and negative values become NaN.

    Raises
    ------
    DatrInputError
        Missing or unreadable file, an unknown format or unit (8-bit PNG, integer NPY), a
        multi-channel image, or no valid pixel at all.
    """
    path = _existing_file(path, "depth")
    suffix = path.suffix.lower()
    if suffix == ".png":
        raw = _imread(path, "depth")
        if raw.dtype != np.uint16:
            raise DatrInputError(
                f"depth PNG must be 16-bit (units of {depth_scale_m} m); got {raw.dtype}, whose unit is unknown", path
            )
        depth = raw.astype(np.float32) * np.float32(depth_scale_m)
    elif suffix == ".npy":
        try:
            raw = np.load(path, allow_pickle=False)
        except Exception as error:  # a corrupt header, a truncated or empty body, pickled objects
            raise DatrInputError(f"cannot read the depth NPY ({type(error).__name__}: {error})", path) from None
        if not isinstance(raw, np.ndarray):
            raise DatrInputError("the depth NPY holds an archive, not one array", path)
        if not np.issubdtype(raw.dtype, np.floating):
            raise DatrInputError(f"depth NPY must hold floating-point metres; {raw.dtype} has an unknown unit", path)
        depth = raw.astype(np.float32)
    elif suffix == ".exr":
        import cv2

        if not cv2.haveImageReader(str(path)):
            raise DatrInputError(
                "this OpenCV build cannot read EXR (no OpenEXR); save depth as 16-bit PNG (mm) or float32 NPY (m)", path
            )
        depth = _imread(path, "depth").astype(np.float32)
    else:
        raise DatrInputError(
            f"depth must be one of {', '.join(DEPTH_SUFFIXES)}, got '{path.suffix}' (unknown unit)", path
        )
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.ndim != 2:
        raise DatrInputError(f"depth must be a single-channel image, got shape {depth.shape}", path)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, np.float32(np.nan)).astype(np.float32)
    if not np.isfinite(depth).any():
        raise DatrInputError("depth has no valid pixel (all 0, NaN or inf)", path)
    median = float(np.nanmedian(depth))
    low, high = ZED_MEDIAN_DEPTH_M
    if not low <= median <= high:
        cause = (
            f"is the camera's depth_scale ({depth_scale_m:g} m per unit) right? 16-bit millimetre PNGs take 0.001"
            if suffix == ".png"
            else "depth NPY and EXR files must hold metres (this one is likely in "
            + ("millimetres)" if median > high else "another unit)")
        )
        raise DatrInputError(
            f"median depth {median:.3g} m is implausible for a ZED frame ({low:g}-{high:g} m): {cause}", path
        )
    return depth


def _declared_ply_unit(path: Path) -> str | None:
    """The unit a PLY header declares in a comment (``comment unit mm``), if any."""
    with path.open("rb") as handle:
        header = handle.read(4096).split(b"end_header", 1)[0].decode("ascii", errors="replace")
    for line in header.splitlines():
        match = re.match(r"\s*comment\s+units?\s*[:=]?\s*(\S+)", line, flags=re.IGNORECASE)
        if match:
            unit = _UNIT_ALIASES.get(match.group(1).lower())
            if unit is None:
                raise DatrInputError(f"PLY header declares an unknown unit '{match.group(1)}' (use m or mm)", path)
            return unit
    return None


def infer_cloud_unit(points: np.ndarray, *, path: str | Path | None = None) -> tuple[str, str]:
    """Infer whether a camera-frame cloud is in metres or millimetres from its median depth.

    Rule: the ZED X Mini measures 0.1-15 m, so a median depth (z) of at most 25 units means
    metres and one of at least 100 units means millimetres; anything between is refused.

    Returns
    -------
    unit : str
        ``"m"`` or ``"mm"``.
    reason : str
        The rule and the median seen, for the user.
    """
    z = np.asarray(points, dtype=np.float64)[:, 2]
    z = z[np.isfinite(z) & (z > 0)]
    if z.size == 0:
        raise DatrInputError("cloud has no point with positive depth (z); is it in the camera frame?", path)
    median = float(np.median(z))
    if median <= CLOUD_MAX_MEDIAN_DEPTH_M:
        unit = "m"
    elif median >= CLOUD_MIN_MEDIAN_DEPTH_MM:
        unit = "mm"
    else:
        raise DatrInputError(
            f"cannot tell the cloud's unit: median depth {median:.1f} lies between {CLOUD_MAX_MEDIAN_DEPTH_M:g} (m) "
            f"and {CLOUD_MIN_MEDIAN_DEPTH_MM:g} (mm); declare it (cloud_unit='m' or 'mm')",
            path,
        )
    reason = (
        f"inferred {unit}: median depth {median:.3g} units (rule: <= {CLOUD_MAX_MEDIAN_DEPTH_M:g} means m, "
        f">= {CLOUD_MIN_MEDIAN_DEPTH_MM:g} means mm)"
    )
    return unit, reason


# The median depth (metres) a ZED cloud of a tree can have: the camera measures 0.1-15 m.
ZED_MEDIAN_DEPTH_M = (0.05, 50.0)


def check_cloud_depth(points: np.ndarray, unit: str, reason: str, *, path: str | Path | None = None) -> None:
    """Refuse a camera-frame cloud whose median depth in ``unit`` is implausible for a ZED frame
    (a millimetre cloud declared as metres: a median depth of 1,400 m), naming the likely unit."""
    z = np.asarray(points, dtype=np.float64)[:, 2]
    z = z[np.isfinite(z) & (z > 0)]
    if z.size == 0:
        raise DatrInputError("cloud has no point with positive depth (z); is it in the camera frame?", path)
    median = float(np.median(z)) * CLOUD_UNITS_M[unit]
    low, high = ZED_MEDIAN_DEPTH_M
    if low <= median <= high:
        return
    other = "mm" if unit == "m" else "m"
    raise DatrInputError(
        f"median depth {median:.3g} m with the unit {unit} ({reason}) is implausible for a ZED frame "
        f"({low:g}-{high:g} m): the cloud is likely in {other}; declare its unit as {other} "
        "(--cloud-unit, or a 'comment units' line in the PLY header)",
        path,
    )


def read_zed_cloud(path: str | Path, *, unit: str | None = None) -> ZedCloud:
    """Read a ZED point cloud (PLY, camera frame) and convert it to metres.

    Parameters
    ----------
    path : str or Path
        A PLY file (ASCII or binary) with x, y, z per vertex.
    unit : {"m", "mm"}, optional
        The file's unit. Without it, a ``comment unit ...`` line of the PLY header is used, and
        without that, the rule of :func:`infer_cloud_unit`.

    Returns
    -------
    ZedCloud
        Points with non-finite coordinates or z <= 0 (ZED's invalid points) are dropped.
    """
    path = _existing_file(path, "cloud")
    if path.suffix.lower() != ".ply":
        raise DatrInputError(f"ZED cloud must be a PLY file, got '{path.suffix}'", path)
    if unit is not None and _UNIT_ALIASES.get(str(unit).lower()) is None:
        raise DatrInputError(f"unknown cloud unit '{unit}' (use m or mm)", path)
    import open3d as o3d

    try:
        header = path.read_bytes()[:3]
    except OSError as error:
        raise DatrInputError(f"cannot read the cloud ({error})", path) from None
    if header != b"ply":
        raise DatrInputError("not a PLY file (no 'ply' magic)", path)
    from datr_tools.io.clouds import check_ply_body

    check_ply_body(path)
    cloud = o3d.io.read_point_cloud(str(path), format="ply")  # type: ignore[arg-type]  # open3d's stub says PathLike; str is accepted
    raw = np.asarray(cloud.points, dtype=np.float64)
    if raw.size == 0:
        raise DatrInputError("cloud has no readable points", path)
    raw = raw[np.isfinite(raw).all(axis=1) & (raw[:, 2] > 0)]  # NaN, inf and z <= 0: the ZED's invalid points
    if len(raw) < 10:
        raise DatrInputError(
            f"cloud has {len(raw)} valid points (finite, in front of the camera); a frame needs at least 10", path
        )
    if unit is not None:
        unit, reason = _UNIT_ALIASES[str(unit).lower()], "declared by the caller"
    elif (declared := _declared_ply_unit(path)) is not None:
        unit, reason = declared, "declared in the PLY header"
    else:
        unit, reason = infer_cloud_unit(raw, path=path)
    check_cloud_depth(raw, unit, reason, path=path)
    from datr_tools.io.clouds import MAX_COORDINATE_M

    largest = float(np.abs(raw).max()) * CLOUD_UNITS_M[unit]
    if largest > MAX_COORDINATE_M:
        raise DatrInputError(
            f"coordinates reach {largest:.3g} m (unit {unit}, {reason}): far beyond what a ZED measures; "
            "are the values corrupt?",
            path,
        )
    spread = np.linalg.svd(raw[:: max(1, len(raw) // 20000)] - raw.mean(axis=0), compute_uv=False)
    if spread[1] <= 1e-9 * spread[0]:
        raise DatrInputError("cloud is degenerate (all valid points on one point or line)", path)
    return ZedCloud(points_m=raw * CLOUD_UNITS_M[unit], unit=unit, unit_reason=reason, path=path)


def cloud_to_depth(points_m: np.ndarray, camera: Camera) -> np.ndarray:
    """Project a camera-frame cloud into a depth image (the nearest point wins each pixel).

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Camera-frame points in metres.
    camera : Camera

    Returns
    -------
    depth_m : ndarray, shape (camera.height, camera.width), float32
        Depth in metres, NaN where no point lands.
    """
    uv, z = camera.project(points_m, world=False)
    cols, rows = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
    inside = (z > 0) & (cols >= 0) & (cols < camera.width) & (rows >= 0) & (rows < camera.height)
    cols, rows, z = cols[inside], rows[inside], z[inside]
    depth = np.full(camera.shape, np.inf, dtype=np.float64)
    np.minimum.at(depth, (rows, cols), z)
    depth[~np.isfinite(depth)] = np.nan
    return depth.astype(np.float32)


def is_zed_frame_size(width: int, height: int) -> bool:
    """True when (width, height) is the ZED X Mini sensor (either orientation) at some scale."""
    long_side, short_side = max(width, height), min(width, height)
    return abs(long_side / short_side - ZED_X_MINI_SENSOR_PX[0] / ZED_X_MINI_SENSOR_PX[1]) <= 0.01


def nominal_camera(width: int, height: int, *, source: str | Path | None = None) -> Camera:
    """Nominal ZED X Mini 4 mm intrinsics for an image of this size (any scale, either orientation).

    Raises
    ------
    DatrInputError
        When the size is not a ZED X Mini frame size, so that no nominal intrinsics apply.
    """
    if not is_zed_frame_size(width, height):
        raise DatrInputError(
            f"the frame has no camera intrinsics and its size {width}x{height} is not a ZED X Mini size "
            f"({ZED_X_MINI_SENSOR_PX[0]}x{ZED_X_MINI_SENSOR_PX[1]} at any scale); give a camera JSON",
            source,
        )
    portrait = height > width
    camera = zed_x_mini_4mm(portrait=portrait)
    return camera if camera.shape == (height, width) else camera.scaled(sensor_scale((height, width)))


def _chamfer_2d(
    params: np.ndarray, points_xy: np.ndarray, mask_distance: np.ndarray, mask: np.ndarray, cap_px: float
) -> float:
    from scipy import ndimage

    fx, fy, cx, cy = params
    height, width = mask.shape
    cols = np.rint(fx * points_xy[:, 0] + cx).astype(np.int64)
    rows = np.rint(fy * points_xy[:, 1] + cy).astype(np.int64)
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    if not inside.any():
        return 2 * cap_px
    to_mask = np.full(cols.shape, cap_px)
    to_mask[inside] = np.minimum(mask_distance[rows[inside], cols[inside]], cap_px)
    occupied = np.ones(mask.shape, dtype=bool)
    occupied[rows[inside], cols[inside]] = False
    to_points = np.minimum(ndimage.distance_transform_edt(occupied)[mask], cap_px)
    return float(to_mask.mean() + to_points.mean())


def fit_intrinsics_to_mask(
    points_m: np.ndarray,
    mask: np.ndarray,
    *,
    initial: Camera | None = None,
    working_scale: float = 0.5,
    max_points: int = 30000,
    seed: int = 0,
) -> IntrinsicsFit:
    """Fit pinhole intrinsics so that a camera-frame cloud projects onto a mask of the same view.

    The cost is a symmetric 2D chamfer distance (capped at 50 px) between the projected points
    and the mask pixels, minimised by Nelder-Mead over (fx, fy, cx, cy) at ``working_scale``,
    starting from the focal length and principal point that best correlate the projected points
    with the mask (a coarse search at quarter resolution).

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Camera-frame cloud in metres (OpenCV axes).
    mask : ndarray of bool, shape (H, W)
        The object the cloud belongs to, in the image whose intrinsics are wanted.
    initial : Camera, optional
        Starting camera (its baseline, depth scale and pose are kept); the nominal ZED X Mini
        camera for the mask's size by default.

    Returns
    -------
    IntrinsicsFit
    """
    from scipy import ndimage, optimize
    from scipy.signal import fftconvolve

    mask = np.asarray(mask, dtype=bool)
    height, width = mask.shape
    if initial is None:
        initial = nominal_camera(width, height)
    points = np.asarray(points_m, dtype=np.float64)
    points = points[np.isfinite(points).all(axis=1) & (points[:, 2] > 0)]
    if points.shape[0] < 100 or mask.sum() < 100:
        raise DatrInputError("too few cloud points or mask pixels to fit intrinsics")
    all_points = points
    rng = np.random.default_rng(seed)
    if points.shape[0] > max_points:
        points = points[rng.choice(points.shape[0], max_points, replace=False)]
    xy = points[:, :2] / points[:, 2:3]

    coarse = 0.25
    small = np.asarray(mask, dtype=np.float32)[:: int(1 / coarse), :: int(1 / coarse)]
    target = small * 2 - 1
    best = (-np.inf, initial.fx, initial.cx, initial.cy)
    for focal in initial.fx * np.linspace(0.8, 1.2, 21):
        u, v = focal * xy[:, 0] * coarse, focal * xy[:, 1] * coarse
        u0, v0 = np.floor(u.min()), np.floor(v.min())
        occupancy = np.zeros((int(v.max() - v0) + 2, int(u.max() - u0) + 2), dtype=np.float32)
        occupancy[(v - v0).astype(int), (u - u0).astype(int)] = 1
        rows_o, cols_o = occupancy.shape
        padded = np.pad(target, ((rows_o, rows_o), (cols_o, cols_o)))
        correlation = fftconvolve(padded, occupancy[::-1, ::-1], mode="valid")
        i, j = np.unravel_index(np.argmax(correlation), correlation.shape)
        score = correlation[i, j] / occupancy.sum()
        if score > best[0]:
            best = (score, focal, (j - cols_o - u0) / coarse, (i - rows_o - v0) / coarse)
    _, focal, cx, cy = best

    work = np.asarray(mask, dtype=np.uint8)
    import cv2

    work = cv2.resize(
        work, (int(round(width * working_scale)), int(round(height * working_scale))), interpolation=cv2.INTER_NEAREST
    ).astype(bool)
    distance = ndimage.distance_transform_edt(~work)
    start = np.array([focal, focal, cx, cy]) * working_scale
    result = optimize.minimize(
        _chamfer_2d,
        start,
        args=(xy, distance, work, 50.0),
        method="Nelder-Mead",
        options={"xatol": 0.25, "fatol": 1e-3, "maxfev": 400},
    )
    fx, fy, cx, cy = result.x / working_scale
    camera = replace(initial, fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy), width=width, height=height)

    uv, _ = camera.project(all_points, world=False)
    cols, rows = np.rint(uv[:, 0]).astype(int), np.rint(uv[:, 1]).astype(int)
    inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
    inside_fraction = float(np.mean(inside & mask[np.clip(rows, 0, height - 1), np.clip(cols, 0, width - 1)]))
    occupied = np.zeros(mask.shape, dtype=np.uint8)
    occupied[rows[inside], cols[inside]] = 1
    near_point = cv2.dilate(occupied, np.ones((3, 3), np.uint8)).astype(bool)
    coverage = float(near_point[mask].mean())
    return IntrinsicsFit(camera=camera, inside_fraction=inside_fraction, mask_coverage=coverage)


# More pixel columns (or rows) than any depth camera's image: ratios with more distinct values
# than this are not a back-projected depth map.
MAX_LATTICE_VALUES = 8192


def _lattice_axis(ratios: np.ndarray, tolerance_px: float) -> tuple[float, float] | None:
    """Focal length f and offset o with ``f * ratios + o`` integers (within ``tolerance_px``), when
    the ratios x/z (or y/z) of a back-projected depth map lie on a regular lattice; else None.
    ``o`` is determined up to an integer (the first lattice column is at o = -f * min(ratios))."""
    if len(ratios) > 4 * MAX_LATTICE_VALUES:
        # an evenly spread sample with more distinct values than any image has columns or rows
        # rules out a lattice without sorting every point (a TLS scan has tens of millions)
        sample = ratios[:: len(ratios) // (4 * MAX_LATTICE_VALUES)]
        if len(np.unique(np.round(sample, 12))) > MAX_LATTICE_VALUES:
            return None
    values = np.unique(np.round(ratios, 12))
    if len(values) < 20:
        return None
    gaps = np.diff(values)
    step = float(np.min(gaps[gaps > 1e-9]))
    index = np.round((values - values[0]) / step)
    if np.abs((values - values[0]) / step - index).max() > 0.05:
        return None
    # least squares over every lattice value: the step to ~1e-9 of a pixel
    design = np.stack([np.ones_like(index), index], axis=1)
    (start, step), *_ = np.linalg.lstsq(design, values, rcond=None)
    focal = 1.0 / step
    if np.abs(values - design @ np.array([start, step])).max() * focal > tolerance_px:
        return None
    return float(focal), float(-focal * start)


def lattice_intrinsics(
    points_m: np.ndarray, mask: np.ndarray, *, initial: Camera | None = None, tolerance_px: float = 0.01
) -> IntrinsicsFit | None:
    """The exact intrinsics of a cloud that is a back-projected depth map (as ZED clouds are).

    Such a cloud's points satisfy u = fx x / z + cx, v = fy y / z + cy for integer pixels (u, v),
    so the distinct values of x / z are spaced by exactly 1 / fx (and y / z by 1 / fy): both focal
    lengths and the sub-pixel parts of the principal point follow from the spacing; the whole
    pixels of the principal point are the shift that puts the most points inside ``mask``.

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        Camera-frame cloud (metres or any unit: only ratios are used), OpenCV axes, z > 0.
    mask : ndarray of bool, shape (H, W)
        The image region the cloud belongs to (DATR's alpha mask).
    initial : Camera, optional
        Camera whose baseline, depth scale and pose are kept (nominal ZED X Mini by default).
    tolerance_px : float
        Largest distance from the lattice, in pixels, of any point.

    Returns
    -------
    IntrinsicsFit or None
        None when the cloud is not on a pixel lattice (filtered, resampled or noisy in x and y).
    """
    mask = np.asarray(mask, dtype=bool)
    height, width = mask.shape
    points = np.asarray(points_m, dtype=np.float64)
    points = points[np.isfinite(points).all(axis=1) & (points[:, 2] > 0)]
    if len(points) < 100 or mask.sum() < 100:
        return None
    ratios = points[:, :2] / points[:, 2:3]
    x_axis, y_axis = (_lattice_axis(ratios[:, k], tolerance_px) for k in (0, 1))
    if x_axis is None or y_axis is None:
        return None
    axes = [x_axis, y_axis]
    (fx, offset_x), (fy, offset_y) = axes
    pixels = [np.rint(f * ratios[:, k] + offset).astype(np.int64) for k, (f, offset) in enumerate(axes)]
    # whole-pixel shifts: the column (row) histogram of the points against the mask's
    shifts = []
    for k, size in ((0, width), (1, height)):
        counts = np.bincount(pixels[k] - pixels[k].min())
        profile = mask.sum(axis=k).astype(np.float64)
        if len(counts) > size:
            return None
        score = np.correlate(profile, counts.astype(np.float64), mode="valid")
        shifts.append(int(np.argmax(score)) - int(pixels[k].min()))

    def inside_of(shift_x: int, shift_y: int) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        cols, rows = pixels[0] + shift_x, pixels[1] + shift_y
        inside = (cols >= 0) & (cols < width) & (rows >= 0) & (rows < height)
        fraction = float(np.mean(inside & mask[np.clip(rows, 0, height - 1), np.clip(cols, 0, width - 1)]))
        return fraction, cols, rows, inside

    # the profiles leave a pixel or two open (a mask is wider than its valid depth): the 2-D test decides
    candidates = [(shifts[0] + dx, shifts[1] + dy) for dx in range(-2, 3) for dy in range(-2, 3)]
    inside_fraction, cols, rows, inside = max((inside_of(*shift) for shift in candidates), key=lambda found: found[0])
    shifts = [int(cols[0] - pixels[0][0]), int(rows[0] - pixels[1][0])]
    base = (
        initial if initial is not None else nominal_camera(width, height) if is_zed_frame_size(width, height) else None
    )
    if base is None:
        base = Camera(fx=fx, fy=fy, cx=0.0, cy=0.0, width=width, height=height)
    camera = replace(base, fx=fx, fy=fy, cx=offset_x + shifts[0], cy=offset_y + shifts[1], width=width, height=height)
    occupied = np.zeros(mask.shape, dtype=bool)
    occupied[rows[inside], cols[inside]] = True
    return IntrinsicsFit(camera=camera, inside_fraction=inside_fraction, mask_coverage=float(occupied[mask].mean()))


def load_capture(
    rgb: str | Path,
    *,
    depth: str | Path | None = None,
    camera: str | Path | None = None,
    cloud: str | Path | None = None,
    cloud_unit: str | None = None,
    intrinsics: str = "auto",
) -> Capture:
    """Read one field frame from its files.

    Parameters
    ----------
    rgb : str or Path
        Colour image (PNG/JPG; RGBA with the tree mask in alpha, as DATR releases them).
    depth : str or Path, optional
        Depth image (see :func:`read_depth`); a 16-bit PNG uses the camera JSON's ``depth_scale``
        (0.001 m without one).
    camera : str or Path, optional
        Camera JSON (``datr synth`` format).
    cloud : str or Path, optional
        ZED cloud PLY, camera frame; stands in for depth when there is no depth image.
    cloud_unit : {"m", "mm"}, optional
        Unit of the cloud (else declared in its header, or inferred: :func:`infer_cloud_unit`).
    intrinsics : {"auto", "nominal", "fit"}
        Without a camera JSON: ``"nominal"`` uses the nominal ZED X Mini 4 mm camera; ``"fit"``
        fits the intrinsics to project the cloud onto the alpha mask (needs both); ``"auto"``
        fits when both exist and uses the nominal camera otherwise.

    Returns
    -------
    Capture
    """
    if intrinsics not in ("auto", "nominal", "fit"):
        raise DatrInputError(f"intrinsics must be auto, nominal or fit, got '{intrinsics}'")
    rgb_path = Path(rgb)
    image, alpha_mask = read_rgb(rgb_path)
    height, width = image.shape[:2]
    sources: dict[str, Path] = {"rgb": rgb_path}
    notes: list[str] = []
    if alpha_mask is not None:
        notes.append(f"{rgb_path.name}: the alpha channel is used as a prior mask ({int(alpha_mask.sum())} px)")

    zed_cloud = None
    if cloud is not None:
        zed_cloud = read_zed_cloud(cloud, unit=cloud_unit)
        sources["cloud"] = zed_cloud.path
        notes.append(f"{zed_cloud.path.name}: cloud unit {zed_cloud.unit} ({zed_cloud.unit_reason})")

    if camera is not None:
        camera_path = Path(camera)
        cam = Camera.load(camera_path)
        sources["camera"] = camera_path
        if cam.shape != (height, width):
            raise DatrInputError(
                f"camera is {cam.width}x{cam.height} but the RGB image {rgb_path.name} is {width}x{height}", camera_path
            )
    else:
        fit_possible = zed_cloud is not None and alpha_mask is not None
        if intrinsics == "fit" and not fit_possible:
            raise DatrInputError("fitting intrinsics needs a ZED cloud and an RGBA image with an alpha mask", rgb_path)
        cam = nominal_camera(width, height, source=rgb_path)
        if intrinsics == "fit" or (intrinsics == "auto" and fit_possible):
            assert zed_cloud is not None and alpha_mask is not None  # fit_possible (checked above)
            fit = lattice_intrinsics(zed_cloud.points_m, alpha_mask, initial=cam)
            how = "read from the cloud's pixel lattice"
            if fit is None or fit.inside_fraction < 0.99:
                fit = fit_intrinsics_to_mask(zed_cloud.points_m, alpha_mask, initial=cam)
                how = "fitted so that the cloud projects onto the alpha mask"
            cam = fit.camera
            notes.append(
                f"no camera JSON: intrinsics {how} "
                f"(fx={cam.fx:.2f}, fy={cam.fy:.2f}, cx={cam.cx:.2f}, cy={cam.cy:.2f} px; "
                f"{100 * fit.inside_fraction:.1f}% of points inside the mask)"
            )
        else:
            notes.append(
                f"no camera JSON: nominal ZED X Mini 4 mm intrinsics (f={cam.fx:.1f} px, principal point at the centre)"
            )

    if depth is not None:
        depth_path = Path(depth)
        try:
            depth_m = read_depth(depth_path, depth_scale_m=cam.depth_scale)
        except DatrInputError as error:
            if "depth_scale" in str(error) and "camera" in sources:  # the camera's depth_scale is the likely fault
                raise DatrInputError(
                    f"its depth_scale {cam.depth_scale:g} m per unit does not fit the depth image: {error}",
                    sources["camera"],
                ) from None
            raise
        sources["depth"] = depth_path
        if depth_m.shape != (height, width):
            raise DatrInputError(
                f"depth is {depth_m.shape[1]}x{depth_m.shape[0]} but the RGB image {rgb_path.name} is {width}x{height}",
                depth_path,
            )
        depth_source = "depth"
    elif zed_cloud is not None:
        depth_m = cloud_to_depth(zed_cloud.points_m, cam)
        if not np.isfinite(depth_m).any():
            raise DatrInputError("no cloud point projects into the image: no depth for this frame", zed_cloud.path)
        depth_source = "cloud"
        notes.append(
            f"no depth image: the ZED cloud projected gives sparse depth ({int(np.isfinite(depth_m).sum())} px)"
        )
    else:
        raise DatrInputError("a frame needs a depth image or a ZED cloud", rgb_path)

    return Capture(
        rgb=image,
        depth_m=depth_m,
        camera=cam,
        cloud_m=None if zed_cloud is None else zed_cloud.points_m,
        prior_mask=alpha_mask,
        sources=sources,
        depth_source=depth_source,
        notes=tuple(notes),
    )


def synth_frame_indices(tree_dir: str | Path) -> list[int]:
    """Frame numbers of a ``datr synth`` tree folder (from its ``frames/rgb_XXXX.png`` files)."""
    frames = Path(tree_dir) / "frames"
    if not frames.is_dir():
        raise DatrInputError("not a datr synth tree folder (no frames/ inside)", tree_dir)
    indices = sorted(
        int(match.group(1))
        for path in frames.glob("rgb_*.png")
        if (match := re.fullmatch(r"rgb_(\d+)\.png", path.name))
    )
    if not indices:
        raise DatrInputError("no rgb_XXXX.png frames", frames)
    return indices


def synth_frame_paths(tree_dir: str | Path, frame: int) -> dict[str, Path]:
    """The files of frame ``frame`` of a ``datr synth`` tree: rgb, depth, camera and (if any) cloud."""
    frames = Path(tree_dir) / "frames"
    if not frames.is_dir():
        raise DatrInputError("not a datr synth tree folder (no frames/ inside)", tree_dir)
    paths = {
        "rgb": frames / f"rgb_{frame:04d}.png",
        "depth": frames / f"depth_{frame:04d}.png",
        "camera": frames / f"camera_{frame:04d}.json",
    }
    for key, path in paths.items():
        if not path.is_file():
            raise DatrInputError(f"frame {frame} has no {key} file", path)
    clouds = sorted(frames.glob(f"*_{frame:04d}.ply"))
    if clouds:
        paths["cloud"] = clouds[0]
    return paths


def load_synth_frame(tree_dir: str | Path, frame: int = 0, *, cloud: bool = True) -> Capture:
    """One frame of a ``datr synth`` tree as a Capture (RGB, depth PNG, camera JSON, ZED cloud
    unless ``cloud`` is False); the capture view (frame 0) with the tree folder's ``target.json``."""
    from datr_tools.io.targets import read_target_hint

    paths = synth_frame_paths(tree_dir, frame)
    capture = load_capture(
        paths["rgb"], depth=paths["depth"], camera=paths["camera"], cloud=paths.get("cloud") if cloud else None
    )
    return replace(capture, target_hint=read_target_hint(tree_dir)) if frame == 0 else capture
