import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.skeleton import TreeSkeleton
from datr_tools.traits.trunk import TrunkFitConfig, fit_trunk_section

RADIUS = 0.025


def _trunk_skeleton(height=1.0):
    z = np.linspace(0, height, 51)
    positions = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
    return TreeSkeleton(positions, np.full(len(z), 0.02), np.arange(-1, len(z) - 1), np.zeros(len(z)), np.zeros(len(z)))


def _cylinder(arc_deg=360.0, n=6000, seed=0, depth_noise=0.0, squash=1.0):
    """Points on a vertical trunk of RADIUS between 0.1 and 0.6 m, over ``arc_deg`` facing a camera on +x.

    ``squash`` < 1 and ``depth_noise`` (m) model stereo depth: the visible side flattened and
    noisy along the viewing direction (x), its silhouette (y) unchanged.
    """
    rng = np.random.default_rng(seed)
    angle = np.radians(rng.uniform(-arc_deg / 2, arc_deg / 2, n))
    x = RADIUS * np.cos(angle) * squash + rng.normal(0, depth_noise, n)
    return np.stack([x, RADIUS * np.sin(angle), rng.uniform(0.1, 0.6, n)], axis=1)


def test_full_ring_and_half_arc_give_the_diameter():
    skeleton = _trunk_skeleton()
    for arc in (360, 180, 140):
        fit = fit_trunk_section(_cylinder(arc), skeleton, height_m=0.3)
        assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.005), arc
        assert "11 RANSAC circle fits" in fit.method
    assert fit.arc_coverage_deg == pytest.approx(140, abs=3)
    np.testing.assert_allclose(fit.centre_m, [0, 0, 0.3], atol=1e-3)
    assert np.linalg.norm(fit.circle_points_m() - [0, 0, 0.3], axis=1) == pytest.approx(RADIUS, abs=1e-4)


def test_a_branch_at_the_measuring_height_does_not_spoil_the_fit():
    rng = np.random.default_rng(1)
    s = rng.uniform(0.02, 0.3, 3000)
    branch = np.stack([s, np.zeros_like(s), 0.3 + 0.3 * s], axis=1)
    around = rng.normal(0, 1, (3000, 3))
    around -= np.outer(around @ [0.96, 0, 0.29], [0.96, 0, 0.29])
    branch += 0.012 * around / np.linalg.norm(around, axis=1, keepdims=True)
    fit = fit_trunk_section(np.concatenate([_cylinder(180), branch]), _trunk_skeleton(), height_m=0.3)
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.02)


def test_a_flattened_noisy_arc_falls_back_on_its_width():
    points = _cylinder(180, depth_noise=0.003, squash=0.5)
    fit = fit_trunk_section(points, _trunk_skeleton(), height_m=0.3)
    assert "chord widths" in fit.method and not fit.method.endswith(" 0 chord widths")
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, rel=0.05)
    circle_only = fit_trunk_section(points, _trunk_skeleton(), height_m=0.3, config=TrunkFitConfig(width_tolerance=10.0))
    assert abs(circle_only.diameter_cm - 200 * RADIUS) > abs(fit.diameter_cm - 200 * RADIUS)


def test_ellipse_model_and_errors():
    fit = fit_trunk_section(_cylinder(360), _trunk_skeleton(), height_m=0.3, config=TrunkFitConfig(model="ellipse", window_cm=0))
    assert fit.diameter_cm == pytest.approx(200 * RADIUS, abs=0.01)
    assert list(fit.slice_diameters_cm) == [30.0]
    with pytest.raises(DatrInputError, match="lower than 30 cm"):
        fit_trunk_section(_cylinder(360), _trunk_skeleton(height=0.2), height_m=0.3)
    with pytest.raises(DatrInputError, match="no slice"):
        fit_trunk_section(_cylinder(360) + [0.5, 0, 0], _trunk_skeleton(), height_m=0.3)
    with pytest.raises(DatrInputError, match="circle"):
        TrunkFitConfig(model="spline")
