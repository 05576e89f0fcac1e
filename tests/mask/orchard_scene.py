"""A tiny orchard frame drawn analytically (independent of the data engine), for quick tests.

Test modules import the ``orchard_frame`` fixture from here (a plain module, so that it does
not shadow the top-level ``conftest``).

Portrait 240x384 px (the ZED X Mini at 0.2 scale), level camera 1.2 m above flat ground.
Labels: 0 sky, 1 target tree, 2 neighbour tree, 3 ground, 4 far row.
"""

import cv2
import numpy as np
import pytest

from datr_tools.io.camera import zed_x_mini_4mm
from datr_tools.io.frames import Capture

CAMERA_HEIGHT_M = 1.2
TREE_DEPTH_M = 2.0
FAR_ROW_DEPTH_M = 5.5


def _draw_tree(labels, depth, camera, *, column, label, depth_m, rng, branch_widths):
    px_per_m = camera.fx / depth_m
    base_row = int(round(camera.cy + CAMERA_HEIGHT_M * camera.fy / depth_m))
    trunk_half = max(1, int(round(0.03 * px_per_m)))
    top_row = 15
    canvas = np.zeros(labels.shape, np.uint8)
    cv2.rectangle(canvas, (column - trunk_half, top_row), (column + trunk_half, base_row), 1, -1)
    branch_depth = np.zeros(labels.shape, np.float32)
    heights = np.linspace(base_row - 0.6 * px_per_m, top_row + 20, len(branch_widths))
    for i, (row, width) in enumerate(zip(heights, branch_widths, strict=True)):
        side = 1 if i % 2 else -1
        length = rng.uniform(0.35, 0.5) * px_per_m
        end = (int(column + side * length), int(row - rng.uniform(0.1, 0.3) * px_per_m))
        line = np.zeros(labels.shape, np.uint8)
        cv2.line(line, (column, int(row)), end, 1, int(width))
        canvas |= line
        branch_depth[line > 0] = depth_m + rng.uniform(-0.04, 0.04)
    tree = canvas > 0
    labels[tree] = label
    depth[tree] = np.where(branch_depth[tree] > 0, branch_depth[tree], depth_m)
    return tree


@pytest.fixture
def orchard_frame():
    """(capture, labels): a small synthetic field frame and its ground-truth labels."""
    rng = np.random.default_rng(7)
    camera = zed_x_mini_4mm(portrait=True, resolution_scale=0.2)
    height, width = camera.shape
    rows = np.arange(height)[:, None] * np.ones((1, width))
    labels = np.zeros((height, width), np.uint8)
    depth = np.full((height, width), np.nan, np.float32)

    horizon = camera.cy
    ground = rows > horizon + 2
    ground_depth = CAMERA_HEIGHT_M * camera.fy / np.maximum(rows - camera.cy, 1e-6)
    depth[ground] = ground_depth[ground]
    labels[ground] = 3
    far_row = (rows > horizon - 60) & ~ground
    far_row &= (ground_depth > FAR_ROW_DEPTH_M) | ~ground
    labels[far_row] = 4
    depth[far_row] = FAR_ROW_DEPTH_M
    depth[ground & (ground_depth > FAR_ROW_DEPTH_M)] = FAR_ROW_DEPTH_M
    labels[ground & (ground_depth > FAR_ROW_DEPTH_M)] = 4

    _draw_tree(
        labels,
        depth,
        camera,
        column=width // 2 + 110,
        label=2,
        depth_m=TREE_DEPTH_M + 0.1,
        rng=rng,
        branch_widths=[3, 2, 2, 1, 2, 3],
    )
    _draw_tree(
        labels,
        depth,
        camera,
        column=width // 2,
        label=1,
        depth_m=TREE_DEPTH_M,
        rng=rng,
        branch_widths=[4, 3, 2, 1, 2, 1, 3, 2, 1, 1],
    )

    rgb = np.zeros((height, width, 3), np.float32)
    sky_top, sky_horizon = np.array([90, 140, 215.0]), np.array([185, 205, 235.0])
    t = np.clip(rows / horizon, 0, 1)[..., None]
    rgb[:] = sky_top * (1 - t) + sky_horizon * t
    noise = rng.normal(0, 1.0, (height, width, 3))
    rgb += noise
    texture = rng.normal(0, 12, (height, width, 1))
    rgb[labels == 3] = (np.array([110, 90, 60.0]) + texture)[labels == 3]
    rgb[labels == 4] = (np.array([60, 80, 50.0]) + texture)[labels == 4]
    bark = np.array([95, 80, 70.0]) + rng.normal(0, 8, (height, width, 1))
    rgb[(labels == 1) | (labels == 2)] = bark[(labels == 1) | (labels == 2)]
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)

    sky = labels == 0
    # ZED-like failures: 1-px branches against the sky lose depth, other branches bleed one
    # pixel into the sky, and 5 % of the sky gets spurious near depth.
    tree_any = (labels == 1) | (labels == 2)
    thin = tree_any & (cv2.erode(tree_any.astype(np.uint8), np.ones((2, 2), np.uint8)) == 0)
    sky_neighbour = cv2.dilate(sky.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    depth[thin & sky_neighbour & (rng.random((height, width)) < 0.5)] = np.nan
    grown_depth = cv2.dilate(np.nan_to_num(np.where(tree_any, depth, 0)), np.ones((3, 3), np.uint8))
    bleed = sky & (grown_depth > 0) & (rng.random((height, width)) < 0.5)
    depth[bleed] = grown_depth[bleed]
    spurious = sky & (rng.random((height, width)) < 0.05)
    depth[spurious] = rng.uniform(1.5, 3.0, spurious.sum())
    depth[np.isfinite(depth)] += rng.normal(0, 0.004, np.isfinite(depth).sum()) * depth[np.isfinite(depth)] ** 2

    capture = Capture(rgb=rgb, depth_m=depth, camera=camera)
    return capture, labels
