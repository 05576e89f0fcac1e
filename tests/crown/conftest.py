"""A generated tree that its capture camera's frame cuts, shared by the crown tests."""

import pytest


@pytest.fixture(scope="module")
def cut_tree():
    """(tree, cut, seen skeleton, seen features, true crown) of the first cut tree of run 5."""
    from datr_tools.crown.frame import FrameCut, clip_to_frame
    from datr_tools.crown.tokens import crown_tokens, seen_tree
    from datr_tools.synth.dataset import tree_seeds
    from datr_tools.synth.generator import generate_tree
    from datr_tools.synth.views import CaptureConfig, capture_camera

    for _, seed in tree_seeds(10, 5):
        tree = generate_tree(seed)
        cut = FrameCut(capture_camera(CaptureConfig(), seed=seed))
        if len(tree.skeleton.branch_nodes(0)) and not cut.inside(tree.skeleton.positions_m).all():
            seen = clip_to_frame(tree.skeleton, cut)
            features = seen_tree(seen, cut, trunk_diameter_m=tree.traits.trunk_diameter_cm / 100)
            if len(crown_tokens(tree.skeleton, features, cut).primaries) >= 3:
                return tree, cut, seen, features, crown_tokens(tree.skeleton, features, cut)
    raise AssertionError("no tree of run 5 is cut with 3 primaries above its frame")
