"""Ray-cast rendering of an :class:`~datr_tools.synth.scene.OrchardScene` (open3d / Embree).

One primary ray per pixel gives the exact depth, the label and the surface point; colour comes
from procedural textures (bark along each branch's own coordinates, ground in world x/y, sky
by ray direction) lit by sun + sky, with cast shadows on clear days, then a light optical blur,
vignetting and sensor noise like a ZED frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter

from datr_tools.io.camera import Camera
from datr_tools.synth.scene import LABELS, MATERIALS, OrchardScene
from datr_tools.synth.streams import stream

_NOISE_SIZE = 256


def _rgb(values) -> np.ndarray:
    """A float32 colour constant (float64 constants would promote whole images)."""
    return np.asarray(values, dtype=np.float32)


@dataclass(frozen=True)
class RenderResult:
    """One rendered view.

    Attributes
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
    depth_m : ndarray, shape (H, W), float32
        Exact depth along the optical axis (metres); 0 where the ray hits nothing (sky).
    labels : ndarray, shape (H, W), uint8
        :data:`~datr_tools.synth.scene.LABELS` per pixel.
    camera : Camera
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    labels: np.ndarray
    camera: Camera


class ValueNoise:
    """Periodic multi-octave value noise on a 256x256 random lattice (bilinear), about in [0, 1]."""

    def __init__(self, seed: int):
        grid = np.random.default_rng(seed).random((_NOISE_SIZE, _NOISE_SIZE)).astype(np.float32)
        # Pre-blur so that bilinear lookups look smooth rather than blocky.
        self.grid = gaussian_filter(grid, 0.7, mode="wrap")
        self.grid = (self.grid - self.grid.min()) / (self.grid.max() - self.grid.min())

    def sample(self, x: np.ndarray, y: np.ndarray, *, octaves: int = 3) -> np.ndarray:
        shape = np.shape(x)
        x, y = np.ravel(x).astype(np.float32), np.ravel(y).astype(np.float32)
        total = np.zeros(x.shape, np.float32)
        weight_sum = 0.0
        for octave in range(octaves):
            scale, weight = 2.0**octave, 0.5**octave
            total += weight * self._bilinear(x * scale + 17.3 * octave, y * scale + 41.7 * octave)
            weight_sum += weight
        return (total / weight_sum).reshape(shape)

    def _bilinear(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        # cv2.remap does wrapped bilinear lookups fast; its maps must stay below 32767 rows.
        n, cols = x.size, 1024
        rows = -(-n // cols)
        map_x = np.zeros(rows * cols, np.float32)
        map_y = np.zeros(rows * cols, np.float32)
        map_x[:n], map_y[:n] = np.mod(x, _NOISE_SIZE), np.mod(y, _NOISE_SIZE)
        out = cv2.remap(
            self.grid,
            map_x.reshape(rows, cols),
            map_y.reshape(rows, cols),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_WRAP,
        )
        return out.reshape(-1)[:n]


def _world_rays(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Ray origins and directions (unit depth: direction . optical axis = 1), (H*W, 3) float32."""
    rotation = camera.pose[:3, :3].astype(np.float32)
    u = (np.arange(camera.width, dtype=np.float32) - np.float32(camera.cx)) / np.float32(camera.fx)
    v = (np.arange(camera.height, dtype=np.float32) - np.float32(camera.cy)) / np.float32(camera.fy)
    directions = u[None, :, None] * rotation[:, 0] + v[:, None, None] * rotation[:, 1] + rotation[:, 2]
    directions = directions.reshape(-1, 3)
    origins = np.broadcast_to(camera.pose[:3, 3].astype(np.float32), directions.shape)
    return origins, directions


def cast(scene: OrchardScene, camera: Camera, raycaster=None) -> dict:
    """Primary rays of ``camera`` into ``scene``: per pixel depth, face id and barycentrics.

    Returns a dict of flat arrays: ``depth`` (inf on a miss), ``face`` (-1 on a miss), ``uv``
    (barycentric u, v), ``face_normals`` (flat, unit), ``origins``, ``directions``.
    """
    import open3d as o3d

    raycaster = raycaster or scene.raycasting_scene()
    origins, directions = _world_rays(camera)
    rays = np.concatenate([origins, directions], axis=1)
    hit = raycaster.cast_rays(o3d.core.Tensor(rays))  # type: ignore[call-overload]  # open3d's stub makes dtype and device required
    depth = hit["t_hit"].numpy()  # unit-depth directions: t is the depth along the optical axis
    face = hit["primitive_ids"].numpy().astype(np.int64)
    miss = ~np.isfinite(depth)
    face[miss] = -1
    return {
        "depth": depth,
        "face": face,
        "uv": hit["primitive_uvs"].numpy(),
        "face_normals": hit["primitive_normals"].numpy(),
        "origins": origins,
        "directions": directions,
        "raycaster": raycaster,
    }


def _interpolate(values: np.ndarray, faces: np.ndarray, face: np.ndarray, uv: np.ndarray) -> np.ndarray:
    corners = faces[face]
    w1, w2 = uv[:, :1], uv[:, 1:2]
    return (1 - w1 - w2) * values[corners[:, 0]] + w1 * values[corners[:, 1]] + w2 * values[corners[:, 2]]


def _sky_colour(directions: np.ndarray, lighting, noise: ValueNoise) -> np.ndarray:
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    elevation = np.clip(d[:, 2], -0.2, 1.0)[:, None]
    if lighting.sky == "studio":
        return np.full((len(d), 3), 1.0, np.float32)
    # Clouds drift on a plane 1 km up.
    cx, cy = d[:, 0] / np.maximum(d[:, 2], 0.05), d[:, 1] / np.maximum(d[:, 2], 0.05)
    clouds = noise.sample(cx * 3.0 + 5.0, cy * 3.0 + 9.0, octaves=4)[:, None]
    if lighting.sky == "overcast":
        base = 0.78 + 0.10 * np.sqrt(np.clip(elevation, 0, 1))
        return np.clip(base - 0.10 * (clouds - 0.5), 0, 1) * _rgb([0.96, 0.97, 1.0])
    zenith, horizon = _rgb([0.22, 0.42, 0.78]), _rgb([0.70, 0.80, 0.92])
    t = np.sqrt(np.clip(elevation, 0, 1))
    sky = horizon * (1 - t) + zenith * t
    cover = np.clip((clouds - 0.55) * 2.5, 0, 1)
    sky = sky * (1 - cover) + _rgb([0.93, 0.94, 0.96]) * cover
    glow = np.clip(d @ lighting.sun_direction, 0, 1)[:, None] ** 32
    return np.clip(sky + 0.35 * glow, 0, 1)


def _sky_image(camera: Camera, lighting, noise: ValueNoise, step: int = 4) -> np.ndarray:
    """The sky behind every pixel, computed on a coarse grid (it is smooth) and upsampled."""
    coarse = camera.scaled(1 / step)
    directions = coarse.pixel_rays().reshape(-1, 3) @ camera.pose[:3, :3].T
    sky = _sky_colour(directions, lighting, noise).reshape(coarse.height, coarse.width, 3).astype(np.float32)
    return cv2.resize(sky, (camera.width, camera.height), interpolation=cv2.INTER_LINEAR)


def _bark_albedo(bark: np.ndarray, tint: np.ndarray, noise: ValueNoise) -> np.ndarray:
    """Furrowed grey-brown bark with lichen patches on the old wood, redder young shoots."""
    arc, cos, sin, radius = bark[:, 0], bark[:, 1], bark[:, 2], bark[:, 3]
    theta = np.arctan2(sin, cos)
    around = theta * np.maximum(radius, 0.004)  # metres around the branch
    streaks = noise.sample(arc * 25.0, around * 180.0 + 13.0, octaves=3)
    blotch = noise.sample(arc * 3.0 + 40.0, around * 20.0, octaves=2)
    furrows = np.clip((0.42 - streaks) * 4.0, 0, 1)  # dark cracks between bark plates
    shade = (0.55 + 0.9 * streaks + 0.5 * (blotch - 0.5)) * (1 - 0.6 * furrows)
    albedo = tint * shade[:, None]
    young = np.clip((0.009 - radius) / 0.004, 0, 1)[:, None]
    albedo = albedo * (1 - young) + _rgb([0.15, 0.085, 0.06]) * (0.8 + 0.4 * streaks[:, None]) * young
    lichen = np.clip((noise.sample(arc * 6.0 + 90.0, around * 40.0, octaves=2) - 0.68) * 5.0, 0, 1)
    lichen *= np.clip((radius - 0.012) / 0.01, 0, 1)
    return albedo * (1 - lichen[:, None]) + _rgb([0.26, 0.29, 0.20]) * lichen[:, None]


def _ground_albedo(points: np.ndarray, parts: dict, noise: ValueNoise) -> np.ndarray:
    """Dormant grass in the alleys, bare soil and leaf litter in the herbicide strips under rows."""
    x, y = points[:, 0], points[:, 1]
    rows = [0.0, parts.get("back_row_offset_m", 3.5)]
    strip = np.zeros_like(x)
    for y0 in rows:
        edge = 0.55 + 0.12 * (noise.sample(x * 0.8, np.full_like(x, y0 * 3.0), octaves=2) - 0.5)
        strip = np.maximum(strip, np.clip((edge - np.abs(y - y0)) / 0.15, 0, 1))
    fine = noise.sample(x * 40.0, y * 40.0, octaves=3)
    coarse = noise.sample(x * 2.0 + 70.0, y * 2.0, octaves=3)
    # Dormant-season grass: straw and dull green tufts.
    grass = np.stack([0.20 + 0.10 * coarse, 0.19 + 0.08 * coarse, 0.10 + 0.03 * coarse], axis=1) * (
        0.55 + 0.9 * fine[:, None]
    )
    green = np.clip((coarse - 0.45) * 3, 0, 1)[:, None]
    grass = grass * (1 - 0.5 * green) + _rgb([0.12, 0.18, 0.07]) * (0.55 + 0.9 * fine[:, None]) * 0.5 * green
    soil = np.stack([0.17 + 0.05 * coarse, 0.13 + 0.04 * coarse, 0.10 + 0.03 * coarse], axis=1) * (
        0.6 + 0.8 * fine[:, None]
    )
    return grass * (1 - strip[:, None]) + soil * strip[:, None]


def shade(scene: OrchardScene, camera: Camera, hits: dict, *, shadows: bool = True) -> np.ndarray:
    """Linear RGB (0-1) per pixel, shape (H*W, 3), for the hits of :func:`cast`."""
    lighting = scene.lighting
    noise = ValueNoise(lighting.seed)
    face, uv, directions = hits["face"], hits["uv"], hits["directions"]
    rgb = np.empty((len(face), 3), np.float32)
    miss = face < 0
    if miss.any():
        rgb[miss] = _sky_image(camera, lighting, noise).reshape(-1, 3)[miss]
    index = np.flatnonzero(~miss)
    if len(index) == 0:
        return rgb
    f, w = face[index], uv[index]
    points = hits["origins"][index] + hits["depth"][index, None] * directions[index]
    materials, tints = scene.face_materials[f], scene.face_tints[f]
    bark = materials == MATERIALS["bark"]
    # Smooth (interpolated) normals on the round branches, flat ones elsewhere.
    normals = hits["face_normals"][index]
    if bark.any():
        smooth = _interpolate(scene.vertex_normals, scene.faces, f[bark], w[bark])
        normals[bark] = smooth / np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-9)
    view = -directions[index] / np.linalg.norm(directions[index], axis=1, keepdims=True)
    flip = np.einsum("ij,ij->i", normals, view) < 0  # thin geometry seen from inside: light the front
    normals[flip] *= -1

    albedo = tints.astype(np.float32).copy()
    if bark.any():
        albedo[bark] = _bark_albedo(_interpolate(scene.bark, scene.faces, f[bark], w[bark]), tints[bark], noise)
    ground = materials == MATERIALS["ground"]
    if ground.any():
        albedo[ground] = _ground_albedo(points[ground], scene.parts, noise)
    wood = materials == MATERIALS["wood"]
    if wood.any():
        grain = noise.sample(points[wood, 2] * 30.0, np.arctan2(points[wood, 1], points[wood, 0]) * 8.0, octaves=2)
        albedo[wood] *= (0.7 + 0.6 * grain)[:, None]

    sun = lighting.sun_direction.astype(np.float32)
    if lighting.sky == "clear":
        lit = np.clip(normals @ sun, 0, 1)
        if shadows:
            lit *= _sun_visibility(hits["raycaster"], points + 0.002 * normals, sun, lit > 0)
        sky_light = 0.35 + 0.15 * normals[:, 2]
        light = (1.15 * lit + sky_light)[:, None] * _rgb([1.0, 0.97, 0.92])
    elif lighting.sky == "overcast":
        light = (0.75 + 0.25 * normals[:, 2] + 0.12 * np.clip(normals @ sun, 0, 1))[:, None] * _rgb([0.97, 0.98, 1.0])
    else:  # studio: soft key light and fill
        light = (0.55 + 0.6 * np.clip(normals @ sun, 0, 1))[:, None] * np.ones(3)
    metal = materials == MATERIALS["metal"]
    if metal.any():
        light[metal] += 0.4 * np.clip(np.einsum("ij,ij->i", normals[metal], view[metal]), 0, 1)[:, None] ** 8
    rgb[index] = albedo * light
    return rgb


def _sun_visibility(raycaster, points: np.ndarray, sun: np.ndarray, facing: np.ndarray) -> np.ndarray:
    import open3d as o3d

    visible = np.ones(len(points), np.float32)
    idx = np.flatnonzero(facing)
    if len(idx):
        rays = np.empty((len(idx), 6), np.float32)
        rays[:, :3], rays[:, 3:] = points[idx], sun
        occluded = raycaster.test_occlusions(o3d.core.Tensor(rays)).numpy().astype(bool)  # type: ignore[call-overload]  # as above
        visible[idx[occluded]] = 0.0
    return visible


_SRGB_LEVELS = 4096
_SRGB_TABLE = np.clip(
    np.round(
        255
        * np.where(
            np.linspace(0, 1, _SRGB_LEVELS) <= 0.0031308,
            12.92 * np.linspace(0, 1, _SRGB_LEVELS),
            1.055 * np.power(np.linspace(0, 1, _SRGB_LEVELS), 1 / 2.4) - 0.055,
        )
    ),
    0,
    255,
).astype(np.uint8)


def _to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear 0-1 -> 8-bit sRGB through a 4096-entry table (a power per pixel is slow)."""
    index = np.clip(linear * np.float32(_SRGB_LEVELS - 1) + np.float32(0.5), 0, _SRGB_LEVELS - 1).astype(np.int32)
    return _SRGB_TABLE[index]


def render(
    scene: OrchardScene,
    camera: Camera,
    *,
    raycaster=None,
    shadows: bool = True,
    sensor_seed: int = 0,
    frame: int = 0,
    random_streams: str = "named",
    sensor_noise: float = 0.012,
    blur_px: float = 0.5,
) -> RenderResult:
    """Render RGB, exact depth and labels of ``scene`` seen by ``camera``.

    Parameters
    ----------
    scene : OrchardScene
    camera : Camera
        Intrinsics and camera-to-world pose.
    raycaster : open3d RaycastingScene, optional
        ``scene.raycasting_scene()`` built once and reused across views (saves its build).
    shadows : bool
        Sun shadows on clear days (one occlusion ray per sunlit pixel).
    sensor_seed : int
        Seed of the sensor noise (the tree seed: its ``sensor_noise`` stream).
    frame : int
        Frame index (each frame draws its own noise).
    random_streams : {"named", "legacy"}
        The streams' numbering (:mod:`datr_tools.synth.streams`).
    sensor_noise : float
        Standard deviation of the additive image noise (linear 0-1 units).
    blur_px : float
        Gaussian optical blur of the colour image (pixels of this image); 0 for none.

    Returns
    -------
    RenderResult
    """
    hits = cast(scene, camera, raycaster)
    h, w = camera.shape
    linear: np.ndarray = shade(scene, camera, hits, shadows=shadows).reshape(h, w, 3) * scene.lighting.exposure
    if scene.lighting.sky != "studio":
        u, v = np.meshgrid(np.linspace(-1, 1, w), np.linspace(-1, 1, h))
        linear *= (1 - 0.18 * (u**2 + v**2) / 2)[..., None]  # vignetting
        linear += np.float32(sensor_noise) * stream(
            "sensor_noise", sensor_seed, frame=frame, numbering=random_streams
        ).standard_normal(linear.shape, dtype=np.float32)
    if blur_px > 0:
        linear = cv2.GaussianBlur(linear.astype(np.float32), (0, 0), blur_px)
    depth = hits["depth"].reshape(h, w)
    labels = np.where(hits["face"] >= 0, scene.face_labels[np.maximum(hits["face"], 0)], LABELS["sky"]).astype(np.uint8)
    return RenderResult(
        rgb=_to_srgb8(linear),
        depth_m=np.where(np.isfinite(depth), depth, 0).astype(np.float32),
        labels=labels.reshape(h, w),
        camera=camera,
    )
