"""A synthetic capture view in the form DATR releases its field frames (``datr synth --release-form``).

DATR's released frame of a tree is a folder with

- ``color/<frame>.png``: the RGB frame as RGBA, alpha = the tree mask (255), black outside it;
- ``point/<frame>.ply``: the ZED cloud of the mask's pixels with a valid depth — a
  back-projected depth map (its points lie on the pixel lattice), binary PLY, double x y z,
  **millimetres**, camera frame (x right, y down, z forward), no colour, no unit comment;
- ``masked_depth_colormap/<frame>_colored_depth.png``: the masked depth as a colour map.

No intrinsics come with it (the reader recovers them from the lattice). Here the mask is the
target tree's label with the edge errors of a segmentation (pulled in by up to
``edge_jitter_px`` in some regions) less the pixels whose depth lies more than
``max_depth_behind_m`` behind the tree (DATR's first masking step drops pixels beyond a
distance); the cloud comes from the stereo model's depth, quantised to whole millimetres as the
ZED writes it, so it carries that model's noise, edge loss, flying pixels and strays — the mask
is wider than the cloud where edges lost their depth, as in the field frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from datr_tools.config import Config
from datr_tools.io.atomic import atomic_path
from datr_tools.io.camera import Camera, sensor_scale
from datr_tools.synth.scene import LABELS
from datr_tools.synth.streams import stream

RELEASE_FOLDER = "release"
RELEASE_COMMENT = "datr synth: ZED-style cloud of a synthetic capture view (millimetres, camera frame)"


@dataclass(frozen=True)
class ReleaseConfig(Config):
    """How the release form is made.

    Attributes
    ----------
    frame : str
        File stem of the frame (``color/<frame>.png``, ``point/<frame>.ply``).
    edge_jitter_px : float
        Largest pull of the mask's edge inwards (full-sensor pixels), in half of the regions.
    max_depth_behind_m : float
        Mask pixels whose depth lies more than this behind the tree's median depth are dropped.
    """

    frame: str = "frame_0000"
    edge_jitter_px: float = 1.0
    max_depth_behind_m: float = 0.6


def release_mask(
    labels: np.ndarray,
    depth_mm: np.ndarray,
    *,
    seed: int,
    random_streams: str = "named",
    config: ReleaseConfig = ReleaseConfig(),
) -> np.ndarray:
    """The target tree's mask as DATR's masking would give it (bool, shape of ``labels``)."""
    tree = (np.asarray(labels) == LABELS["target_tree"]).astype(np.uint8)
    radius = int(round(config.edge_jitter_px * sensor_scale(tree.shape)))
    if radius >= 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
        rng = stream("release_mask", seed, numbering=random_streams)
        region = cv2.GaussianBlur(
            rng.standard_normal(tree.shape).astype(np.float32), (0, 0), 20 * sensor_scale(tree.shape)
        )
        tree = np.where(region < np.median(region), cv2.erode(tree, kernel), tree)
    mask = tree.astype(bool)
    depth = np.asarray(depth_mm, np.float64) / 1000
    valid = mask & (depth > 0)
    if valid.any():
        mask &= ~(depth > np.median(depth[valid]) + config.max_depth_behind_m)
    return mask


def release_cloud_mm(depth_mm: np.ndarray, mask: np.ndarray, camera: Camera) -> np.ndarray:
    """The ZED cloud of the mask's pixels: the depth map (whole millimetres) back-projected.

    Returns
    -------
    ndarray, shape (N, 3), float64, millimetres, camera frame
    """
    depth = np.where(np.asarray(mask, bool), np.asarray(depth_mm, np.float64), 0.0)
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols]
    return np.stack([(cols - camera.cx) / camera.fx * z, (rows - camera.cy) / camera.fy * z, z], axis=1)


def _write_ply_mm(path: Path, points_mm: np.ndarray) -> None:
    header = (
        f"ply\nformat binary_little_endian 1.0\ncomment {RELEASE_COMMENT}\nelement vertex {len(points_mm)}\n"
        "property double x\nproperty double y\nproperty double z\nend_header\n"
    ).encode("ascii")
    with atomic_path(path) as tmp, open(tmp, "wb") as handle:
        handle.write(header)
        handle.write(np.ascontiguousarray(points_mm, dtype="<f8").tobytes())


def _write_png(path: Path, image: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise OSError(f"could not write {path}")


def write_release_frame(
    folder: str | Path,
    rgb: np.ndarray,
    depth_mm: np.ndarray,
    labels: np.ndarray,
    camera: Camera,
    *,
    seed: int,
    random_streams: str = "named",
    config: ReleaseConfig = ReleaseConfig(),
) -> dict[str, Path]:
    """Write one capture view in DATR's release form into ``folder`` (see the module docstring).

    Parameters
    ----------
    folder : path
        The tree's release folder (``DIR/release/<tree_id>``).
    rgb : ndarray, shape (H, W, 3), uint8
    depth_mm : ndarray, shape (H, W), uint16
        The stereo depth as stored (millimetres, 0 = invalid).
    labels : ndarray, shape (H, W), uint8
    camera : Camera
        The view's camera (its intrinsics make the cloud; they are not written).
    seed : int
        Seed of the mask's edge errors (the tree seed: its ``release_mask`` stream).
    random_streams : {"named", "legacy"}
        The streams' numbering (:mod:`datr_tools.synth.streams`).

    Returns
    -------
    dict of str to Path
        ``color``, ``point`` and ``depth_colour``.
    """
    from datr_tools.mask.outputs import colourise_depth

    folder = Path(folder)
    mask = release_mask(labels, depth_mm, seed=seed, random_streams=random_streams, config=config)
    rgba = np.zeros((*mask.shape, 4), np.uint8)
    rgba[mask, :3] = np.asarray(rgb)[mask][:, ::-1]
    rgba[mask, 3] = 255
    paths = {
        "color": folder / "color" / f"{config.frame}.png",
        "point": folder / "point" / f"{config.frame}.ply",
        "depth_colour": folder / "masked_depth_colormap" / f"{config.frame}_colored_depth.png",
    }
    for path in paths.values():
        path.parent.mkdir(parents=True, exist_ok=True)
    _write_png(paths["color"], rgba)
    _write_ply_mm(paths["point"], release_cloud_mm(depth_mm, mask, camera))
    depth_m = np.where(np.asarray(depth_mm) > 0, np.asarray(depth_mm, np.float32) / 1000, np.nan)
    colour, _ = colourise_depth(depth_m, mask & (np.asarray(depth_mm) > 0))
    _write_png(paths["depth_colour"], np.ascontiguousarray(colour[..., [2, 1, 0, 3]]))
    return paths
