"""How far a mask can be trusted: a score in [0, 1] and the reasons behind it.

A mask is doubtful when the target choice was close (``target_ambiguous``: a second trunk scored
nearly as well), when what was chosen looks like a post, when no trunk stood in the ground band,
when the mask holds another candidate's trunk, when the mask's trunk is wider or narrower than
the trunk's own depth says (a post or a neighbour fused to it, or the trunk's edges lost: the
trunk diameter is read from that silhouette), when its area is implausible for a tree at its
depth, when the segmenter was unsure of many of its pixels, of the outer crown (where a
neighbour's branches cross it at the tree's own depth) or read the frame and its mirror image
differently. Each check that fires gives a
reason and lowers the score; the pipeline's status then warns ``mask_uncertain: <reason>``
(and ``target_ambiguous: <reason>``), so that no such mask leaves with a plain ``ok``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datr_tools.config import Config
from datr_tools.mask.target import TargetChoice, TrunkCandidate

AMBIGUOUS = "target_ambiguous"
UNCERTAIN = "mask_uncertain"


@dataclass(frozen=True)
class ConfidenceConfig(Config):
    """Limits of the mask checks (docs/masking.md "Mask confidence" says how they were set).

    Attributes
    ----------
    area_range_m2 : (float, float)
        A tree's visible area (mask pixels times the pixel's area at the trunk's depth).
    max_trunk_width_excess_m : float
        The mask's trunk may be this much wider than the trunk's width in depth ...
    max_trunk_width_deficit_m : float
        ... or this much narrower. Stereo depth loses 1-3 px at each edge and the band's depth
        splits cut more: on 60 tuning frames the depth width read 0.65 cm (sd 0.64 cm) less than
        the true trunk while the segmenter's trunk was within 0.3 cm of it; the limits are that
        offset plus and minus about three standard deviations.
    max_uncertain_fraction : float
        At most this share of the mask's pixels may have a probability within ``uncertain_probability``.
    uncertain_probability : (float, float)
    min_mirror_agreement : float
        The segmenter's readings of the frame and of its mirror image must agree at least this
        well (IoU of their coarse decisions).
    crown_offset_m : float
        The mask's pixels farther than this sideways from the trunk's axis (at the trunk's depth)
        are its outer crown, where a neighbour's branches cross it ...
    min_crown_probability : float
        ... and their mean segmenter probability must be at least this (set on 240 development
        frames: docs/masking.md).
    """

    area_range_m2: tuple[float, float] = (0.02, 1.0)
    max_trunk_width_excess_m: float = 0.03
    max_trunk_width_deficit_m: float = 0.013
    max_uncertain_fraction: float = 0.25
    uncertain_probability: tuple[float, float] = (0.2, 0.8)
    min_mirror_agreement: float = 0.9
    crown_offset_m: float = 0.3
    min_crown_probability: float = 0.86


@dataclass(frozen=True)
class MaskConfidence:
    """The mask's confidence.

    Attributes
    ----------
    score : float
        1: no check fired; each reason halves it.
    reasons : tuple of str
        Why the mask may be wrong (for ``mask_uncertain: <reason>``).
    ambiguous : str
        Why the target choice was close (for ``target_ambiguous: <reason>``); empty when it was not.
    measures : dict
        The numbers the checks read (metres, fractions).
    """

    score: float
    reasons: tuple[str, ...] = ()
    ambiguous: str = ""
    measures: dict = field(default_factory=dict)

    def warnings(self) -> tuple[str, ...]:
        """The status warnings: ``target_ambiguous: ...`` and ``mask_uncertain: ...``."""
        ambiguity = (f"{AMBIGUOUS}: {self.ambiguous}",) if self.ambiguous else ()
        return ambiguity + tuple(f"{UNCERTAIN}: {reason}" for reason in self.reasons)

    def to_dict(self) -> dict:
        return {
            "score": round(self.score, 3),
            "reasons": list(self.reasons),
            "target_ambiguous": self.ambiguous,
            "measures": self.measures,
        }


def mask_trunk_width_m(mask: np.ndarray, target: TrunkCandidate, metres_per_px: float) -> float:
    """Median width (m) of the mask's run through the target's axis over the rows of its band (NaN without any)."""
    widths = []
    for row in range(target.top_row_px, target.base_row_px + 1):
        line = mask[row]
        if not line[target.column_px]:
            continue
        gaps = np.flatnonzero(~line)
        left, right = gaps[gaps < target.column_px], gaps[gaps > target.column_px]
        widths.append((right[0] if right.size else line.size) - (left[-1] + 1 if left.size else 0))
    return float(np.median(widths)) * metres_per_px if widths else float("nan")


def _trunk_reason(mask: np.ndarray, choice: TargetChoice, fx: float, config: ConfidenceConfig, measures: dict):
    target = choice.target
    if target is None or not np.isfinite(target.width_m):
        return None
    in_mask = mask_trunk_width_m(mask, target, target.depth_m / fx)
    measures.update({"trunk_width_mask_m": in_mask, "trunk_width_depth_m": target.width_m})
    if not np.isfinite(in_mask):
        return "the mask misses the trunk in the ground band"
    if in_mask > target.width_m + config.max_trunk_width_excess_m:
        return f"the mask's trunk is {100 * in_mask:.1f} cm wide where its depth says {100 * target.width_m:.1f} cm"
    if in_mask < target.width_m - config.max_trunk_width_deficit_m:
        return f"the mask's trunk is {100 * in_mask:.1f} cm wide where its depth says {100 * target.width_m:.1f} cm"
    return None


def _other_trunks_reason(mask: np.ndarray, choice: TargetChoice, fx: float) -> str | None:
    target = choice.target
    if target is None:
        return None
    inside = [
        c
        for k, c in enumerate(choice.candidates)
        if k != choice.index
        and mask[c.anchor_px]
        and abs(c.column_px - target.column_px) * target.depth_m / fx > 0.15  # not a part of the target (a low fork)
    ]
    if not inside:
        return None
    offsets = ", ".join(f"{100 * (c.column_px - target.column_px) * target.depth_m / fx:+.0f} cm" for c in inside)
    return f"the mask holds another trunk or post ({offsets} sideways)"


MIN_OUTER_CROWN_PX = 50  # fewer outer pixels than this say nothing about the crown


def _outer_crown_reason(
    mask: np.ndarray, probability: np.ndarray, choice: TargetChoice, fx: float, config: ConfidenceConfig, measures: dict
) -> str | None:
    target = choice.target
    if target is None or not np.isfinite(target.depth_m):
        return None
    rows, columns = np.nonzero(mask)
    outer = np.abs(columns - target.column_px) * target.depth_m / fx > config.crown_offset_m
    if outer.sum() < MIN_OUTER_CROWN_PX:
        return None
    mean = float(probability[rows[outer], columns[outer]].mean())
    measures["outer_crown_probability"] = mean
    if mean >= config.min_crown_probability:
        return None
    return (
        f"the segmenter was unsure of the crown beyond {100 * config.crown_offset_m:.0f} cm from the trunk "
        f"(mean probability {mean:.2f}): a neighbour's branches may be in the mask, and in the branch traits"
    )


def mask_confidence(
    mask: np.ndarray,
    choice: TargetChoice,
    fx: float,
    *,
    probability: np.ndarray | None = None,
    mirror_agreement: float | None = None,
    config: ConfidenceConfig = ConfidenceConfig(),
) -> MaskConfidence:
    """Check a final mask (see the module notes).

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
    choice : TargetChoice
        The target stage's decision.
    fx : float
        Focal length (px): pixel sizes at the trunk's depth.
    probability : ndarray of float, shape (H, W), optional
        The segmenter's per-pixel probability.
    mirror_agreement : float, optional
        How far the segmenter's readings of the frame and its mirror agree (IoU).
    """
    measures: dict = {}
    reasons = [reason for reason in choice.reasons if not reason.startswith("a second trunk")]
    if choice.target is not None:
        depth = choice.target.depth_m
        area = float(mask.sum()) * (depth / fx) ** 2 if np.isfinite(depth) else float("nan")
        measures["area_m2"] = area
        low, high = config.area_range_m2
        if np.isfinite(area) and not low <= area <= high:
            reasons.append(f"{area:.2f} m² of tree is implausible at {depth:.2f} m")
        reasons += [
            r for r in (_trunk_reason(mask, choice, fx, config, measures), _other_trunks_reason(mask, choice, fx)) if r
        ]
    if probability is not None and mask.any():
        low, high = config.uncertain_probability
        share = float(((probability[mask] > low) & (probability[mask] < high)).mean())
        measures["uncertain_fraction"] = share
        if share > config.max_uncertain_fraction:
            reasons.append(f"the segmenter was unsure of {100 * share:.0f}% of the mask")
        outer = _outer_crown_reason(mask, probability, choice, fx, config, measures)
        if outer:
            reasons.append(outer)
    if mirror_agreement is not None and np.isfinite(mirror_agreement):
        measures["mirror_agreement"] = mirror_agreement
        if mirror_agreement < config.min_mirror_agreement:
            reasons.append(f"the segmenter reads the frame and its mirror differently (IoU {mirror_agreement:.2f})")
    ambiguous = next((r for r in choice.reasons if r.startswith("a second trunk")), "") if choice.ambiguous else ""
    score = 0.5 ** (len(reasons) + bool(ambiguous))
    return MaskConfidence(score, tuple(reasons), ambiguous, {k: _json_number(v) for k, v in measures.items()})


def _json_number(value: float) -> float | None:
    return round(float(value), 4) if np.isfinite(value) else None
