"""The whole tree's traits with and without an inferred crown."""

import dataclasses

import numpy as np

from datr_tools.crown.infer import CrownConfig, whole_tree_traits
from datr_tools.traits.definitions import TraitQuality, traits_from_skeleton


def test_a_tree_the_frame_holds_whole_keeps_its_values_with_their_spread(cut_tree):
    tree = cut_tree[0]
    measured = dataclasses.replace(traits_from_skeleton(tree.skeleton), quality=TraitQuality(height_truncated=False))
    config = CrownConfig(seen_count_variance_per_branch=0.1, seen_height_sd_m=0.02)
    whole = whole_tree_traits(measured, None, config)
    summary = whole.summary()
    assert summary["tree_height_m"] == summary["tree_height_seen_m"] == measured.tree_height_m
    assert summary["branch_count_seen"] == measured.branch_count
    assert summary["crown_inferred"] is False
    assert np.isclose(summary["branch_count_sd"], np.sqrt(0.1 * measured.branch_count))
    assert summary["tree_height_sd_m"] == 0.02


def test_a_cut_tree_without_a_crown_stays_a_lower_bound(cut_tree):
    tree = cut_tree[0]
    measured = dataclasses.replace(traits_from_skeleton(tree.skeleton), quality=TraitQuality(height_truncated=True))
    summary = whole_tree_traits(measured, None).summary()
    assert summary["crown_inferred"] is False
    assert np.isnan(summary["tree_height_sd_m"]) and np.isnan(summary["branch_count_sd"])
