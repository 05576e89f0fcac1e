import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.evaluate.metrics import (
    MetricConfig,
    chamfer_distance,
    error_statistics,
    fscore,
    geometry_scores,
    icp_align,
    jensen_shannon_divergence,
    jsd_grid,
    subsample,
    uncovered_fraction,
)


def _plane(n=20, spacing=0.01, z=0.0):
    u, v = np.meshgrid(np.arange(n) * spacing, np.arange(n) * spacing)
    return np.stack([u.ravel(), v.ravel(), np.full(u.size, z)], axis=1)


def test_chamfer_by_hand():
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    # mean_a d(a, B) = 1; mean_b d(b, A) = (1 + 3) / 2 = 2
    assert chamfer_distance(a, b) == pytest.approx(3.0)
    assert chamfer_distance(b, a) == pytest.approx(3.0)
    # squared: 1 + (1 + 9) / 2
    assert chamfer_distance(a, b, squared=True) == pytest.approx(6.0)


def test_chamfer_of_offset_planes_is_twice_the_offset():
    plane = _plane()
    assert chamfer_distance(plane, plane) == 0.0
    assert chamfer_distance(plane, plane + [0, 0, 0.004]) == pytest.approx(0.008)


def test_jsd_identical_is_zero_and_disjoint_is_one():
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(500, 3))
    assert jensen_shannon_divergence(cloud, cloud) == pytest.approx(0.0, abs=1e-12)
    far = rng.normal(scale=0.1, size=(300, 3))
    assert jensen_shannon_divergence(far, far + [10.0, 0, 0]) == pytest.approx(1.0)


def test_jsd_is_symmetric_and_between_zero_and_one():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(400, 3)), rng.normal(size=(400, 3)) + [0.5, 0, 0]
    value = jensen_shannon_divergence(a, b)
    assert 0.0 < value < 1.0
    assert value == pytest.approx(jensen_shannon_divergence(b, a))


def test_jsd_uses_one_shared_normalisation():
    """An offset between the clouds must show: the two are not centred separately."""
    cloud = np.random.default_rng(2).uniform(-1, 1, size=(2000, 3))
    assert jensen_shannon_divergence(cloud, cloud + [0.5, 0, 0]) > 0.2
    # a common similarity leaves the value unchanged
    b = cloud + [0.5, 0, 0]
    assert jensen_shannon_divergence(3 * cloud + 7, 3 * b + 7) == pytest.approx(jensen_shannon_divergence(cloud, b))


def test_jsd_grid_is_achlioptas_28_cubed_inside_the_sphere():
    grid = jsd_grid(28)
    assert np.all(np.linalg.norm(grid, axis=1) <= 0.5)
    spacing = np.diff(np.unique(grid[:, 0]))
    np.testing.assert_allclose(spacing, 1 / 27)  # 28 points over [-0.5, 0.5] per axis
    assert 0.4 * 28**3 < len(grid) < 0.55 * 28**3  # a sphere fills ~52 % of its cube


def test_fscore_and_uncovered_fraction():
    plane = _plane()
    assert fscore(plane, plane, 0.01) == 1.0
    shifted = plane + [0, 0, 0.015]
    assert fscore(shifted, plane, 0.01) == 0.0
    assert fscore(shifted, plane, 0.02) == 1.0
    gt = np.concatenate([plane, plane + [5.0, 0, 0]])
    assert uncovered_fraction(plane, gt, 0.05) == pytest.approx(0.5)
    # precision 1, recall 0.5 -> F = 2/3
    assert fscore(plane, gt, 0.01) == pytest.approx(2 / 3)


def test_subsample_has_fixed_count_and_seed():
    cloud = np.random.default_rng(3).normal(size=(100, 3))
    assert subsample(cloud, 50, seed=4).shape == (50, 3)
    np.testing.assert_array_equal(subsample(cloud, 50, seed=4), subsample(cloud, 50, seed=4))
    assert subsample(cloud, 300, seed=4).shape == (300, 3)  # with replacement when short
    with pytest.raises(DatrInputError):
        subsample(np.zeros((0, 3)), 10)


def test_icp_recovers_a_small_rigid_motion():
    rng = np.random.default_rng(5)
    target = rng.uniform(-0.5, 0.5, size=(3000, 3)) * [1, 0.5, 2]
    angle = np.radians(2.0)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    source = target @ rotation.T + [0.01, -0.005, 0.004]
    aligned, transform = icp_align(source, target, config=MetricConfig(icp_max_iterations=100))
    assert chamfer_distance(aligned, target) < 0.1 * chamfer_distance(source, target)
    assert not np.allclose(transform, np.eye(4))


def test_geometry_scores_are_reproducible_from_the_returned_clouds():
    rng = np.random.default_rng(6)
    gt = rng.uniform(0, 1, size=(5000, 3))
    recon = gt[:3000] + rng.normal(scale=0.003, size=(3000, 3))
    config = MetricConfig(n_points=1024)
    scores = geometry_scores(recon, gt, config=config)
    assert scores.reconstruction_points.shape == scores.ground_truth_points.shape == (1024, 3)
    assert scores.cd_l2_m == pytest.approx(chamfer_distance(scores.reconstruction_points, scores.ground_truth_points))
    row = scores.as_row()
    assert set(row) >= {"cd_l2_m", "cd_l2_sq_m2", "jsd", "fscore_1cm", "fscore_2cm", "gt_uncovered_5cm"}
    # a perfect reconstruction beats a noisy one
    assert geometry_scores(gt, gt, config=config).cd_l2_m < scores.cd_l2_m + 0.01


def test_error_statistics_by_hand():
    stats = error_statistics([1.0, 2.0, np.nan], [2.0, 2.0, 4.0])
    # absolute errors [1, 0]; percentage errors [50, 0]; the NaN tree failed
    assert stats["mae"] == pytest.approx(0.5)
    assert stats["mae_std"] == pytest.approx(0.5)
    assert stats["mae_p75"] == pytest.approx(0.75)
    assert stats["mape_pct"] == pytest.approx(25.0)
    assert stats["mape_p75_pct"] == pytest.approx(37.5)
    assert (stats["n"], stats["n_failed"]) == (2, 1)
    assert np.isnan(error_statistics([np.nan], [1.0])["mae"])
