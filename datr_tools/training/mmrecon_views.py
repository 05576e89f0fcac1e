"""Training views for MM-Recon: a Real2Sim tree in its orchard, seen by the ZED X Mini, with its ground truth.

A view holds exactly what the reconstruction sees at run time (masked RGB, colourised depth,
the partial cloud in the camera frame, the camera) plus what only training and evaluation may
read (the ground-truth surface in the camera frame, which of its points the camera saw, the
ground-truth skeleton in the tree frame). Trees, orchard scenes (neighbours, posts, wires),
the capture camera, the renderer and the stereo error model are the data engine's
(``datr_tools.synth``); the tree mask comes from its ground-truth labels (training only:
real frames use the masking stage).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datr_tools.io.camera import Camera, transform_points
from datr_tools.skeleton.graph import TreeSkeleton

GT_SURFACE_POINTS = 60000
VISIBLE_TOLERANCE_M = 0.01


@dataclass(frozen=True)
class TrainingView:
    """One synthetic view and its ground truth (camera-frame metres unless named otherwise).

    Attributes
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
        Masked RGB (black outside the tree).
    mask : ndarray, shape (H, W), bool
    depth_m : ndarray, shape (H, W), float32
        Noisy stereo depth (0 outside the mask).
    camera : Camera
        Intrinsics of the images; ``pose`` is camera-to-tree-frame (the tree frame is the world).
    partial_points : ndarray, shape (N, 3), float32
        The partial cloud (unprojected noisy depth), camera frame.
    gt_points : ndarray, shape (M, 3), float32
        Ground-truth surface samples, camera frame.
    gt_visible : ndarray, shape (M,), bool
        Whether the camera saw each ground-truth point.
    skeleton : TreeSkeleton
        Ground-truth skeleton in the tree frame.
    """

    rgb: np.ndarray
    mask: np.ndarray
    depth_m: np.ndarray
    camera: Camera
    partial_points: np.ndarray
    gt_points: np.ndarray
    gt_visible: np.ndarray
    skeleton: TreeSkeleton


def synthetic_view(
    tree_seed: int,
    *,
    gt_surface_points: int = GT_SURFACE_POINTS,
    resolution_scale: float = 0.5,
    random_streams: str = "named",
) -> TrainingView:
    """The data engine's tree of ``tree_seed`` in its orchard, seen from its capture camera.

    Parameters
    ----------
    tree_seed : int
        Seed of the tree, its scene, camera, sensor noise and ground-truth sampling.
    gt_surface_points : int
        Points sampled on the ground-truth tube mesh.
    resolution_scale : float
        Image size relative to the 1200x1920 portrait ZED frame.
    random_streams : {"named", "legacy"}
        Numbering of the data engine's random streams (:mod:`datr_tools.synth.streams`).
    """
    import trimesh

    from datr_tools.synth.dataset import SynthConfig
    from datr_tools.synth.generator import generate_tree
    from datr_tools.synth.render import render
    from datr_tools.synth.scene import LABELS, build_orchard_scene
    from datr_tools.synth.stereo import simulate_stereo
    from datr_tools.synth.views import CaptureConfig, capture_camera

    config = SynthConfig(capture=CaptureConfig(resolution_scale=resolution_scale), random_streams=random_streams)
    tree = generate_tree(tree_seed, config.tree)
    scene = build_orchard_scene(tree, config.scene, seed=tree_seed)
    camera = capture_camera(config.capture, seed=tree_seed)
    rendered = render(scene, camera, shadows=config.shadows, sensor_seed=tree_seed, random_streams=random_streams)
    stereo = simulate_stereo(
        rendered.depth_m, camera, config.stereo, seed=tree_seed, random_streams=random_streams, labels=rendered.labels
    )
    mask = rendered.labels == LABELS["target_tree"]
    depth = np.where(mask, stereo.depth_m, 0).astype(np.float32)
    mask &= depth > 0
    rgb = np.where(mask[..., None], rendered.rgb, 0).astype(np.uint8)
    partial, _ = camera.unproject(depth, mask)

    gt_world, _ = trimesh.sample.sample_surface(tree.mesh, gt_surface_points, seed=int(tree_seed % 2**31))
    gt_cam = transform_points(np.linalg.inv(camera.pose), gt_world)
    uv, z = camera.project(gt_cam, world=False)
    col, row = np.round(uv[:, 0]).astype(int), np.round(uv[:, 1]).astype(int)
    inside = (z > 0) & (col >= 0) & (col < camera.width) & (row >= 0) & (row < camera.height)
    visible = np.zeros(len(gt_cam), bool)
    exact = rendered.depth_m[row[inside], col[inside]]
    on_tree = rendered.labels[row[inside], col[inside]] == LABELS["target_tree"]
    visible[inside] = on_tree & (z[inside] <= exact + VISIBLE_TOLERANCE_M)
    return TrainingView(
        rgb=rgb,
        mask=mask,
        depth_m=depth,
        camera=camera,
        partial_points=partial.astype(np.float32),
        gt_points=gt_cam.astype(np.float32),
        gt_visible=visible,
        skeleton=tree.skeleton,
    )
