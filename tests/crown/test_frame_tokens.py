"""The frame's cut, the seen part of a skeleton, and the crown tokens drawn back into a tree."""

import numpy as np
import pytest

from datr_tools.crown.build import arc_polyline, crown_skeleton, inferred_surface, join_crown
from datr_tools.crown.frame import clip_to_frame
from datr_tools.crown.tokens import PRIMARY_FIELDS, SEEN_FIELDS, leader_exit
from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TreeSkeleton
from datr_tools.traits.definitions import traits_from_skeleton


def test_the_seen_part_is_what_the_image_holds(cut_tree):
    tree, cut, seen, _, _ = cut_tree
    assert cut.inside(seen.positions_m).all()
    assert seen.n_nodes < tree.skeleton.n_nodes
    # every kept branch is a prefix of the whole branch: its nodes in order, from its base
    whole = tree.skeleton
    for branch in np.unique(seen.branch_ids):
        kept = seen.positions_m[seen.branch_nodes(branch)]
        assert np.array_equal(kept, whole.positions_m[whole.branch_nodes(branch)][: len(kept)])


def test_a_frame_without_the_trunk_base_is_refused(cut_tree):
    tree, cut, _, _, _ = cut_tree
    whole = tree.skeleton
    lifted = TreeSkeleton(
        whole.positions_m + [0, 0, 10.0], whole.radii_m, whole.parents, whole.branch_ids, whole.orders
    )
    with pytest.raises(DatrInputError, match="trunk's base"):
        clip_to_frame(lifted, cut)


def test_the_crown_frame_looks_along_the_camera(cut_tree):
    _, cut, _, features, _ = cut_tree
    forward = cut.camera.pose[:3, 2]
    assert np.allclose(cut.to_crown @ np.array([*forward[:2], 0]) / np.linalg.norm(forward[:2]), [0, 1, 0])
    assert features.camera_m[1] < 0  # the camera stands before the tree
    assert features.top_normal[2] < 0  # the frame lies below its top edge


def test_seen_features_measure_the_seen_skeleton(cut_tree):
    _, _, seen, features, _ = cut_tree
    top, direction = leader_exit(seen)
    assert np.isclose(features.exit_m[2], seen.positions_m[top, 2])
    assert direction[2] > 0.8
    rows = features.primaries
    assert rows.shape[1] == len(SEEN_FIELDS)
    assert np.all(np.diff(rows[:, 0]) >= 0)  # lowest first
    lengths = rows[:, SEEN_FIELDS.index("length_m")]
    assert (lengths >= 0.1).sum() == traits_from_skeleton(seen).branch_count
    # the exact skeleton's linear taper: the profile's diameter at the exit is the skeleton's
    assert np.isclose(features.exit_diameter_m, 2 * seen.radii_m[top], rtol=0.05)
    assert features.taper_per_m < 0


def test_true_tokens_draw_the_true_crown_back(cut_tree):
    tree, cut, seen, features, tokens = cut_tree
    assert tokens.primaries.shape[1] == len(PRIMARY_FIELDS)
    joined = join_crown(seen, features, tokens, cut)
    assert np.array_equal(joined.skeleton.positions_m[: seen.n_nodes], seen.positions_m)
    assert len(joined.inferred_branch_ids) == len(tokens.primaries)
    truth = tree.traits
    drawn = traits_from_skeleton(joined.skeleton)
    assert abs(drawn.tree_height_m - truth.tree_height_m) < 0.1
    counted = sum(b.counted for b in drawn.branches if b.branch_id in joined.inferred_branch_ids)
    assert traits_from_skeleton(seen).branch_count + counted == pytest.approx(truth.branch_count, abs=2)
    alone = crown_skeleton(joined)
    assert alone.n_nodes == 1 + joined.inferred.sum()


def test_the_inferred_surface_lies_outside_the_frame(cut_tree):
    _, cut, seen, features, tokens = cut_tree
    joined = join_crown(seen, features, tokens, cut)
    points = inferred_surface(joined, cut, points_per_m2=20_000)
    assert len(points) > 100
    assert not cut.inside(points).any()
    denser = inferred_surface(joined, cut, points_per_m2=40_000)
    assert 1.8 < len(denser) / len(points) < 2.2


def test_an_arc_leaves_along_its_start_and_ends_along_its_chord():
    start, chord = np.array([1.0, 0, 0]), np.array([1.0, 0, -1.0]) / np.sqrt(2)
    arc = arc_polyline(np.zeros(3), start, chord, 0.5, 0.02)
    assert np.isclose(np.sum(np.linalg.norm(np.diff(arc, axis=0), axis=1)), 0.5)
    assert np.allclose((arc[1] - arc[0]) / np.linalg.norm(arc[1] - arc[0]), start, atol=0.05)
    assert np.allclose(arc[-1] / np.linalg.norm(arc[-1]), chord, atol=1e-3)


def _with_tail(skeleton: TreeSkeleton, tail_m: np.ndarray) -> TreeSkeleton:
    """The skeleton with nodes (K, 3) added to its leader's top, and a short branch on the tail."""
    top = int(skeleton.branch_nodes(0)[-1])
    n, k = skeleton.n_nodes, len(tail_m)
    twig = tail_m[-1] + np.array([[0.0, 0.0, 0.05], [0.0, 0.0, 0.10]])
    return TreeSkeleton(
        np.vstack([skeleton.positions_m, tail_m, twig]),
        np.concatenate([skeleton.radii_m, np.full(k + 2, 0.005)]),
        np.concatenate([skeleton.parents, [top], n + np.arange(k - 1), [n + k - 1, n + k]]),
        np.concatenate([skeleton.branch_ids, np.zeros(k, int), np.full(2, skeleton.branch_ids.max() + 1)]),
        np.concatenate([skeleton.orders, np.zeros(k, int), np.ones(2, int)]),
    )


def test_a_leader_that_turns_sideways_at_its_top_is_ended_where_it_ran_upright(cut_tree):
    """An extracted leader that ran into a side branch (seed 133000's tree 7: 25 cm sideways at
    1.7 m) is cut back to the turn; the turned part becomes a primary, its twig a secondary."""
    from datr_tools.crown.build import MAX_LEADER_TILT_RAD
    from datr_tools.crown.tokens import leader_below_turn, seen_tree, tilt_rad

    _, cut, seen, features, _ = cut_tree
    leaning = np.outer(np.linspace(0, 1, 51), [0.8, 0.0, 0.6])  # 53 deg from the vertical throughout
    line = TreeSkeleton(leaning, np.full(51, 0.01), np.arange(-1, 50), np.zeros(51, int), np.zeros(51, int))
    assert leader_below_turn(line, max_tilt_rad=MAX_LEADER_TILT_RAD) is None
    top = seen.positions_m[seen.branch_nodes(0)[-1]]
    tail = top + np.outer(np.arange(1, 16) * 0.02, [1.0, 0.0, 0.1])
    turned = _with_tail(seen, tail)
    assert tilt_rad(leader_exit(turned)[1]) > np.radians(45)
    straightened = leader_below_turn(turned, max_tilt_rad=MAX_LEADER_TILT_RAD)
    assert np.array_equal(straightened.positions_m, turned.positions_m)
    assert np.array_equal(straightened.radii_m, turned.radii_m)
    new_top = straightened.branch_nodes(0)[-1]
    assert np.linalg.norm(straightened.positions_m[new_top] - top) < 0.05
    moved = straightened.branch_ids[seen.n_nodes]
    assert straightened.branch_order(int(moved)) == 1 and straightened.parent_branch(int(moved)) == 0
    assert straightened.orders[-1] == 2
    again = seen_tree(straightened, cut, trunk_diameter_m=features.trunk_diameter_m)
    assert np.allclose(again.exit_m, features.exit_m, atol=0.05)
    assert tilt_rad(again.direction) < np.radians(20)
