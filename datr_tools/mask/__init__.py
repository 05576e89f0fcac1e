"""Background removal: tree masks from field frames, stage by stage, and reconstruction's inputs.

``mask_capture(capture, config) -> MaskedCapture`` is the entry point (``datr mask`` on the
command line); ``datr_tools.evaluate.masks`` scores masks against synthetic ground truth.
"""

from datr_tools.mask.cleanup import CleanupConfig
from datr_tools.mask.distance import DistanceFilterConfig
from datr_tools.mask.ground import GroundFilterConfig
from datr_tools.mask.neighbours import NeighbourFilterConfig
from datr_tools.mask.pipeline import STAGES, MaskConfig, MaskedCapture, mask_capture, save_masked_capture
from datr_tools.mask.refine import RefineConfig
from datr_tools.mask.sky import SkyEstimator, SkyMaskConfig, make_sky_estimator, register_sky_estimator
from datr_tools.mask.tree_frame import TreeFrameConfig

__all__ = [
    "STAGES",
    "CleanupConfig",
    "DistanceFilterConfig",
    "GroundFilterConfig",
    "MaskConfig",
    "MaskedCapture",
    "NeighbourFilterConfig",
    "RefineConfig",
    "SkyEstimator",
    "SkyMaskConfig",
    "TreeFrameConfig",
    "make_sky_estimator",
    "mask_capture",
    "register_sky_estimator",
    "save_masked_capture",
]
