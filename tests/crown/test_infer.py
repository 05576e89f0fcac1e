"""The whole tree's traits with and without an inferred crown."""

import dataclasses

import numpy as np
import pytest

from datr_tools.crown.infer import CrownConfig, whole_tree_traits
from datr_tools.errors import DatrInputError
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


def test_a_leader_outside_a_tapering_leaders_range_flags_the_crown():
    """A 0.8 cm leader at the frame's edge on a 3.1 cm trunk (the skeleton followed a side branch
    to the edge) and a leader wider than the trunk are flagged; a 2.4 cm one on that trunk is not."""
    from types import SimpleNamespace

    from datr_tools.crown.infer import UNCERTAIN, CrownConfig, leader_warnings

    seen = lambda exit_cm: SimpleNamespace(exit_diameter_m=exit_cm / 100, trunk_diameter_m=0.031)
    assert leader_warnings(seen(2.4), CrownConfig()) == ()
    (lost,) = leader_warnings(seen(0.8), CrownConfig())
    assert lost.startswith(f"{UNCERTAIN}: the leader at the frame's edge reads 0.8 cm for a 3.1 cm trunk")
    assert leader_warnings(seen(3.9), CrownConfig())
    assert leader_warnings(seen(0.8), CrownConfig(leader_ratio_range=(0.2, 1.0))) == ()
    with pytest.raises(DatrInputError, match="leader_ratio_range"):
        CrownConfig(leader_ratio_range=(0.9, 0.5))


def test_a_lost_leader_is_read_as_every_leader_a_tapering_tree_can_have(cut_tree):
    """The seen leader reads 0.2 of the trunk (a side branch followed to the edge): the prior is
    asked with leaders across the plausible range, each tapering from the trunk to its exit
    diameter, and the shipped library's crowns for them spread wider than for the lost leader
    alone (r2s_87000_0000: 1.66 +- 0.03 m for 3.53 m before)."""
    from datr_tools.crown.infer import PLAUSIBLE_LEADERS, plausible_leaders, prior_crowns

    _, _, _, features, _ = cut_tree
    config = CrownConfig()
    assert plausible_leaders(features, config) == [features]  # the generated tree's own leader
    lost = dataclasses.replace(features, exit_diameter_m=0.2 * features.trunk_diameter_m)
    leaders = plausible_leaders(lost, config)
    ratios = [one.exit_diameter_m / lost.trunk_diameter_m for one in leaders]
    assert len(leaders) == PLAUSIBLE_LEADERS and np.allclose(ratios, np.linspace(0.4, 1.0, PLAUSIBLE_LEADERS))
    assert all(one.taper_per_m <= 0 for one in leaders) and leaders[-1].taper_per_m == 0
    assert lost.exit_diameter_m == 0.2 * features.trunk_diameter_m  # the input is left as it is

    def height_spread(trees):
        return float(np.std([crown.leader[0] for one in trees for crown in prior_crowns(one, config, samples=4)]))

    assert height_spread(leaders) > 2 * height_spread([lost])


def test_the_medoid_crown_is_the_sample_nearest_all_the_others(cut_tree):
    """Four samples: the true crown moved 0, 0.10, 0.12 and 1.0 m sideways. The medoid is one of
    the two in the middle of the cluster, never the outlier nor the edge sample at 0."""
    from datr_tools.crown.build import JoinedTree
    from datr_tools.crown.infer import crown_medoid

    tree = cut_tree[0]
    cut = cut_tree[1]
    above = ~cut.inside(tree.skeleton.positions_m)
    samples = []
    for shift_m in (0.0, 0.10, 0.12, 1.0):
        positions = tree.skeleton.positions_m.copy()
        positions[above, 0] += shift_m
        moved = dataclasses.replace(tree.skeleton, positions_m=positions)
        samples.append(JoinedTree(moved, above, ()))
    assert crown_medoid(samples) in (1, 2)


def test_an_unknown_crown_choice_is_refused():
    with pytest.raises(DatrInputError, match="crown choice must be one of medoid, median"):
        CrownConfig(choice="mean")


def test_a_leader_pointing_sideways_at_the_frames_edge_flags_the_crown():
    """A leader 86 deg from the vertical at the edge (seed 132000's tree 1: the skeleton ran
    into a side branch) is flagged; one 14 deg off (the tuning set's worst) is not."""
    from types import SimpleNamespace

    from datr_tools.crown.infer import UNCERTAIN, tilt_warnings

    leader = lambda tilt_deg: SimpleNamespace(
        direction=np.array([np.sin(np.radians(tilt_deg)), 0.0, np.cos(np.radians(tilt_deg))])
    )
    assert tilt_warnings(leader(14), CrownConfig()) == ()
    (sideways,) = tilt_warnings(leader(86), CrownConfig())
    assert sideways.startswith(f"{UNCERTAIN}: the leader at the frame's edge points 86 deg from the vertical")
    assert sideways.endswith("the crown is drawn from where the leader last ran upright")
    (as_seen,) = tilt_warnings(leader(86), CrownConfig(reanchor_tilted_leader=False))
    assert as_seen.endswith("the inferred crown may stand where that branch leaves the frame")
    assert tilt_warnings(leader(86), CrownConfig(leader_tilt_max_deg=90)) == ()
    with pytest.raises(DatrInputError, match="leader_tilt_max_deg"):
        CrownConfig(leader_tilt_max_deg=-1)


def test_a_whole_trees_count_adds_what_the_methods_reading_misses(cut_tree):
    """The counted primaries, a share more for those the view misses, and a share of those
    measured too short to count (zed-single read 10 of seed 133000's uncut tree's 16 primaries)."""
    from datr_tools.crown.infer import SHORT_PRIMARY_MIN_CM, CountReading, seen_count

    measured = dataclasses.replace(
        traits_from_skeleton(cut_tree[0].skeleton), quality=TraitQuality(height_truncated=False)
    )
    config = CrownConfig(seen_count_variance_per_branch=0.25)
    counted = measured.branch_count
    short = [b for b in measured.branches if b.order == 1 and not b.counted and b.length_cm >= SHORT_PRIMARY_MIN_CM]
    assert short  # the fixture's tree has primaries of 5-10 cm
    assert seen_count(measured, config, CountReading()) == (counted, np.sqrt(0.25 * counted))
    reading = CountReading(missed_share=0.1, short_share=0.5)
    estimate, sd = seen_count(measured, config, reading)
    assert np.isclose(estimate, 1.1 * counted + 0.5 * len(short))
    assert np.isclose(sd**2, 0.25 * counted + 0.1 * counted + 0.25 * len(short))
    read = whole_tree_traits(measured, None, config, reading=reading)
    whole = read.summary()
    assert whole["branch_count"] == round(estimate) and whole["branch_count_seen"] == counted
    added = round(estimate) - counted
    assert [w for w in read.quality.warnings if w.startswith(f"branch_count estimated: {added:+d} primaries")]
    as_measured = whole_tree_traits(measured, None, config, reading=CountReading())
    assert as_measured.quality.warnings == () and str(as_measured.quality.status) == "ok"
