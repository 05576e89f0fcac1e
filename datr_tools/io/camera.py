"""Pinhole camera model shared by every stage, and the nominal ZED X Mini (4 mm lens).

Conventions (the same everywhere in DATR Tools):

- OpenCV camera axes: x right, y down, z forward (depth), metres.
- ``pose`` is the 4x4 camera-to-world transform: ``p_world = pose @ [p_cam, 1]``.
- Pixel (u, v) = (column, row); pixel centres are at integer coordinates.
- Depth images store ``depth_units * depth_scale`` metres; 0 means invalid.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import write_json_atomic
from datr_tools.io.json_files import read_json_object

# ZED X Mini with the 4 mm lens: a 1920x1200 sensor with 3.0 um pixels behind a 4.0 mm lens,
# so f = 4.0 mm / 3.0 um = 1333.3 px (HFOV 71.5 deg, VFOV 48.5 deg in landscape), and a 50 mm
# stereo baseline. DATR's field frames are portrait (1200 wide, 1920 high).
ZED_X_MINI_FOCAL_PX = 4.0e-3 / 3.0e-6
ZED_X_MINI_BASELINE_M = 0.050
ZED_X_MINI_SENSOR_PX = (1920, 1200)


@dataclass(frozen=True)
class Camera:
    """A calibrated pinhole camera with its pose.

    Attributes
    ----------
    fx, fy : float
        Focal lengths in pixels.
    cx, cy : float
        Principal point in pixels.
    width, height : int
        Image size in pixels.
    baseline_m : float
        Stereo baseline in metres (used by the stereo depth error model).
    depth_scale : float
        Metres per unit of the stored depth image (0.001 for 16-bit millimetre PNGs).
    pose : ndarray, shape (4, 4)
        Camera-to-world transform (OpenCV camera axes).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    baseline_m: float = ZED_X_MINI_BASELINE_M
    depth_scale: float = 0.001
    pose: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        pose = np.asarray(self.pose, dtype=np.float64)
        if pose.shape != (4, 4):
            raise DatrInputError(f"camera pose must be 4x4, got shape {pose.shape}")
        pose.setflags(write=False)
        object.__setattr__(self, "pose", pose)
        for name in ("fx", "fy", "width", "height", "depth_scale", "baseline_m"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise DatrInputError(f"camera {name} must be a positive number, got {getattr(self, name)}")
        for name in ("cx", "cy"):
            if not np.isfinite(getattr(self, name)):
                raise DatrInputError(f"camera {name} must be a finite number, got {getattr(self, name)}")
        check_pose(pose)

    @property
    def K(self) -> np.ndarray:
        """3x3 intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def shape(self) -> tuple[int, int]:
        """Image shape as (rows, columns)."""
        return (self.height, self.width)

    def scaled(self, factor: float) -> Camera:
        """The same camera at ``factor`` times the resolution (intrinsics scaled, pose kept)."""
        width, height = int(round(self.width * factor)), int(round(self.height * factor))
        sx, sy = width / self.width, height / self.height
        return replace(
            self,
            fx=self.fx * sx,
            fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5,
            cy=(self.cy + 0.5) * sy - 0.5,
            width=width,
            height=height,
        )

    def with_pose(self, pose: np.ndarray) -> Camera:
        return replace(self, pose=np.asarray(pose, dtype=np.float64))

    def pixel_rays(self) -> np.ndarray:
        """Unit-depth ray directions in the camera frame, shape (height, width, 3), z = 1."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, np.ones_like(u, float)], axis=-1)

    def unproject(self, depth_m: np.ndarray, mask: np.ndarray | None = None, *, world: bool = False):
        """Back-project a metric depth image to 3D points.

        Parameters
        ----------
        depth_m : ndarray, shape (height, width), float
            Depth along the optical axis in metres; 0, NaN and inf are invalid.
        mask : ndarray of bool, shape (height, width), optional
            Only these pixels are used (in addition to valid depth).
        world : bool
            Return points in the world frame (through ``pose``) instead of the camera frame.

        Returns
        -------
        points : ndarray, shape (N, 3), float64
            Points in metres.
        pixels : ndarray, shape (N, 2), int
            (row, column) of each point.
        """
        depth_m = np.asarray(depth_m)
        if depth_m.shape != self.shape:
            raise DatrInputError(f"depth has shape {depth_m.shape}, camera expects {self.shape}")
        # Tested in the depth's own type (float32 depth is not copied to float64 as a whole).
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(depth_m) & (depth_m > 0)
        if mask is not None:
            valid &= np.asarray(mask, dtype=bool)
        rows, cols = np.nonzero(valid)
        z = depth_m[rows, cols].astype(np.float64)
        points = np.stack([(cols - self.cx) / self.fx * z, (rows - self.cy) / self.fy * z, z], axis=1)
        if world:
            points = transform_points(self.pose, points)
        return points, np.stack([rows, cols], axis=1)

    def project(self, points: np.ndarray, *, world: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Project 3D points to pixel coordinates.

        Returns
        -------
        uv : ndarray, shape (N, 2), float
            (u, v) = (column, row) pixel coordinates.
        depth_m : ndarray, shape (N,)
            Depth along the optical axis (negative behind the camera).
        """
        points = np.asarray(points, dtype=np.float64)
        if world:
            points = transform_points(np.linalg.inv(self.pose), points)
        z = points[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.fx * points[:, 0] / z + self.cx, self.fy * points[:, 1] / z + self.cy], axis=1)
        return uv, z

    def to_dict(self) -> dict:
        data = asdict(self)
        data["pose"] = self.pose.tolist()
        return data

    def save(self, path: str | Path) -> Path:
        """Write the camera JSON (the data engine's format) atomically."""
        return write_json_atomic(path, self.to_dict())

    @classmethod
    def from_dict(cls, data: dict, *, source: str | Path | None = None) -> Camera:
        required = ("fx", "fy", "cx", "cy", "width", "height")
        missing = [key for key in required if key not in data]
        if missing:
            raise DatrInputError(f"camera JSON lacks {', '.join(missing)}", source)
        try:
            return cls(
                fx=float(data["fx"]),
                fy=float(data["fy"]),
                cx=float(data["cx"]),
                cy=float(data["cy"]),
                width=int(data["width"]),
                height=int(data["height"]),
                baseline_m=float(data.get("baseline_m", ZED_X_MINI_BASELINE_M)),
                depth_scale=float(data.get("depth_scale", 0.001)),
                pose=np.asarray(data.get("pose", np.eye(4)), dtype=np.float64),
            )
        except DatrInputError as error:
            raise DatrInputError(str(error), source) from None
        except (TypeError, ValueError) as error:
            raise DatrInputError(f"camera JSON has a malformed value ({error})", source) from None

    @classmethod
    def load(cls, path: str | Path) -> Camera:
        """Read a camera JSON written by :meth:`save` (``datr synth`` frames)."""
        return cls.from_dict(read_json_object(path, what="camera"), source=path)


# How far a pose's rotation part may be from a rotation (|R^T R - I| entries; float32 JSON poses
# round to ~1e-7, so this only refuses a pose that is not a rotation at all).
POSE_ROTATION_TOLERANCE = 1e-4


def check_pose(pose: np.ndarray) -> None:
    """Refuse a camera-to-world pose that is not a rigid transform (finite, a proper rotation, last row 0 0 0 1).

    Raises
    ------
    DatrInputError
        Saying what is wrong with the pose (the caller adds the file).
    """
    pose = np.asarray(pose, dtype=np.float64)
    if not np.all(np.isfinite(pose)):
        raise DatrInputError("camera pose has non-finite entries (NaN or inf)")
    if not np.allclose(pose[3], (0.0, 0.0, 0.0, 1.0), atol=POSE_ROTATION_TOLERANCE):
        raise DatrInputError(f"camera pose must be a rigid transform with last row 0 0 0 1, got {pose[3].tolist()}")
    rotation = pose[:3, :3]
    deviation = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    determinant = float(np.linalg.det(rotation))
    if deviation > POSE_ROTATION_TOLERANCE or determinant <= 0:
        raise DatrInputError(
            f"camera pose's 3x3 part is not a rotation (|R^T R - I| up to {deviation:.3g}, det {determinant:.3g}): "
            "the pose must be the camera-to-world rigid transform"
        )


def zed_x_mini_4mm(*, portrait: bool = True, resolution_scale: float = 1.0, pose: np.ndarray | None = None) -> Camera:
    """Nominal ZED X Mini 4 mm intrinsics (left camera), for frames that come without calibration.

    Parameters
    ----------
    portrait : bool
        Portrait orientation (1200 wide, 1920 high) as in DATR's field frames.
    resolution_scale : float
        Image size relative to 1920x1200 (0.5 gives 960x600 or 600x960).
    pose : ndarray, shape (4, 4), optional
        Camera-to-world transform; identity by default.
    """
    width, height = ZED_X_MINI_SENSOR_PX[::-1] if portrait else ZED_X_MINI_SENSOR_PX
    camera = Camera(
        fx=ZED_X_MINI_FOCAL_PX,
        fy=ZED_X_MINI_FOCAL_PX,
        cx=(width - 1) / 2.0,
        cy=(height - 1) / 2.0,
        width=width,
        height=height,
        pose=np.eye(4) if pose is None else pose,
    )
    return camera if resolution_scale == 1.0 else camera.scaled(resolution_scale)


# The projection of DATR's released field frames (1200 wide, 1920 high), read exactly from the
# pixel lattice of their clouds (:func:`datr_tools.io.frames.lattice_intrinsics`): the ZED SDK's
# rectified focal length, and a principal point that is not the portrait image's centre.
DATR_RELEASE_FOCAL_PX = 1262.2804
DATR_RELEASE_PRINCIPAL_PX = (941.1611, 582.8265)


def zed_x_mini_release(*, resolution_scale: float = 1.0, pose: np.ndarray | None = None) -> Camera:
    """The camera of DATR's released portrait field frames (see ``DATR_RELEASE_*``).

    Parameters
    ----------
    resolution_scale : float
        Image size relative to 1200x1920 (0.5 gives 600x960).
    pose : ndarray, shape (4, 4), optional
        Camera-to-world transform; identity by default.
    """
    width, height = ZED_X_MINI_SENSOR_PX[::-1]
    camera = Camera(
        fx=DATR_RELEASE_FOCAL_PX,
        fy=DATR_RELEASE_FOCAL_PX,
        cx=DATR_RELEASE_PRINCIPAL_PX[0],
        cy=DATR_RELEASE_PRINCIPAL_PX[1],
        width=width,
        height=height,
        pose=np.eye(4) if pose is None else pose,
    )
    return camera if resolution_scale == 1.0 else camera.scaled(resolution_scale)


def sensor_scale(shape: tuple[int, int]) -> float:
    """Size of a (height, width) frame relative to the ZED X Mini's 1920x1200 sensor (long sides)."""
    return max(shape) / max(ZED_X_MINI_SENSOR_PX)


def transform_points(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid (or similarity) transform to points of shape (N, 3).

    Examples
    --------
    >>> import numpy as np
    >>> lift = np.eye(4)
    >>> lift[:3, 3] = [0.0, 0.0, 1.5]  # 1.5 m up
    >>> transform_points(lift, np.array([[0.1, 0.2, 0.0]]))
    array([[0.1, 0.2, 1.5]])
    """
    transform = np.asarray(transform, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ transform[:3, :3].T + transform[:3, 3]
