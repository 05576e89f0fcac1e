"""Where the virtual cameras stand: the robot's capture view and trajectory, and the
object-centric training view sets (Zero123++ query + 6 targets, random views).

All poses are camera-to-world with OpenCV axes (x right, y down, z forward) in the tree
frame (z up, trunk base at the origin, row along x, the robot at negative y).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera, zed_x_mini_4mm, zed_x_mini_release
from datr_tools.synth.streams import stream

MPH = 0.44704  # m/s
# Zero123++ v1.2 layout: six views at these azimuths (relative to the query) and absolute
# elevations, tiled 3x2 at 320 px each.
ZERO123PP_AZIMUTHS_DEG = (30.0, 90.0, 150.0, 210.0, 270.0, 330.0)
ZERO123PP_ELEVATIONS_DEG = (20.0, -10.0, 20.0, -10.0, 20.0, -10.0)


@dataclass(frozen=True)
class CaptureConfig(Config):
    """The robot-mounted ZED X Mini.

    Attributes
    ----------
    resolution_scale : float
        Image size relative to the 1920x1200 sensor (0.5: 600x960 portrait).
    portrait : bool
        Portrait frames as in DATR's field data.
    intrinsics : {"release", "nominal"}
        ``"release"``: the projection of DATR's released portrait frames
        (:func:`~datr_tools.io.camera.zed_x_mini_release`: f = 1262.28 px, principal point off
        centre); ``"nominal"``: the nominal ZED X Mini 4 mm camera (f = 1333.3 px, centred).
    distance_range_m : tuple of float
        Camera distance from the row line (DATR's field frames: trunks 1.36-1.49 m away).
    height_range_m : tuple of float
        Camera height above the ground.
    base_row_fraction_range : tuple of float
        The camera is pitched up so that the trunk base shows at this fraction of the image
        height from the top (as in DATR's field frames); tall trees near the camera are cut
        at the top.
    yaw_jitter_deg, roll_jitter_deg : float
        Standard deviations of the mounting / driving wobble.
    speed_mph : float
        Robot speed along the row (2 mph = 0.894 m/s).
    fps : float
        Frame rate (15 fps: 5.96 cm between frames).
    trajectory_stride : int
        Every this many frames of the pass is a trajectory frame (2: 11.9 cm apart, so 20
        frames span +-1.2 m along the row, about +-30 deg of azimuth at 2 m — the views a
        planar reconstruction needs to see flanks and hidden branches; consecutive frames at
        6 cm see almost the same). A sideways move keeps depths along the optical axis, so no
        frame sees more of the crown above the image than the capture view.
    """

    resolution_scale: float = 0.5
    portrait: bool = True
    intrinsics: str = "release"
    distance_range_m: tuple[float, float] = (1.33, 1.52)
    height_range_m: tuple[float, float] = (0.9, 1.4)
    base_row_fraction_range: tuple[float, float] = (0.82, 0.88)
    yaw_jitter_deg: float = 2.0
    roll_jitter_deg: float = 1.0
    speed_mph: float = 2.0
    fps: float = 15.0
    trajectory_stride: int = 2

    def __post_init__(self):
        if not 0 < self.resolution_scale <= 2:
            raise DatrInputError(f"resolution scale must be in (0, 2], got {self.resolution_scale}")
        if self.intrinsics not in ("release", "nominal"):
            raise DatrInputError(f"capture intrinsics must be 'release' or 'nominal', got {self.intrinsics!r}")
        if self.intrinsics == "release" and not self.portrait:
            raise DatrInputError("the release intrinsics are those of portrait frames")
        if self.trajectory_stride < 1:
            raise DatrInputError(f"trajectory stride must be at least 1 frame, got {self.trajectory_stride}")

    @property
    def frame_step_m(self) -> float:
        """Distance the robot travels between two frames."""
        return self.speed_mph * MPH / self.fps

    @property
    def trajectory_step_m(self) -> float:
        """Distance between two trajectory frames (``trajectory_stride`` frames of the pass)."""
        return self.trajectory_stride * self.frame_step_m

    @classmethod
    def v1(cls, **changes) -> CaptureConfig:
        """The capture of the first data engine (frozen split ``val``): nominal intrinsics,
        1.5-2.5 m from the row, trunk bases 5-14 % of the image height above the bottom."""
        return cls(
            **{
                "intrinsics": "nominal",
                "distance_range_m": (1.5, 2.5),
                "base_row_fraction_range": (0.86, 0.95),
                **changes,
            }
        )


def look_at(eye, target, *, up=(0.0, 0.0, 1.0), roll_deg: float = 0.0) -> np.ndarray:
    """Camera-to-world pose (OpenCV axes) of a camera at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    if np.linalg.norm(right) < 1e-9:  # looking straight up or down
        right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    if roll_deg:
        c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
        right, down = c * right + s * down, -s * right + c * down
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, eye
    return pose


def capture_camera(config: CaptureConfig = CaptureConfig(), *, seed: int) -> Camera:
    """The capture view: the robot abeam of the target tree, looking across the row (+y)."""
    rng = stream("capture_camera", seed)
    if config.intrinsics == "release":
        camera = zed_x_mini_release(resolution_scale=config.resolution_scale)
    else:
        camera = zed_x_mini_4mm(portrait=config.portrait, resolution_scale=config.resolution_scale)
    distance = rng.uniform(*config.distance_range_m)
    height = rng.uniform(*config.height_range_m)
    base_row = rng.uniform(*config.base_row_fraction_range) * camera.height
    # The base, seen at elevation atan(-h / d), lands on row v when the pitch is that angle
    # plus atan((v - cy) / fy).
    pitch = np.arctan2(-height, distance) + np.arctan((base_row - camera.cy) / camera.fy)
    # turned so that the trunk lands on the image's middle column whatever the principal point
    # (the release camera's lies right of the middle, its trees are framed in the middle)
    yaw = np.arctan((camera.cx - (camera.width - 1) / 2) / camera.fx) + np.radians(rng.normal(0, config.yaw_jitter_deg))
    eye = np.array([rng.normal(0, 0.03), -distance, height])
    forward = np.array([np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
    pose = look_at(eye, eye + forward, roll_deg=rng.normal(0, config.roll_jitter_deg))
    return camera.with_pose(pose)


def trajectory_cameras(capture: Camera, n_frames: int, config: CaptureConfig = CaptureConfig()) -> list[Camera]:
    """``n_frames`` frames of the same pass along the row around the capture view.

    The robot drives along +x at ``speed_mph``, grabbing a frame every ``1 / fps`` s; the
    capture view is the frame abeam of the tree, and these are the frames
    ``trajectory_stride`` x (k = -ceil(n/2) .. -1, 1 .. floor(n/2)) of the pass around it, in
    time order, with its orientation (the robot drives straight).
    """
    if n_frames < 0:
        raise DatrInputError(f"number of trajectory frames must be non-negative, got {n_frames}")
    steps = [k for k in range(-((n_frames + 1) // 2), n_frames // 2 + 1) if k != 0]
    cameras = []
    for k in steps:
        pose = capture.pose.copy()
        pose[0, 3] += k * config.trajectory_step_m
        cameras.append(capture.with_pose(pose))
    return cameras


def object_camera(size_px: int, fov_deg: float, pose: np.ndarray) -> Camera:
    """A square pinhole camera (training views)."""
    focal = size_px / 2 / np.tan(np.radians(fov_deg) / 2)
    return Camera(
        fx=focal, fy=focal, cx=(size_px - 1) / 2, cy=(size_px - 1) / 2, width=size_px, height=size_px, pose=pose
    )


def orbit_pose(centre: np.ndarray, radius_m: float, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """A camera on a sphere around ``centre`` looking at it (azimuth 0 = from -y, the robot's side)."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    eye = centre + radius_m * np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    return look_at(eye, centre)


def fit_radius(half_extent_m: float, fov_deg: float, margin: float = 1.1) -> float:
    """Orbit radius at which a sphere of ``half_extent_m`` fills the field of view."""
    return margin * half_extent_m / np.sin(np.radians(fov_deg) / 2)
