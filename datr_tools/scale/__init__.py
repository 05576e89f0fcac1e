"""Scale retrieval (DATR eq. 6): make a scale-free reconstruction metric from the ZED cloud's tree height."""

from datr_tools.scale.retrieval import (
    NoTreeError,
    ScaleConfig,
    ScaleResult,
    apply_scale,
    retrieve_scale,
    scale_file,
    tree_height,
)

__all__ = ["NoTreeError", "ScaleConfig", "ScaleResult", "apply_scale", "retrieve_scale", "scale_file", "tree_height"]
