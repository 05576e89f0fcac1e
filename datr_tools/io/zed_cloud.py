"""Reading ZED point clouds (PLY, camera frame) in metres or millimetres, and projecting them to depth.

The unit is the declared one (argument, or a PLY header comment ``comment unit mm``) or the rule
of :func:`infer_cloud_unit`; the unit used and why is kept with the cloud.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.io.images import ZED_MEDIAN_DEPTH_M, existing_file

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
    path = existing_file(path, "cloud")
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
