"""The mask's confidence on analytic masks: a tree drawn as a trunk and two sideways branches."""

import numpy as np
import pytest

from datr_tools.mask.confidence import ConfidenceConfig, mask_confidence
from datr_tools.mask.target import TargetChoice, TrunkCandidate

FX_PX = 1000.0
DEPTH_M = 1.5  # 1.5 mm per pixel at the trunk
TRUNK_COLUMN = 400


def _tree() -> tuple[np.ndarray, TargetChoice]:
    """A 40 px (6 cm) trunk and a branch out to 0.6 m on each side, and the choice standing on it."""
    mask = np.zeros((900, 800), dtype=bool)
    mask[100:880, TRUNK_COLUMN - 20 : TRUNK_COLUMN + 20] = True
    mask[300:310, 0:800] = True
    trunk = TrunkCandidate(
        column_px=TRUNK_COLUMN,
        base_row_px=860,
        top_row_px=800,
        foot_row_px=880,
        anchor_px=(830, TRUNK_COLUMN),
        depth_m=DEPTH_M,
        width_m=0.06,
    )
    return mask, TargetChoice(candidates=(trunk,), index=0, source="ground band")


def _outer(mask: np.ndarray) -> np.ndarray:
    columns = np.arange(mask.shape[1])[None, :]
    return mask & (np.abs(columns - TRUNK_COLUMN) * DEPTH_M / FX_PX > 0.3)


def test_a_sure_crown_leaves_without_a_reason():
    mask, choice = _tree()
    confidence = mask_confidence(mask, choice, FX_PX, probability=np.where(mask, 0.97, 0.0))
    assert confidence.reasons == () and confidence.score == 1.0
    assert confidence.measures["outer_crown_probability"] == pytest.approx(0.97)


def test_an_unsure_outer_crown_is_flagged_with_its_probability():
    """Neighbour branches crossing the crown at the tree's depth: the segmenter keeps them, but at
    a lower probability, and only far from the trunk. The inner tree stays sure."""
    mask, choice = _tree()
    probability = np.where(mask, 0.97, 0.0)
    probability[_outer(mask)] = 0.7
    confidence = mask_confidence(mask, choice, FX_PX, probability=probability)
    assert confidence.score == 0.5
    assert confidence.reasons == (
        "the segmenter was unsure of the crown beyond 30 cm from the trunk (mean probability 0.70): "
        "a neighbour's branches may be in the mask, and in the branch traits",
    )
    assert confidence.warnings()[0].startswith("mask_uncertain: the segmenter was unsure of the crown")
    # the branches end 60 cm out: with the outer crown beyond 70 cm there is none to doubt
    strict = mask_confidence(mask, choice, FX_PX, probability=probability, config=ConfidenceConfig(crown_offset_m=0.7))
    assert strict.reasons == ()


def test_a_few_outer_pixels_say_nothing():
    mask, choice = _tree()
    mask[300:310] = False
    mask[300:310, TRUNK_COLUMN - 204 : TRUNK_COLUMN + 200] = True  # 4 columns beyond 0.3 m: 40 px, below 50
    probability = np.where(mask, 0.97, 0.0)
    probability[_outer(mask)] = 0.1
    assert _outer(mask).sum() == 40
    assert mask_confidence(mask, choice, FX_PX, probability=probability).reasons == ()
