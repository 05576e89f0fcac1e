"""``zed-single``: the masked single-frame ZED cloud as it is (the paper's ZED-Single baseline).

The capture view's tree pixels with valid stereo depth, unprojected (the masking stage's partial
cloud): what one camera sees, with its stereo noise, and nothing of the far side of the tree.
"""

from __future__ import annotations

from dataclasses import dataclass

from datr_tools.errors import DatrInputError
from datr_tools.recon.base import CrownOption, Reconstruction, register_method


@dataclass(frozen=True)
class ZedSingleConfig(CrownOption):
    """``zed-single`` has no parameters of its own (the masking configuration decides which points
    it gets) beyond ``infer_crown`` (:class:`~datr_tools.recon.base.CrownOption`)."""


@register_method("zed-single", config_type=ZedSingleConfig, description="the masked single-frame ZED cloud as it is")
def reconstruct_zed_single(tree, masked, *, config: ZedSingleConfig, debug: bool = False) -> Reconstruction:
    """The capture view's partial cloud (camera frame, metres)."""
    if len(masked.points_camera_m) == 0:
        raise DatrInputError(f"tree {tree.tree_id}: the mask holds no pixel with valid depth, nothing to reconstruct")
    return Reconstruction(points_m=masked.points_camera_m, method="zed-single", metric=True)
