"""Background removal: tree masks from field frames, stage by stage, and reconstruction's inputs.

``mask_capture(capture, config) -> MaskedCapture`` is the entry point (``datr mask`` on the
command line); ``datr_tools.evaluate.masks`` scores masks against synthetic ground truth.
"""

from datr_tools.mask.cleanup import CleanupConfig
from datr_tools.mask.confidence import ConfidenceConfig, MaskConfidence
from datr_tools.mask.distance import DistanceFilterConfig
from datr_tools.mask.ground import GroundFilterConfig
from datr_tools.mask.neighbours import NeighbourFilterConfig
from datr_tools.mask.pipeline import (
    METHODS,
    STAGES,
    MaskConfig,
    MaskedCapture,
    mask_capture,
    save_masked_capture,
    stage_names,
)
from datr_tools.mask.segment import SegmentConfig
from datr_tools.mask.sky import SkyEstimator, SkyMaskConfig, make_sky_estimator, register_sky_estimator
from datr_tools.mask.target import TargetChoice, TargetConfig, TrunkCandidate
from datr_tools.mask.tree_frame import TreeFrameConfig

__all__ = [
    "METHODS",
    "STAGES",
    "CleanupConfig",
    "ConfidenceConfig",
    "DistanceFilterConfig",
    "GroundFilterConfig",
    "MaskConfidence",
    "MaskConfig",
    "MaskedCapture",
    "NeighbourFilterConfig",
    "SegmentConfig",
    "SkyEstimator",
    "SkyMaskConfig",
    "TargetChoice",
    "TargetConfig",
    "TreeFrameConfig",
    "TrunkCandidate",
    "make_sky_estimator",
    "mask_capture",
    "register_sky_estimator",
    "save_masked_capture",
    "stage_names",
]
