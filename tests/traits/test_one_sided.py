"""Traits from one-sided scans without a camera: the five real seed skeletons (datr_tools/data/seeds,
the shared AppleQSM trees) meshed by the data engine's tube mesher and scanned from one side by
parallel rays (one pass of a mobile laser scanner: the first surface each ray meets), clean and
with 2 mm noise. No camera view comes with the points: the trunk is measured on them alone."""

import numpy as np
import pytest

from datr_tools.skeleton.mesh import tube_mesh
from datr_tools.synth.seeds import load_seed_skeleton, seed_paths
from datr_tools.traits.definitions import traits_from_skeleton
from datr_tools.traits.extract import extract_traits

SPACING_M = 0.004  # between the scanner's rays


@pytest.fixture(scope="module")
def seed_trees():
    """(name, mesh, ground-truth traits) of each seed tree."""
    trees = []
    for path in seed_paths():
        skeleton = load_seed_skeleton(path)
        trees.append((path.stem, tube_mesh(skeleton), traits_from_skeleton(skeleton)))
    return trees


def one_sided_scan(mesh, *, azimuth_deg: float, noise_m: float = 0.0, seed: int = 0) -> np.ndarray:
    """The surface points parallel horizontal rays from one side meet first, shape (K, 3).

    The rays travel towards the trunk axis from ``azimuth_deg``, ``SPACING_M`` apart on a grid
    covering the tree; ``noise_m`` of Gaussian noise is added to every coordinate."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.asarray(mesh.vertices, dtype=np.float32)),
        o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
    )
    azimuth = np.radians(azimuth_deg)
    inward = -np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    across = np.array([-inward[1], inward[0], 0.0])
    low, high = mesh.bounds
    half_width = float(np.max(np.abs(np.concatenate([low[:2], high[:2]]))))
    lateral, height = np.meshgrid(
        np.arange(-half_width, half_width, SPACING_M), np.arange(low[2], high[2], SPACING_M), indexing="ij"
    )
    origins = -2 * half_width * inward + lateral.reshape(-1, 1) * across + np.outer(height.reshape(-1), [0, 0, 1])
    rays = np.hstack([origins, np.tile(inward, (len(origins), 1))]).astype(np.float32)
    distance = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    hit = np.isfinite(distance)
    points = origins[hit] + distance[hit, None] * inward
    return points + np.random.default_rng(seed).normal(0.0, noise_m, points.shape) if noise_m else points


@pytest.mark.parametrize("azimuth_deg", [30.0, 210.0])
def test_one_sided_clean_scans_give_the_trunk_diameter_and_most_branches(seed_trees, azimuth_deg):
    trunk_errors, branch_errors = [], []
    for name, mesh, truth in seed_trees:
        found = extract_traits(one_sided_scan(mesh, azimuth_deg=azimuth_deg)).traits
        trunk_errors.append(abs(found.trunk_diameter_cm - truth.trunk_diameter_cm))
        branch_errors.append(abs(found.branch_count - truth.branch_count))
        # the primaries behind the trunk are estimated, what was measured is kept beside them
        assert found.whole.branch_count_seen < found.branch_count, name
        assert any(
            w.startswith("branch_count estimated: the trunk is seen from one side") for w in found.quality.warnings
        )
        assert found.quality.trunk_estimator == "circle", name  # a clean arc's circle, not the extent
        assert trunk_errors[-1] <= 0.3, (name, found.trunk_diameter_cm, truth.trunk_diameter_cm)
        # tree5 has no branch within 10 cm of the measuring height: nothing to interpolate across
        assert not (name == "tree5" and found.quality.trunk_interpolated), found.trunk["method"]
    assert np.mean(trunk_errors) <= 0.1, trunk_errors
    assert np.mean(branch_errors) <= 3, branch_errors


def test_one_sided_scans_with_2_mm_noise(seed_trees):
    errors = []
    for k, (_, mesh, truth) in enumerate(seed_trees):
        points = one_sided_scan(mesh, azimuth_deg=120.0, noise_m=0.002, seed=k)
        found = extract_traits(points).traits
        errors.append(abs(found.trunk_diameter_cm - truth.trunk_diameter_cm))
    assert np.mean(errors) <= 0.4, errors
