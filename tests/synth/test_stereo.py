import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import zed_x_mini_4mm
from datr_tools.synth.stereo import StereoConfig, depth_sigma_m, simulate_stereo

CAMERA = zed_x_mini_4mm(resolution_scale=0.25)  # 300 x 480
NOISE_ONLY = StereoConfig(fattening_px=0, sky_spurious_fraction=0)


@pytest.mark.parametrize("z", [1.0, 2.0, 4.0, 6.0])
def test_depth_error_spread_follows_sigma_z(z):
    depth = np.full(CAMERA.shape, z, np.float32)
    errors = simulate_stereo(depth, CAMERA, NOISE_ONLY, seed=1).depth_m - z
    expected = z**2 * NOISE_ONLY.disparity_noise_for(CAMERA) / (CAMERA.fx * CAMERA.baseline_m)
    assert depth_sigma_m(z, CAMERA, NOISE_ONLY) == pytest.approx(expected)
    assert np.std(errors) == pytest.approx(expected, rel=0.2)
    assert abs(np.mean(errors)) < 0.2 * expected


def test_sigma_z_does_not_depend_on_resolution():
    full = zed_x_mini_4mm()
    assert depth_sigma_m(2.0, full) == pytest.approx(depth_sigma_m(2.0, CAMERA))


def test_thin_branch_fattens_against_far_background_and_sky():
    depth = np.zeros(CAMERA.shape, np.float32)
    depth[240:, :] = 6.0  # far background in the lower half, sky above
    depth[:, 148:152] = 1.5  # a 4-px branch in front of both
    result = simulate_stereo(depth, CAMERA, StereoConfig(disparity_noise_px=0, sky_spurious_fraction=0), seed=2)
    reach = StereoConfig().fattening_px * 0.25
    columns = np.flatnonzero(result.fattened[100])
    assert len(columns) > 0 and columns.min() >= 148 - reach - 1 and columns.max() <= 151 + reach + 1
    # The branch (columns 148-151) fattens by 1 or 2 px (the reach varies by region).
    near_branch, away = np.zeros(CAMERA.shape, bool), np.ones(CAMERA.shape, bool)
    near_branch[:, 147:153] = True
    away[:, 144:156] = False
    assert np.allclose(result.depth_m[result.fattened & near_branch], 1.5)
    # Away from it only the sky just above the far background takes that background's depth.
    rows = np.nonzero(result.fattened & away)[0]
    assert len(rows) and np.all(np.abs(rows - 240) <= reach + 1)
    assert np.allclose(result.depth_m[result.fattened & away], 6.0)
    # Far from the branch the sky stays invalid and the background keeps its depth.
    assert np.all(result.depth_m[:200, :100] == 0)
    assert np.allclose(result.depth_m[300:, :100], 6.0)


def test_sky_gets_spurious_depth_only_near_branches():
    depth = np.zeros(CAMERA.shape, np.float32)
    depth[:, 148:152] = 2.0
    config = StereoConfig(disparity_noise_px=0, fattening_px=0, sky_spurious_fraction=0.5)
    result = simulate_stereo(depth, CAMERA, config, seed=3)
    assert result.spurious.any()
    columns = np.nonzero(result.spurious)[1]
    assert np.all(np.abs(columns - 150) <= config.sky_spurious_reach_px * 0.25 + 2)
    assert np.all(result.depth_m[result.spurious] >= 2.0)
    assert np.mean(result.depth_m[:, :100] == 0) == 1.0


def test_range_limit_invalidates_far_depth():
    depth = np.full(CAMERA.shape, 12.0, np.float32)  # 9 sigma_z beyond the 8 m limit
    assert np.all(simulate_stereo(depth, CAMERA, NOISE_ONLY, seed=4).depth_m == 0)


def test_same_seed_same_depth():
    depth = np.full(CAMERA.shape, 3.0, np.float32)
    depth[:100] = 0
    a = simulate_stereo(depth, CAMERA, seed=5).depth_m
    assert np.array_equal(a, simulate_stereo(depth, CAMERA, seed=5).depth_m)
    assert not np.array_equal(a, simulate_stereo(depth, CAMERA, seed=6).depth_m)


def test_wrong_shape_is_rejected():
    with pytest.raises(DatrInputError, match="shape"):
        simulate_stereo(np.ones((10, 10)), CAMERA, seed=0)


FULL = zed_x_mini_4mm()  # the edge band is a few full-sensor pixels: test it at full resolution


def _trunk_and_branch():
    """A 60-px trunk and an 8-px branch at 1.4 m in front of a background 4 m away."""
    depth = np.full(FULL.shape, 4.0, np.float32)
    depth[:, 600:660] = 1.4
    depth[400:408, 660:900] = 1.4
    return depth


def test_foreground_edges_lose_their_depth_and_thin_structures_fly_and_stray():
    depth = _trunk_and_branch()
    config = StereoConfig(disparity_noise_px=0, fattening_px=0, sky_spurious_fraction=0, foot_stray_probability=0)
    labels = np.where(depth < 2, 1, 3).astype(np.uint8)  # the tree, the ground behind it
    result = simulate_stereo(depth, FULL, config, seed=8, labels=labels)
    row = result.depth_m[1000, 590:670]
    lost = np.flatnonzero(row[10:70] == 0)  # columns of the trunk without depth
    assert 0 < len(lost) <= 2 * 4 + 2 and set(lost) <= set(range(5)) | set(range(55, 60))
    assert np.all(row[10 + 5 : 10 + 55] == pytest.approx(1.4))  # the trunk's inside keeps its depth
    assert not result.flying[:, 600:660].any()  # the trunk is not thin: no flying pixels there
    branch = result.flying[390:420, 700:880]
    assert branch.any()
    flying = result.depth_m[result.flying]
    assert np.all(
        (flying > 1.4) & (flying < 1.4 + config.flying_reach_m + 1e-6)
    )  # between the edge and what lies behind
    strays = result.depth_m[result.stray]
    assert result.stray.any() and np.all((strays >= 1.4 + 0.08 - 1e-4) & (strays <= 1.4 + 0.35 + 1e-4))


def test_the_first_stereo_model_is_kept():
    depth = _trunk_and_branch()
    old = simulate_stereo(depth, FULL, StereoConfig.v1(), seed=9)
    assert not (old.edge_lost.any() or old.flying.any() or old.stray.any())
    noise_only = StereoConfig.v1(fattening_px=0, sky_spurious_fraction=0)
    a = simulate_stereo(depth, FULL, noise_only, seed=9).depth_m
    b = simulate_stereo(
        depth,
        FULL,
        StereoConfig(
            fattening_px=0,
            sky_spurious_fraction=0,
            disparity_noise_px=0.2,
            edge_loss_px=(0, 0),
            flying_fraction=0,
            stray_fraction=0,
            foot_stray_probability=0,
        ),
        seed=9,
    ).depth_m
    assert np.array_equal(a, b)
    with pytest.raises(DatrInputError, match="edge_loss_px"):
        StereoConfig(edge_loss_px=(3.0, 1.0))
