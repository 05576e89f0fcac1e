"""The one contract of the masking stages: a frame context in, a :class:`StageResult` out.

Every stage is a :class:`MaskStage`: a name, the :class:`~datr_tools.mask.pipeline.MaskConfig`
field that holds its configuration, a function ``run(frame, mask, config) -> StageResult`` and
two rules — which mask it starts from (``"initial"``: it decides from the whole frame, whatever
the stages before it dropped, and its mask is then chained onto theirs; ``"previous"``: it
refines the mask the stage before it left) and whether it runs on a frame that comes with its
own mask (DATR's release form: ``"run"`` or ``"skip"``; which stages such a frame gets at all is
the pipeline's list, :data:`datr_tools.mask.pipeline.PRIOR_MASK_STAGES`).

A stage reads the frame and what earlier stages measured from the :class:`FrameContext`
(``frame.measured["tree_depth_m"]``, ``frame.mask_after("ground")``) and hands its own
measurements on in ``StageResult.products``; :func:`run_stages` threads them through. The
stages never start threads of their own: one frame runs on the calling thread, and frames
and trees run side by side in the runner that calls them (``datr row``'s Dask workers, the
batch commands).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera, sensor_scale
from datr_tools.io.frames import Capture
from datr_tools.mask.stage import StageResult

PRIOR_MASK_SKIPPED = "prior mask (DATR's own masking): stage skipped"


@dataclass(frozen=True)
class FrameContext:
    """What a masking stage reads: the frame, where the stages started, what they measured.

    Attributes
    ----------
    capture : Capture
        The frame (RGB, depth in metres, camera, prior mask).
    initial_mask : ndarray of bool, shape (H, W)
        Where the stages started: the frame's own mask, or every pixel.
    prior : bool
        The frame came with its own mask and the stages start from it.
    measured : mapping
        What earlier stages handed on (``StageResult.products``): ``tree_depth_m`` (metres),
        ``ground_plane`` (camera frame, or None), ``target`` (a
        :class:`~datr_tools.mask.target.TargetChoice`), ...
    results : tuple of StageResult
        The earlier stages' results, in order.
    debug : bool
        Stages keep their intermediate images.
    """

    capture: Capture
    initial_mask: np.ndarray
    prior: bool
    measured: Mapping[str, Any] = field(default_factory=dict)
    results: tuple[StageResult, ...] = ()
    debug: bool = False

    @property
    def rgb(self) -> np.ndarray:
        return self.capture.rgb

    @property
    def depth_m(self) -> np.ndarray:
        return self.capture.depth_m

    @property
    def camera(self) -> Camera:
        return self.capture.camera

    @property
    def sensor_scale(self) -> float:
        """Frame size relative to the 1920x1200 sensor."""
        return sensor_scale(self.capture.shape)

    def require(self, key: str, stage: str) -> Any:
        """A value an earlier stage measured; a clear error when no earlier stage did."""
        if key not in self.measured:
            raise DatrInputError(f"the {stage} stage needs '{key}', which no earlier stage measured")
        return self.measured[key]

    @property
    def tree_depth_m(self) -> float:
        """The target tree's depth (metres): its trunk's, else the central tree's."""
        return float(self.require("tree_depth_m", "next"))

    @property
    def pixels_per_m(self) -> float:
        """Image scale at the tree's depth (px per metre)."""
        return self.camera.fx / self.tree_depth_m

    def mask_after(self, name: str) -> np.ndarray:
        """The mask after an earlier stage."""
        for result in self.results:
            if result.name == name:
                return result.mask
        raise DatrInputError(f"no '{name}' stage ran before this one")

    def after(self, result: StageResult) -> FrameContext:
        """The context a later stage sees once ``result`` is in."""
        return dataclasses.replace(
            self, measured={**self.measured, **(result.products or {})}, results=(*self.results, result)
        )


StageFunction = Callable[[FrameContext, np.ndarray, Any], StageResult]


@dataclass(frozen=True)
class MaskStage:
    """One masking stage as the runner sees it (see the module notes).

    Attributes
    ----------
    name : str
    config_key : str
        The :class:`~datr_tools.mask.pipeline.MaskConfig` field holding its configuration.
    run : callable
        ``run(frame, mask, config) -> StageResult``.
    starts_from : {"initial", "previous"}
    with_prior_mask : {"run", "skip"}
    """

    name: str
    config_key: str
    run: StageFunction
    starts_from: Literal["initial", "previous"] = "previous"
    with_prior_mask: Literal["run", "skip"] = "run"


def run_stages(
    frame: FrameContext, stages: Sequence[MaskStage], configs: Any
) -> tuple[FrameContext, tuple[StageResult, ...]]:
    """Run the stages in order on one frame, each timed (``info["seconds"]``).

    Parameters
    ----------
    frame : FrameContext
        The frame, with nothing measured yet (or what the caller knows: ``measured``).
    stages : sequence of MaskStage
    configs : object
        Holds each stage's configuration as attribute ``config_key`` (a ``MaskConfig``).

    Returns
    -------
    frame : FrameContext
        With every stage's measurements and results.
    results : tuple of StageResult
        Each stage's result; ``results[k].mask`` is the mask after stages 1..k.
    """
    mask = frame.initial_mask
    for stage in stages:
        result = _run_one(stage, frame, mask, getattr(configs, stage.config_key))
        frame = frame.after(result)
        mask = result.mask
    return frame, frame.results


def _run_one(stage: MaskStage, frame: FrameContext, mask: np.ndarray, config: Any) -> StageResult:
    """One stage under its two rules."""
    if frame.prior and stage.with_prior_mask == "skip":
        return StageResult(stage.name, mask, {"skipped": PRIOR_MASK_SKIPPED, "seconds": 0.0})
    start = time.perf_counter()
    result = stage.run(frame, frame.initial_mask if stage.starts_from == "initial" else mask, config)
    if stage.starts_from == "initial":
        result = dataclasses.replace(result, mask=result.mask & mask)
    seconds = round(time.perf_counter() - start, 4)
    return dataclasses.replace(result, info={**result.info, "seconds": seconds})
