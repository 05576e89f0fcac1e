"""Quality flags and per-branch measurement on a camera's view."""

import dataclasses

import numpy as np
import pytest

from datr_tools.io.camera import Camera
from datr_tools.skeleton import TreeSkeleton
from datr_tools.traits.branches import measure_branches
from datr_tools.traits.definitions import BranchTraits, TraitQuality
from datr_tools.traits.quality import QualityConfig, assess_quality
from datr_tools.traits.trunk import TrunkFitConfig, fit_trunk_section
from datr_tools.traits.view import CameraView, silhouette_width

DISTANCE = 1.4
CAMERA = Camera(fx=1262.0, fy=1262.0, cx=600.0, cy=960.0, width=1200, height=1920)
# camera frame: x right = tree x, y down = -tree z, z forward = tree y; the camera at (0, -D, 1.0)
CAMERA_TO_TREE = np.array([[1.0, 0, 0, 0], [0, 0, 1, -DISTANCE], [0, -1, 0, 1.0], [0, 0, 0, 1]])


def _tubes(tubes):
    """The view of vertical or horizontal tubes: ``(axis point, direction, radius)`` in the tree frame."""
    rays = CAMERA.pixel_rays()
    origin = CAMERA_TO_TREE[:3, 3]
    directions = rays @ CAMERA_TO_TREE[:3, :3].T
    mask = np.zeros(CAMERA.shape, bool)
    for point, direction, radius in tubes:
        direction = np.asarray(direction, float) / np.linalg.norm(direction)
        # distance between each pixel's ray and the tube's axis line
        cross = np.cross(directions, direction)
        norm = np.linalg.norm(cross, axis=-1)
        distance = np.abs((np.asarray(point) - origin) @ np.moveaxis(cross, -1, 0).reshape(3, -1)).reshape(
            CAMERA.shape
        ) / np.maximum(norm, 1e-12)
        mask |= distance <= radius
    depth = np.where(mask, DISTANCE, np.nan).astype(np.float32)
    return CameraView(mask, CAMERA, depth, CAMERA_TO_TREE)


def _skeleton():
    """A trunk (radius 2.5 cm) with a horizontal branch (radius 1 cm) leaving at 1 m towards +x."""
    z = np.linspace(0, 1.6, 81)
    trunk = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    s = np.linspace(0.02, 0.5, 25)
    branch = np.stack([s, np.zeros_like(s), np.full_like(s, 1.0)], axis=1)
    attach = int(np.argmin(np.abs(z - 1.0)))
    positions = np.vstack([trunk, branch])
    radii = np.concatenate([np.full(len(z), 0.025), np.full(len(s), 0.02)])  # the skeleton reads the branch too thick
    parents = np.concatenate([np.arange(-1, len(z) - 1), [attach], len(z) + np.arange(len(s) - 1)])
    ids = np.concatenate([np.zeros(len(z)), np.ones(len(s))])
    return TreeSkeleton(positions, radii, parents, ids, ids)


def _branch():
    return BranchTraits(
        branch_id=1,
        order=1,
        parent_branch_id=0,
        length_cm=50,
        basal_diameter_mm=40,
        crotch_angle_deg=90,
        height_cm=100,
        counted=True,
    )


def test_silhouette_width_across_a_tube_at_any_inclination():
    view = _tubes([((0, 0, 0.8), (0, 0, 1), 0.025)])
    seen = silhouette_width(view, np.array([0, 0, 0.8]), np.array([0, 0, 1.0]))
    assert seen.width_m == pytest.approx(0.05, abs=0.0015) and not seen.touches_edge
    leaning = _tubes([((0, 0, 0.8), (0.3, -0.5, 1), 0.02)])  # inclined in the image and towards the camera
    seen = silhouette_width(leaning, np.array([0, 0, 0.8]), np.array([0.3, -0.5, 1.0]))
    assert seen.width_m == pytest.approx(0.04, abs=0.0025)


def test_basal_diameter_from_the_silhouette_and_capped_at_the_parent():
    view = _tubes([((0, 0, 0.8), (0, 0, 1), 0.025), ((0, 0, 1.0), (1, 0, 0), 0.01)])
    skeleton = _skeleton()
    (measured,) = measure_branches((_branch(),), skeleton, trunk_diameter_m=0.05, view=view)
    assert measured.basal_diameter_source == "silhouette"
    assert measured.basal_diameter_mm == pytest.approx(20, abs=1.5)  # the skeleton said 40 mm
    (blind,) = measure_branches((_branch(),), skeleton, trunk_diameter_m=0.03)  # no view: the skeleton's 40 mm, capped
    assert blind.basal_diameter_source == "capped" and blind.basal_diameter_mm == pytest.approx(30)


def test_quality_flags_a_tree_cut_by_the_frame_and_implausible_values():
    view = _tubes([((0, 0, 0.8), (0, 0, 1), 0.025)])  # the tube runs out of the top of the image
    angle = np.random.default_rng(1).uniform(-np.pi / 2, np.pi / 2, 4000)  # the trunk's front half, no edge lost
    points = np.stack(
        [0.025 * np.sin(angle), -0.025 * np.cos(angle), np.random.default_rng(2).uniform(0, 1, 4000)], axis=1
    )
    trunk = fit_trunk_section(
        points, _skeleton(), height_m=0.3, view=view, config=TrunkFitConfig(sensor_edge_loss_px=0)
    )
    quality = assess_quality(trunk, (_branch(),), view)
    assert quality.height_truncated is True and str(quality.status).startswith("warn: height_truncated")
    assert quality.trunk_estimator == "silhouette" and quality.trunk_uncertainty_cm < 0.2
    odd = dataclasses.replace(_branch(), crotch_angle_deg=160.0, basal_diameter_source="capped")
    warnings = assess_quality(trunk, (odd,), None, QualityConfig()).warnings
    assert any("crotch angle" in w for w in warnings) and any("thicker than the trunk" in w for w in warnings)
    assert assess_quality(trunk, (), None).height_truncated is None  # no camera frame: unknown
    assert str(TraitQuality().status) == "ok"
