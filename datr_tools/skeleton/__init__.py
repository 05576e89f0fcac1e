"""Tree skeletons: the shared graph type and skeletonisation of point clouds."""

from datr_tools.skeleton.graph import TreeSkeleton

__all__ = ["TreeSkeleton"]
