"""The configuration of a row run (``datr row``)."""

from __future__ import annotations

from dataclasses import dataclass, field

from datr_tools.config import Config, check_range
from datr_tools.row.find import TreeFindingConfig

# methods that reconstruct from the trajectory frames around the capture view
TRAJECTORY_METHODS = {"zed-planar": 20}


@dataclass(frozen=True)
class RowRunConfig(Config):
    """How ``datr row`` runs.

    Attributes
    ----------
    finding : TreeFindingConfig
    trajectory_frames : int
        Frames around each capture view given to the tree; -1: what the method needs (20 for
        zed-planar, none for the single-view methods).
    workers : int
        Worker processes of the local cluster (ignored with a scheduler address).
    memory_per_worker_gb : float
        Memory limit of each local worker (the nanny restarts a worker past it).
    """

    finding: TreeFindingConfig = field(default_factory=TreeFindingConfig)
    trajectory_frames: int = -1
    workers: int = 2
    memory_per_worker_gb: float = 6.0

    def __post_init__(self):
        check_range(self, "trajectory_frames", low=-1)
        check_range(self, "workers", low=1)
        check_range(self, "memory_per_worker_gb", low=0.5)
