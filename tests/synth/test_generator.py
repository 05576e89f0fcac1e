import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.mesh import section_diameter
from datr_tools.synth.generator import CAMERA_AZIMUTH_DEG, TreeConfig, generate_tree

SEEDS = {"real2sim": (11, 12, 13), "procedural": (21, 22, 23)}
# Every feature on every tree, the strongest lean.
FEATURED = {
    "graft_union_probability": 1.0,
    "knee_probability": 1.0,
    "low_branch_probability": 1.0,
    "lean_range_deg": (5.0, 5.0),
}
MAX_LEAN = np.radians(5.0)

# The trees of the generator before the realism change (young trees, graft unions, lean, low
# branches), measured with its TreeConfig(mode=...): (mode, seed) -> (nodes, sum of positions (m),
# sum of radii (m), branch_count, dropped_branches).
V1_FINGERPRINTS = {
    ("real2sim", 0): (616, 1090.474041491, 6.058319809, 16, 1),
    ("real2sim", 1): (587, 1001.165774824, 8.280666039, 18, 1),
    ("real2sim", 2): (1106, 1485.130380252, 9.201941082, 37, 2),
    ("procedural", 0): (706, 1200.646068792, 6.211938032, 15, 0),
    ("procedural", 1): (1185, 1839.729766596, 13.050428554, 30, 1),
    ("procedural", 2): (1041, 1494.146401021, 8.15099227, 36, 0),
}


@pytest.fixture(scope="module")
def trees():
    return [generate_tree(seed, TreeConfig(mode=mode)) for mode, seeds in SEEDS.items() for seed in seeds]


@pytest.fixture(scope="module")
def featured():
    cases = (("real2sim", 11), ("real2sim", 23), ("procedural", 12), ("procedural", 22))
    return [generate_tree(seed, TreeConfig(mode=mode, **FEATURED)) for mode, seed in cases]


def _trunk(tree):
    nodes = tree.skeleton.branch_nodes(0)
    return tree.skeleton.positions_m[nodes], tree.skeleton.radii_m[nodes]


def _radius_at(tree, z):
    trunk, radii = _trunk(tree)
    return float(np.interp(z, trunk[:, 2], radii))


def test_same_seed_same_tree_other_seed_other_tree():
    a, b, c = generate_tree(5), generate_tree(5), generate_tree(6)
    assert np.array_equal(a.skeleton.positions_m, b.skeleton.positions_m)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and a.traits == b.traits and a.features() == b.features()
    assert a.skeleton.n_nodes != c.skeleton.n_nodes or not np.allclose(a.skeleton.positions_m, c.skeleton.positions_m)


def test_v1_reproduces_the_trees_before_the_realism_change():
    for (mode, seed), (nodes, positions, radii, count, dropped) in V1_FINGERPRINTS.items():
        tree = generate_tree(seed, TreeConfig.v1(mode=mode))
        assert tree.skeleton.n_nodes == nodes, (mode, seed)
        assert float(tree.skeleton.positions_m.sum()) == pytest.approx(positions, abs=1e-6)
        assert float(tree.skeleton.radii_m.sum()) == pytest.approx(radii, abs=1e-6)
        assert (tree.traits.branch_count, tree.dropped_branches) == (count, dropped)
        assert (tree.kind, tree.graft_union, tree.lean_deg, tree.low_branches) == ("mature", None, 0.0, 0)


def test_mixed_mode_draws_both_modes():
    modes = {generate_tree(seed, TreeConfig(mode="mixed", procedural_fraction=0.5)).mode for seed in range(8)}
    assert modes == {"real2sim", "procedural"}


def _in_kind_ranges(tree, config):
    young = tree.kind == "young"
    height = config.young_height_range_m if young else config.height_range_m
    diameter = config.young_trunk_diameter_range_cm if young else config.trunk_diameter_range_cm
    count = config.young_primary_count_range if young else config.primary_count_range
    traits = tree.traits
    # The lean lowers the top a little; branch tips and the leader's radius may rise above it.
    assert height[0] * np.cos(MAX_LEAN) - 0.01 <= traits.tree_height_m <= height[1] + 0.05
    assert diameter[0] - 1e-9 <= traits.trunk_diameter_cm <= diameter[1] + 1e-9
    assert count[0] <= traits.branch_count <= count[1]


def test_trees_stay_in_the_issue_ranges(trees):
    assert {tree.kind for tree in trees} == {"young", "mature"}
    for tree in trees:
        traits = tree.traits
        assert traits.method == "ground_truth"
        _in_kind_ranges(tree, tree.config)
        assert tree.skeleton.radii_m.min() >= 0.005 - 1e-12
        primaries = [b for b in traits.branches if b.order == 1]
        secondaries = [b for b in traits.branches if b.order == 2]
        assert secondaries, "second-order branches are generated"
        angles = np.array([b.crotch_angle_deg for b in primaries])
        assert np.mean((angles > 35) & (angles < 115)) >= 0.95
        json.dumps(tree.features())


def test_primaries_leave_the_trunk_where_allowed(trees, featured):
    for tree in trees + featured:
        trunk, radii = _trunk(tree)
        low = []
        for b in (b for b in tree.traits.branches if b.order == 1):
            assert b.basal_diameter_mm / 1000 <= 0.5 * 2 * np.interp(b.height_cm / 100, trunk[:, 2], radii) + 1e-6
            # Nodes are at most 1 cm from the drawn height; the lean and a knee lower them by < 0.5 cm.
            if b.height_cm < 43.5:
                assert 20.5 <= b.height_cm <= 41.0, (tree.seed, b.branch_id)
                low.append(b)
        assert len(low) == tree.low_branches


def test_young_trees_are_low_thin_and_sparse():
    young = [
        generate_tree(seed, TreeConfig(mode=mode, young_fraction=1.0))
        for mode in ("real2sim", "procedural")
        for seed in (31, 32, 33)
    ]
    lengths = []
    for tree in young:
        assert tree.kind == "young"
        _in_kind_ranges(tree, tree.config)
        assert 6 <= tree.traits.branch_count <= 20
        lengths += [b.length_cm for b in tree.traits.branches if b.order == 1 and b.counted]
    assert np.min(lengths) <= 25 and np.median(lengths) < 40


def test_graft_union_swells_the_trunk_smoothly():
    config = {
        "graft_union_probability": 1.0,
        "strong_graft_union_probability": 0.0,
        "knee_probability": 0.0,
        "lean_range_deg": (0.0, 0.0),
    }
    for mode, seed in (("real2sim", 41), ("real2sim", 42), ("procedural", 43)):
        tree = generate_tree(seed, TreeConfig(mode=mode, **config))
        union, (trunk, radii) = tree.graft_union, _trunk(tree)
        low, high = tree.config.graft_union_peak_ratio_range
        assert tree.config.graft_union_height_range_m[0] <= union.height_m <= tree.config.graft_union_height_range_m[1]
        peak = int(np.flatnonzero(np.isclose(trunk[:, 2], union.height_m, atol=1e-9, rtol=0))[0])
        # The plain, linearly tapering trunk, from above the swelling.
        plain = np.poly1d(
            np.polyfit(
                trunk[(trunk[:, 2] > 0.36) & (trunk[:, 2] < 0.44), 2],
                radii[(trunk[:, 2] > 0.36) & (trunk[:, 2] < 0.44)],
                1,
            )
        )
        assert radii[peak] / plain(union.height_m) == pytest.approx(union.peak_ratio, rel=2e-3)
        # The taper adds at most 6 % between the union and 35 cm.
        assert low * 0.997 <= radii[peak] / _radius_at(tree, 0.35) <= high * 1.06
        # A bulge, above the rootstock below and the scion above.
        assert radii[peak] > max(
            _radius_at(tree, union.height_m - 3 * union.width_m), _radius_at(tree, union.height_m + 3 * union.width_m)
        )
        assert 1.0 <= union.rootstock_ratio <= (1 + union.peak_ratio) / 2
        assert np.max(np.abs(np.diff(radii[trunk[:, 2] < 0.4]))) < 0.1 * radii[peak]  # smooth at node spacing


def test_lean_tilts_the_trunk_axis_by_the_drawn_angle(trees, featured):
    for tree in trees + featured:
        low, high = tree.config.lean_range_deg
        assert low <= tree.lean_deg <= high
        trunk, _ = _trunk(tree)
        # Above any knee and below the real trunk's own shape (45 cm), the trunk was vertical.
        straight = trunk[(trunk[:, 2] > 0.27) & (trunk[:, 2] < 0.43)]
        axis = straight[-1] - straight[0]
        assert np.degrees(np.arccos(axis[2] / np.linalg.norm(axis))) == pytest.approx(tree.lean_deg, abs=1e-6)
        if tree.lean_deg > 0.5:
            azimuth = np.degrees(np.arctan2(axis[1], axis[0]))
            assert (azimuth - tree.lean_azimuth_deg + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-3)


def test_forced_low_branches_leave_near_the_trunk_diameter_height_mostly_towards_the_camera(featured):
    for tree in featured:
        assert tree.low_branches >= 1
        sk = tree.skeleton
        low = [b for b in tree.traits.branches if b.order == 1 and b.height_cm < 43.5]
        assert len(low) == tree.low_branches
        towards = 0
        for b in low:
            points = sk.branch_polyline(b.branch_id)
            head = points[1] - points[0]  # branches are aimed by their first few centimetres
            azimuth = np.degrees(np.arctan2(head[1], head[0]))
            # 45 deg of spread; the lean turns a steep branch's azimuth by a few degrees more.
            towards += abs((azimuth - CAMERA_AZIMUTH_DEG + 180) % 360 - 180) <= 52
        assert 2 * towards >= len(low), tree.seed


def test_trunk_section_30_cm_up_matches_ground_truth(trees, featured):
    for tree in trees + featured:
        trunk, _ = _trunk(tree)
        centre = [np.interp(0.3, trunk[:, 2], trunk[:, k]) for k in range(2)]
        trunk_tube = tree.mesh.submesh([np.flatnonzero(tree.mesh.face_attributes["branch_id"] == 0)], append=True)
        diameter = section_diameter(trunk_tube, height_m=0.3, centre_xy=centre, search_radius_m=0.08)
        assert abs(100 * diameter - tree.traits.trunk_diameter_cm) < 0.1  # 1 mm
        if tree.low_branches == 0:  # nothing else is cut there
            diameter = section_diameter(tree.mesh, height_m=0.3, centre_xy=centre, search_radius_m=0.08)
            assert abs(100 * diameter - tree.traits.trunk_diameter_cm) < 0.1


def test_no_two_branches_intersect_beyond_their_joint(trees, featured):
    for tree in trees + featured:
        sk = tree.skeleton
        ids = np.unique(sk.branch_ids)
        samples = {
            b: (
                sk.branch_polyline(b),
                np.concatenate([[sk.radii_m[sk.branch_nodes(b)[0]]], sk.radii_m[sk.branch_nodes(b)]])
                if b
                else sk.radii_m[sk.branch_nodes(b)],
            )
            for b in ids
        }
        for b in ids[1:]:
            points, radii = samples[b]
            free = np.linalg.norm(points - points[0], axis=1) > 2 * radii[0] + 0.01  # beyond the parent's surface
            parent = sk.parent_branch(b)
            for other in ids:
                if other in (b, parent) or sk.parent_branch(other) == b:
                    continue
                other_points, other_radii = samples[other]
                distance, index = cKDTree(other_points).query(points[free])
                # node spacing 2 cm: a centreline sample can sit 1 cm from the true closest point
                assert np.all(distance > radii[free] + other_radii[index] - 0.011), (tree.seed, b, other)


def test_bad_config_is_rejected():
    with pytest.raises(DatrInputError, match="mode"):
        TreeConfig(mode="bonsai")
    with pytest.raises(DatrInputError, match="height_range_m"):
        TreeConfig(height_range_m=(3.0, 2.0))
    with pytest.raises(DatrInputError, match="young_primary_count_range"):
        TreeConfig(young_primary_count_range=(20, 6))
    with pytest.raises(DatrInputError, match="knee_probability"):
        TreeConfig(knee_probability=1.5)
    with pytest.raises(DatrInputError, match="graft_union_height_range_m"):
        TreeConfig(graft_union_height_range_m=(0.1, 0.28))
    with pytest.raises(DatrInputError, match="low_branch_lowest_point_m"):
        TreeConfig(low_branch_lowest_point_m=0.3)
    with pytest.raises(DatrInputError, match="non-negative"):
        generate_tree(-1)
