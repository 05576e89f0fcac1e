import numpy as np
import pytest
import trimesh

from datr_tools.errors import DatrInputError
from datr_tools.skeleton import TreeSkeleton
from datr_tools.skeleton.levelsets import SkeletonConfig, fit_circle_2d, skeletonize
from datr_tools.skeleton.mesh import tube_mesh
from datr_tools.traits import traits_from_skeleton

# (height m, azimuth deg, elevation deg, length m); the last is a 6 cm stub
PRIMARIES = [
    (0.55, 0, 0, 0.45),
    (0.80, 130, 10, 0.40),
    (1.05, 250, -5, 0.35),
    (1.30, 20, 20, 0.30),
    (0.95, 60, 0, 0.06),
]


def _polyline(start, direction, length, spacing=0.02):
    s = np.linspace(0, length, max(2, int(round(length / spacing)) + 1))
    return start + np.outer(s, direction)


def _direction(azimuth, elevation):
    a, e = np.radians(azimuth), np.radians(elevation)
    return np.array([np.cos(a) * np.cos(e), np.sin(a) * np.cos(e), np.sin(e)])


def hand_built_tree() -> TreeSkeleton:
    """A 1.6 m trunk (radius 2.5 -> 1.2 cm), four primaries, a 6 cm stub, one secondary on the first primary."""
    trunk = _polyline(np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.6)
    positions, radii = [trunk], [np.linspace(0.025, 0.012, len(trunk))]
    parents, branch_ids, orders = (
        [np.arange(-1, len(trunk) - 1)],
        [np.zeros(len(trunk), int)],
        [np.zeros(len(trunk), int)],
    )
    count = len(trunk)
    starts = {}
    for branch, (height, azimuth, elevation, length) in enumerate(PRIMARIES, start=1):
        node = int(round(height / 0.02))
        line = _polyline(trunk[node], _direction(azimuth, elevation), length)[1:]
        positions.append(line)
        radii.append(np.linspace(0.008, 0.005, len(line)))
        parents.append(np.concatenate([[node], count + np.arange(len(line) - 1)]))
        branch_ids.append(np.full(len(line), branch))
        orders.append(np.ones(len(line), int))
        starts[branch] = count
        count += len(line)
    node = starts[1] + 12  # 26 cm along the first primary
    line = _polyline(np.concatenate(positions)[node], _direction(60, 30), 0.2)[1:]
    positions.append(line)
    radii.append(np.full(len(line), 0.005))
    parents.append(np.concatenate([[node], count + np.arange(len(line) - 1)]))
    branch_ids.append(np.full(len(line), len(PRIMARIES) + 1))
    orders.append(np.full(len(line), 2))
    return TreeSkeleton(
        np.concatenate(positions),
        np.concatenate(radii),
        np.concatenate(parents),
        np.concatenate(branch_ids),
        np.concatenate(orders),
    )


@pytest.fixture(scope="module")
def tree():
    skeleton = hand_built_tree()
    points = np.asarray(trimesh.sample.sample_surface(tube_mesh(skeleton), 15000, seed=3)[0])
    return skeleton, points


def test_fit_circle_is_exact_on_a_half_arc():
    angle = np.linspace(0, np.pi, 40)
    centre, radius = fit_circle_2d(np.stack([0.3 + 0.02 * np.cos(angle), -0.1 + 0.02 * np.sin(angle)], axis=1))
    np.testing.assert_allclose(centre, [0.3, -0.1], atol=1e-12)
    assert radius == pytest.approx(0.02)


def test_skeleton_of_a_hand_built_tree(tree):
    truth, points = tree
    result = skeletonize(points)
    skeleton = result.skeleton
    traits = traits_from_skeleton(skeleton)
    assert traits.branch_count == traits_from_skeleton(truth).branch_count == 4
    trunk = skeleton.branch_nodes(0)
    assert skeleton.positions_m[trunk, 2].max() == pytest.approx(1.6 + 0.012, abs=0.02)
    off_axis = np.linalg.norm(skeleton.positions_m[trunk, :2], axis=1)
    assert np.median(off_axis) < 0.002 and off_axis.max() < 0.02  # junction pieces lean towards their branch
    low_trunk = trunk[(skeleton.positions_m[trunk, 2] > 0.1) & (skeleton.positions_m[trunk, 2] < 0.4)]
    assert np.median(skeleton.radii_m[low_trunk]) == pytest.approx(0.0235, rel=0.05)
    primaries = sorted((b for b in traits.branches if b.counted), key=lambda b: b.height_cm)
    for found, (height, _, _, length) in zip(primaries, sorted(PRIMARIES[:4]), strict=False):
        assert found.height_cm == pytest.approx(100 * height, abs=3)
        assert found.length_cm == pytest.approx(100 * length, abs=3)
    assert [b.order for b in traits.branches].count(2) == 1
    assert result.point_nodes.shape == (len(points),) and (result.point_nodes >= 0).mean() > 0.95


def test_a_branch_with_a_hidden_base_still_hangs_from_the_trunk(tree):
    _, points = tree
    height, azimuth, _, _ = PRIMARIES[1]
    base = np.array([0, 0, height])
    along = (points - base) @ _direction(azimuth, 10)
    near_axis = np.linalg.norm((points - base) - np.outer(along, _direction(azimuth, 10)), axis=1) < 0.02
    hidden = near_axis & (along > 0.02) & (along < 0.14)  # 12 cm of the branch behind an occluder
    traits = traits_from_skeleton(skeletonize(points[~hidden]).skeleton)
    assert traits.branch_count == 4
    found = min((b for b in traits.branches if b.counted), key=lambda b: abs(b.height_cm - 100 * height))
    assert found.order == 1 and found.height_cm == pytest.approx(100 * height, abs=4)


def test_bumps_and_noise_do_not_make_branches(tree):
    _, points = tree
    rng = np.random.default_rng(1)
    bumps = np.concatenate([[0.027, 0, z] + rng.normal(0, 0.003, (40, 3)) for z in (0.3, 0.7, 1.2)])
    result = skeletonize(np.concatenate([points, bumps + rng.normal(0, 0.001, bumps.shape)]))
    assert traits_from_skeleton(result.skeleton).branch_count == 4
    assert all(
        b.length_cm > SkeletonConfig().min_twig_length_cm for b in traits_from_skeleton(result.skeleton).branches
    )


def test_too_few_points_is_an_input_error():
    with pytest.raises(DatrInputError, match="too few points"):
        skeletonize(np.zeros((5, 3)))
