"""The primaries a one-sided cloud hides: estimated where the trunk's circles cover one side only."""

from types import SimpleNamespace

import numpy as np
import pytest

from datr_tools.errors import DatrInputError
from datr_tools.traits.definitions import TraitQuality, TreeTraits
from datr_tools.traits.hidden import HiddenBranchConfig, trunk_arc_deg, with_hidden_primaries


def _trunk(*arcs_deg: float) -> SimpleNamespace:
    """A trunk measurement whose diameter profile's circles cover these arcs."""
    return SimpleNamespace(profile=[SimpleNamespace(arc_coverage_deg=arc) for arc in arcs_deg])


def _traits(branch_count: int) -> TreeTraits:
    return TreeTraits(5.0, branch_count, 3.0, (), method="test", quality=TraitQuality(height_truncated=None))


def test_the_arc_is_the_median_over_the_heights_that_gave_a_circle():
    assert trunk_arc_deg(_trunk(150.0, np.nan, 170.0, 0.0, 160.0)) == 160.0
    assert np.isnan(trunk_arc_deg(_trunk(np.nan, 0.0)))


def test_a_trunk_seen_from_one_side_adds_the_primaries_it_hides():
    traits = _traits(35)
    estimated = with_hidden_primaries(traits, _trunk(150.0, 165.0, 172.0), HiddenBranchConfig())
    assert estimated.branch_count == 40  # 35 / 0.876 = 39.95
    assert estimated.whole.branch_count_seen == 35 and not estimated.whole.crown_inferred
    assert estimated.whole.branch_count_sd == pytest.approx(35 * 0.071 / 0.876**2)
    assert estimated.summary()["branch_count_seen"] == 35
    (warning,) = estimated.quality.warnings
    assert warning.startswith("branch_count estimated: the trunk is seen from one side (165 deg of it), so 5 ")
    assert traits.branch_count == 35 and traits.whole is None  # the input is left as it was


@pytest.mark.parametrize(
    ("arcs", "config"),
    [
        ((340.0, 350.0, 352.0), HiddenBranchConfig()),  # sampled all round
        ((np.nan, 0.0), HiddenBranchConfig()),  # no circle anywhere: nothing says how much was seen
        ((150.0, 160.0), HiddenBranchConfig(estimate=False)),
    ],
)
def test_otherwise_the_count_is_what_was_measured(arcs, config):
    traits = _traits(35)
    assert with_hidden_primaries(traits, _trunk(*arcs), config) is traits


def test_a_share_outside_0_to_1_is_refused():
    with pytest.raises(DatrInputError, match="found_share"):
        HiddenBranchConfig(found_share=1.2)
