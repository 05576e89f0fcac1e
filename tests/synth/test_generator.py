import numpy as np
import pytest
from scipy.spatial import cKDTree

from datr_tools.errors import DatrInputError
from datr_tools.synth.generator import TreeConfig, generate_tree
from datr_tools.synth.mesh import section_diameter

SEEDS = {"real2sim": (11, 12, 13), "procedural": (21, 22, 23)}


@pytest.fixture(scope="module")
def trees():
    return [generate_tree(seed, TreeConfig(mode=mode)) for mode, seeds in SEEDS.items() for seed in seeds]


def test_same_seed_same_tree_other_seed_other_tree():
    a, b, c = generate_tree(5), generate_tree(5), generate_tree(6)
    assert np.array_equal(a.skeleton.positions_m, b.skeleton.positions_m)
    assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and a.traits == b.traits
    assert a.skeleton.n_nodes != c.skeleton.n_nodes or not np.allclose(a.skeleton.positions_m, c.skeleton.positions_m)


def test_mixed_mode_draws_both_modes():
    modes = {generate_tree(seed, TreeConfig(mode="mixed", procedural_fraction=0.5)).mode for seed in range(8)}
    assert modes == {"real2sim", "procedural"}


def test_trees_stay_in_the_issue_ranges(trees):
    for tree in trees:
        traits = tree.traits
        assert traits.method == "ground_truth"
        assert 2.5 <= traits.tree_height_m <= 3.9
        assert 3.5 <= traits.trunk_diameter_cm <= 7.0
        assert 15 <= traits.branch_count <= 45
        assert tree.skeleton.radii_m.min() >= 0.005 - 1e-12
        primaries = [b for b in traits.branches if b.order == 1]
        secondaries = [b for b in traits.branches if b.order == 2]
        assert secondaries, "second-order branches are generated"
        angles = np.array([b.crotch_angle_deg for b in primaries])
        assert np.mean((angles > 35) & (angles < 115)) >= 0.95
        for b in primaries:
            trunk_diameter_there = 2 * np.interp(b.height_cm / 100, tree.skeleton.positions_m[tree.skeleton.branch_nodes(0), 2],
                                                 tree.skeleton.radii_m[tree.skeleton.branch_nodes(0)])
            assert b.basal_diameter_mm / 1000 <= 0.5 * trunk_diameter_there + 1e-6
            assert b.height_cm >= 44.0


def test_trunk_section_30_cm_up_matches_ground_truth(trees):
    for tree in trees:
        trunk = tree.skeleton.positions_m[tree.skeleton.branch_nodes(0)]
        centre = [np.interp(0.3, trunk[:, 2], trunk[:, k]) for k in range(2)]
        diameter = section_diameter(tree.mesh, height_m=0.3, centre_xy=centre, search_radius_m=0.08)
        assert abs(100 * diameter - tree.traits.trunk_diameter_cm) < 0.1  # 1 mm


def test_no_two_branches_intersect_beyond_their_joint(trees):
    for tree in trees:
        sk = tree.skeleton
        ids = np.unique(sk.branch_ids)
        samples = {b: (sk.branch_polyline(b), np.concatenate([[sk.radii_m[sk.branch_nodes(b)[0]]], sk.radii_m[sk.branch_nodes(b)]]) if b else sk.radii_m[sk.branch_nodes(b)]) for b in ids}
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
    with pytest.raises(DatrInputError, match="non-negative"):
        generate_tree(-1)
