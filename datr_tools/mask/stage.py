"""What every masking stage returns: the mask after the stage, its decisions and debug images."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class StageResult:
    """The outcome of one masking stage.

    Attributes
    ----------
    name : str
        Stage name (``"distance"``, ``"sky"``, ``"ground"``, ``"target"``, ``"segment"``, ``"neighbours"``, ``"cleanup"``).
    mask : ndarray of bool, shape (H, W)
        The tree mask after this stage (the input mask with this stage applied).
    info : mapping
        The values the stage chose (thresholds, plane, clusters...), JSON-serialisable.
    debug : mapping of str to ndarray, optional
        Intermediate images, only when the stage was asked for them (``debug=True``).
    products : mapping of str to object, optional
        What a later stage reads (the ground plane, the target choice, the segmenter's
        probabilities); not written out.
    """

    name: str
    mask: np.ndarray
    info: Mapping[str, Any] = field(default_factory=dict)
    debug: Mapping[str, np.ndarray] | None = None
    products: Mapping[str, Any] | None = None

    def __post_init__(self):
        mask = np.array(self.mask, dtype=bool, copy=True)
        mask.setflags(write=False)
        object.__setattr__(self, "mask", mask)

    @property
    def pixel_count(self) -> int:
        return int(self.mask.sum())
