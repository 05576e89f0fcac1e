import numpy as np
import pytest

from datr_tools.skeleton import TreeSkeleton
from datr_tools.traits import TraitConfig, traits_from_skeleton


def _tree():
    """A 2 m vertical trunk (radius 3 cm -> 2 cm) with a horizontal 50 cm branch at 1 m and a 5 cm stub."""
    trunk_z = np.linspace(0, 2.0, 21)
    positions = [[0, 0, z] for z in trunk_z]
    radii = list(np.linspace(0.03, 0.02, 21))
    parents = [-1] + list(range(20))
    branch_ids = [0] * 21
    orders = [0] * 21
    for x in np.linspace(0.05, 0.5, 10):  # branch 1 from trunk node 10 (z = 1 m)
        positions.append([x, 0, 1.0])
        radii.append(0.01)
        parents.append(10 if x == 0.05 else len(positions) - 2)
        branch_ids.append(1)
        orders.append(1)
    for y in (0.025, 0.05):  # branch 2: 5 cm stub at z = 0.5 m, pointing 45 deg up
        positions.append([0, y, 0.5 + y])
        radii.append(0.005)
        parents.append(5 if y == 0.025 else len(positions) - 2)
        branch_ids.append(2)
        orders.append(1)
    return TreeSkeleton(np.array(positions), np.array(radii), parents, branch_ids, orders)


def test_traits_of_a_hand_built_tree():
    traits = traits_from_skeleton(_tree())
    assert traits.trunk_diameter_cm == pytest.approx(100 * 2 * (0.03 - 0.01 * 0.15), abs=1e-9)
    assert traits.tree_height_m == pytest.approx(2.02)
    assert traits.branch_count == 1  # the 7 cm stub is below min_branch_length_cm
    branch, stub = traits.branches
    assert branch.length_cm == pytest.approx(50.0)
    assert branch.crotch_angle_deg == pytest.approx(90.0)
    assert branch.height_cm == pytest.approx(100.0)
    assert branch.basal_diameter_mm == pytest.approx(20.0)
    assert stub.crotch_angle_deg == pytest.approx(45.0)
    assert not stub.counted


def test_thresholds_are_configuration():
    traits = traits_from_skeleton(_tree(), TraitConfig(min_branch_length_cm=5.0, trunk_diameter_height_cm=100.0))
    assert traits.branch_count == 2
    assert traits.trunk_diameter_cm == pytest.approx(5.0)


def test_skeleton_json_roundtrip(tmp_path):
    skeleton = _tree()
    again = TreeSkeleton.load(skeleton.save(tmp_path / "skeleton.json"))
    np.testing.assert_array_equal(again.positions_m, skeleton.positions_m)
    assert again.to_networkx().number_of_edges() == skeleton.n_nodes - 1
