"""Tree skeletons: the shared graph type, pre-processing of tree clouds and skeletonisation."""

from datr_tools.skeleton.graph import TreeSkeleton
from datr_tools.skeleton.levelsets import SkeletonConfig, SkeletonResult, skeletonize
from datr_tools.skeleton.preprocess import PreprocessConfig, PreprocessResult, preprocess_cloud

__all__ = [
    "TreeSkeleton",
    "SkeletonConfig",
    "SkeletonResult",
    "skeletonize",
    "PreprocessConfig",
    "PreprocessResult",
    "preprocess_cloud",
]
