"""The tree sheet's traits table says what each value is: measured, read, or inferred."""

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from datr_tools.export.figures import _trait_rows
from datr_tools.traits.definitions import TraitQuality, WholeTree, traits_from_skeleton


@pytest.fixture(scope="module")
def tree_traits():
    """The traits of a generated tree's true skeleton."""
    from datr_tools.synth.dataset import tree_seeds
    from datr_tools.synth.generator import generate_tree

    return traits_from_skeleton(generate_tree(tree_seeds(1, 5)[0][1]).skeleton)


def _rows(traits, whole):
    traits = dataclasses.replace(traits, whole=whole)
    result = SimpleNamespace(extraction=SimpleNamespace(traits=traits), scale_factor=1.0, scale_source="metric")
    return {row[0]: row[1:] for row in _trait_rows(result)}


def test_a_count_read_beyond_the_measured_is_not_called_measured(tree_traits):
    measured = dataclasses.replace(tree_traits, quality=TraitQuality(height_truncated=False))
    seen = measured.branch_count
    read = dataclasses.replace(measured, branch_count=seen + 3)
    rows = _rows(read, WholeTree(measured.tree_height_m, seen, 0.02, 2.1, crown_inferred=False))
    assert rows["primary branches"] == [f"{seen + 3} ± 2.1", f"estimated from the {seen} measured (see the status)"]
    assert rows["tree height"] == [f"{measured.tree_height_m:.2f} ± 0.02 m", "measured"]
    rows = _rows(measured, WholeTree(measured.tree_height_m, seen, float("nan"), 1.0, crown_inferred=False))
    assert rows["primary branches"][1] == "measured" and "±" not in rows["tree height"][0]


def test_an_inferred_count_says_the_drawn_crown_is_one_sample(tree_traits):
    measured = dataclasses.replace(tree_traits, quality=TraitQuality(height_truncated=True))
    whole = WholeTree(measured.tree_height_m, measured.branch_count, 0.3, 4.0, crown_inferred=True, samples=32)
    rows = _rows(dataclasses.replace(measured, tree_height_m=measured.tree_height_m + 1), whole)
    assert rows["primary branches"][1] == "whole tree, the mean of 32 crowns sampled; the one drawn is one of them"
    assert rows["tree height"][1].startswith("whole tree, crown inferred; seen in the frame")
    assert np.isfinite(whole.tree_height_sd_m)
