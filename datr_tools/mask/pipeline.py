"""Background removal, stage by stage: :func:`mask_capture` turns a Capture into a MaskedCapture.

The stages share one contract (:mod:`datr_tools.mask.context`: a frame context in, a
:class:`~datr_tools.mask.stage.StageResult` out) and run as declared lists (:data:`STAGE_LISTS`).
Every method starts with the same four (:data:`SHARED_STAGES`):

1. ``distance`` — drop pixels beyond the central tree's depth (:mod:`datr_tools.mask.distance`);
2. ``sky`` — drop sky pixels (a pluggable :class:`~datr_tools.mask.sky.SkyEstimator`);
3. ``ground`` — drop pixels on a RANSAC ground plane (:mod:`datr_tools.mask.ground`);
4. ``target`` — choose the target tree among the trunks in the ground band, and say when the
   choice is unsure (:mod:`datr_tools.mask.target`);

then ``learned`` (the default) runs ``segment``, the learned segmenter told where the target
stands (:mod:`datr_tools.mask.segment`), and ``ownership``, which drops the pieces of its mask
that lie apart from the target in 3-D and that a model gives to another tree
(:mod:`datr_tools.mask.ownership`); ``rules`` the rule-based ``neighbours`` (K-means
clusters given to the trunk they reach, :mod:`datr_tools.mask.neighbours`) and ``cleanup``
(components attached to the tree, small holes filled, :mod:`datr_tools.mask.cleanup`).

The mask after stage k is the mask with stages 1..k applied, so one run gives the stage-by-stage
ablation. A frame that comes with a mask (DATR's RGBA) starts from it when ``use_prior_mask``;
such a mask is DATR's own masking output of one tree: it runs :data:`PRIOR_MASK_STAGES` (no
ground in its cloud; the target is the trunk of its lowest structure; the clean-up peels stereo
bleeding within the mask). Every final mask is checked (:mod:`datr_tools.mask.confidence`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path, write_json_atomic
from datr_tools.io.camera import Camera
from datr_tools.io.frames import Capture
from datr_tools.io.targets import TargetHint, write_target_hint
from datr_tools.mask.cleanup import CleanupConfig, cleanup_stage
from datr_tools.mask.confidence import ConfidenceConfig, MaskConfidence, mask_confidence
from datr_tools.mask.context import FrameContext, MaskStage, run_stages
from datr_tools.mask.distance import DistanceFilterConfig, distance_stage
from datr_tools.mask.ground import GroundFilterConfig, ground_stage
from datr_tools.mask.neighbours import NeighbourFilterConfig, neighbours_stage
from datr_tools.mask.outputs import colourise_depth, masked_rgb_on_white, masked_rgba
from datr_tools.mask.ownership import OwnershipConfig, ownership_stage
from datr_tools.mask.segment import SegmentConfig, segment_stage
from datr_tools.mask.sky import SkyEstimator, SkyMaskConfig, sky_stage
from datr_tools.mask.stage import StageResult
from datr_tools.mask.target import TargetChoice, TargetConfig, target_stage
from datr_tools.mask.tree_frame import TreeFrameConfig, to_tree_frame, tree_frame_transform

# The stages every method starts with: what is near, not sky, not ground, and which tree.
SHARED_STAGES = (
    MaskStage("distance", "distance", distance_stage, starts_from="initial"),
    MaskStage("sky", "sky", sky_stage, starts_from="initial"),
    MaskStage("ground", "ground", ground_stage, starts_from="initial", with_prior_mask="skip"),
    MaskStage("target", "target", target_stage),
)
CLEANUP = MaskStage("cleanup", "cleanup", cleanup_stage)
STAGE_LISTS: dict[str, tuple[MaskStage, ...]] = {
    "rules": (
        *SHARED_STAGES,
        MaskStage("neighbours", "neighbours", neighbours_stage),
        CLEANUP,
    ),
    "learned": (
        *SHARED_STAGES,
        MaskStage("segment", "segment", segment_stage),
        MaskStage("ownership", "ownership", ownership_stage),
    ),
}
# A frame with its own mask (DATR's release form) holds one tree, masked already: it is only
# peeled of stereo bleeding and measured (the learned stages never saw its sparse cloud-as-depth).
PRIOR_MASK_STAGES = (*SHARED_STAGES, CLEANUP)
METHODS = tuple(STAGE_LISTS)


def stage_names(method: str) -> tuple[str, ...]:
    """The names of a method's stages, in order."""
    return tuple(stage.name for stage in STAGE_LISTS[method])


@dataclass(frozen=True)
class MaskConfig(Config):
    """The whole masking configuration: the method and one dataclass per stage.

    Attributes
    ----------
    method : str
        The stage list (:data:`STAGE_LISTS`).
    use_prior_mask : bool
        Start from the frame's own mask (the alpha channel of DATR's RGBA frames) when it has one.
    distance, sky, ground, target, neighbours, cleanup, segment, ownership : stage configurations
    confidence : ConfidenceConfig
        Limits of the checks of the final mask (:mod:`datr_tools.mask.confidence`).
    tree_frame : TreeFrameConfig
    depth_colour_range_m : (near, far) or None
        Range of the depth colour map; the tree's 1st-99th depth percentile when None.

    Examples
    --------
    The defaults, their stages, and a configuration that ignores the frame's own mask and
    gives the bottom 20 cm to the ground (one value changed by its dotted name):

    >>> config = MaskConfig()
    >>> config.method, config.use_prior_mask, config.ground.min_height_m
    ('learned', True, 0.03)
    >>> stage_names(config.method)
    ('distance', 'sky', 'ground', 'target', 'segment', 'ownership')
    >>> stage_names("rules")
    ('distance', 'sky', 'ground', 'target', 'neighbours', 'cleanup')
    >>> ours = MaskConfig(use_prior_mask=False).with_values({"ground.min_height_m": 0.2})
    >>> ours.use_prior_mask, ours.ground.min_height_m, ours.sky == config.sky
    (False, 0.2, True)
    >>> MaskConfig(method="grabcut")
    Traceback (most recent call last):
    ...
    datr_tools.errors.DatrInputError: MaskConfig 'method' must be one of rules, learned, got 'grabcut'
    """

    method: str = "learned"
    use_prior_mask: bool = True
    distance: DistanceFilterConfig = field(default_factory=DistanceFilterConfig)
    sky: SkyMaskConfig = field(default_factory=SkyMaskConfig)
    ground: GroundFilterConfig = field(default_factory=GroundFilterConfig)
    target: TargetConfig = field(default_factory=TargetConfig)
    neighbours: NeighbourFilterConfig = field(default_factory=NeighbourFilterConfig)
    cleanup: CleanupConfig = field(default_factory=CleanupConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
    ownership: OwnershipConfig = field(default_factory=OwnershipConfig)
    confidence: ConfidenceConfig = field(default_factory=ConfidenceConfig)
    tree_frame: TreeFrameConfig = field(default_factory=TreeFrameConfig)
    depth_colour_range_m: tuple[float, float] | None = None

    def __post_init__(self):
        if self.method not in STAGE_LISTS:
            raise DatrInputError(f"MaskConfig 'method' must be one of {', '.join(METHODS)}, got {self.method!r}")


STAGES = stage_names(MaskConfig().method)
"""The default method's stage names, in order."""


@dataclass(frozen=True)
class MaskedCapture:
    """The result of background removal: the mask, each stage, and the multi-modal inputs.

    Attributes
    ----------
    capture : Capture
        The frame that was masked.
    mask : ndarray of bool, shape (H, W)
        Final tree mask.
    stages : tuple of StageResult
        Each stage's result in order (``stages[k].mask`` = mask after stages 1..k).
    initial_mask : ndarray of bool, shape (H, W)
        Where the stages started (all True, or the frame's prior mask).
    masked_rgb_white : ndarray, shape (H, W, 3), uint8
    masked_rgba : ndarray, shape (H, W, 4), uint8
    depth_colour_rgba : ndarray, shape (H, W, 4), uint8
        Colourised masked depth (jet, near blue, far red; alpha = tree with depth).
    depth_colour_range_m : (float, float)
        Depths at the two ends of the colour map.
    points_camera_m : ndarray, shape (N, 3), float64
        Partial cloud: masked pixels with valid depth, camera frame, metres.
    point_pixels : ndarray, shape (N, 2), int
        (row, column) of each point.
    camera_to_tree : ndarray, shape (4, 4)
        Camera frame to tree frame (z up, trunk base at the origin).
    ground_plane : ndarray, shape (4,), or None
        Ground plane (a, b, c, d) in the camera frame, upward unit normal.
    tree_frame_info : dict
        How the tree frame was found (up source, trunk radius, base).
    target : TargetChoice
        Which tree was masked: the trunk candidates, the chosen one, how sure.
    confidence : MaskConfidence
        How far the mask can be trusted, and why not.
    config : MaskConfig
    """

    capture: Capture
    mask: np.ndarray
    stages: tuple[StageResult, ...]
    initial_mask: np.ndarray
    masked_rgb_white: np.ndarray
    masked_rgba: np.ndarray
    depth_colour_rgba: np.ndarray
    depth_colour_range_m: tuple[float, float]
    points_camera_m: np.ndarray
    point_pixels: np.ndarray
    camera_to_tree: np.ndarray
    ground_plane: np.ndarray | None
    tree_frame_info: Mapping[str, Any]
    target: TargetChoice
    confidence: MaskConfidence
    config: MaskConfig

    @property
    def camera(self) -> Camera:
        return self.capture.camera

    @property
    def points_tree_m(self) -> np.ndarray:
        """Partial cloud in the tree frame (metres, z up, trunk base at the origin), shape (N, 3)."""
        return to_tree_frame(self.points_camera_m, self.camera_to_tree)

    @property
    def stage_masks(self) -> dict[str, np.ndarray]:
        """Mask after each stage, by stage name (``"input"`` first)."""
        return {"input": self.initial_mask, **{stage.name: stage.mask for stage in self.stages}}

    @property
    def pixel_counts(self) -> dict[str, int]:
        """Tree pixels after each stage (``"input"`` first)."""
        return {name: int(mask.sum()) for name, mask in self.stage_masks.items()}

    def stage(self, name: str) -> StageResult:
        for stage in self.stages:
            if stage.name == name:
                return stage
        raise KeyError(name)

    def report(self) -> dict:
        """What was done: parameters, pixel counts per stage, each stage's decisions, frames."""
        return {
            "config": self.config.to_dict(),
            "pixel_counts": self.pixel_counts,
            "stages": {stage.name: dict(stage.info) for stage in self.stages},
            "points": int(len(self.points_camera_m)),
            "camera": self.camera.to_dict(),
            "ground_plane_camera": None if self.ground_plane is None else self.ground_plane.tolist(),
            "camera_to_tree": self.camera_to_tree.tolist(),
            "tree_frame": dict(self.tree_frame_info),
            "target": self.target.to_dict(),
            "confidence": self.confidence.to_dict(),
            "depth_colour_map": {
                "name": "jet",
                "near_m": self.depth_colour_range_m[0],
                "far_m": self.depth_colour_range_m[1],
                "near_colour": "blue",
                "far_colour": "red",
            },
            "sources": {key: str(path) for key, path in self.capture.sources.items()},
            "depth_source": self.capture.depth_source,
            "notes": list(self.capture.notes),
        }


def with_target_hint(config: MaskConfig, hint: TargetHint | None) -> MaskConfig:
    """The configuration with a capture's ``target.json`` (:mod:`datr_tools.io.targets`) applied
    where it holds no click, drop or expected position of its own."""
    if hint is None:
        return config
    values: dict[str, Any] = {}
    if config.target.click_px is None and hint.target_px is not None:
        values["target.click_px"] = hint.target_px
    if not config.target.drop_px and hint.drop_px:
        values["target.drop_px"] = hint.drop_px
    if config.target.expected_px is None and hint.expected_px is not None:
        values["target.expected_px"] = hint.expected_px
    return config.with_values(values) if values else config


def frame_context(
    capture: Capture,
    config: MaskConfig = MaskConfig(),
    *,
    debug: bool = False,
    sky_estimator: SkyEstimator | None = None,
) -> FrameContext:
    """The context the stages start from: the frame's own mask (or every pixel), and the sky
    estimator to reuse when one is given."""
    prior_mask = capture.prior_mask
    prior = config.use_prior_mask and prior_mask is not None
    initial = prior_mask.copy() if prior and prior_mask is not None else np.ones(capture.shape, dtype=bool)
    measured = {} if sky_estimator is None else {"sky_estimator": sky_estimator}
    return FrameContext(capture, initial, prior, measured=measured, debug=debug)


def mask_stages(
    capture: Capture,
    config: MaskConfig = MaskConfig(),
    *,
    debug: bool = False,
    sky_estimator: SkyEstimator | None = None,
) -> FrameContext:
    """Run the configured method's stages on a frame; the context holds every stage's result
    (``results``) and measurement (``measured``)."""
    frame = frame_context(capture, config, debug=debug, sky_estimator=sky_estimator)
    frame, _ = run_stages(frame, PRIOR_MASK_STAGES if frame.prior else STAGE_LISTS[config.method], config)
    return frame


def mask_capture(
    capture: Capture,
    config: MaskConfig = MaskConfig(),
    *,
    debug: bool = False,
    sky_estimator: SkyEstimator | None = None,
    require_tree: bool = True,
) -> MaskedCapture:
    """Remove the background of one frame and build reconstruction's inputs.

    Parameters
    ----------
    capture : Capture
        The frame (:func:`datr_tools.io.frames.load_capture`).
    config : MaskConfig
    debug : bool
        Keep each stage's intermediate images (``MaskedCapture.stages[k].debug``).
    sky_estimator : SkyEstimator, optional
        An estimator instance to reuse (e.g. a loaded DepthPro); built from ``config.sky`` otherwise.
    require_tree : bool
        Refuse a final mask without a pixel of valid depth (:func:`check_mask_not_empty`);
        False lets it through (trajectory frames that may miss the tree, mask scoring).

    Returns
    -------
    MaskedCapture

    Raises
    ------
    DatrInputError
        With ``require_tree``, an empty mask: names the stage that emptied it and the frame.

    Examples
    --------
    >>> from datr_tools.io.frames import load_synth_frame
    >>> from datr_tools.sample_data import sample_path
    >>> capture = load_synth_frame(sample_path("synth", "r2s_4_0002"), 0)
    >>> masked = mask_capture(capture)
    >>> [stage.name for stage in masked.stages]
    ['distance', 'sky', 'ground', 'target', 'segment', 'ownership']
    >>> masked.target.source, masked.confidence.score
    ('automatic', 1.0)
    """
    config = with_target_hint(config, capture.target_hint)
    frame = mask_stages(capture, config, debug=debug, sky_estimator=sky_estimator)
    if require_tree:
        check_mask_not_empty(capture, frame.initial_mask, frame.results)
    return assemble_masked_capture(frame, config)


def check_mask_not_empty(capture: Capture, initial: np.ndarray, stages: tuple[StageResult, ...]) -> None:
    """Refuse a final mask without a pixel of valid depth (nothing to reconstruct), naming the
    first stage after which no such pixel was left, with the likely causes."""
    valid = capture.valid_depth
    if np.any(stages[-1].mask & valid):
        return
    frame = capture.sources.get("rgb") or capture.sources.get("depth") or capture.sources.get("cloud")
    if not np.any(initial & valid):
        raise DatrInputError(
            "the frame has no pixel with valid depth inside its image (or its prior mask): nothing to mask; "
            "check the depth's unit (depth_scale of the camera, metres in an NPY) and the camera",
            frame,
        )
    emptied = next(stage for stage in stages if not np.any(stage.mask & valid))
    hint = {
        "distance": "the depth is likely in the wrong unit (a millimetre NPY, a camera depth_scale of 1) "
        "or --max-depth-m / tree_depth_margin_m is too small"
    }.get(emptied.name, "check the frame and the masking options")
    raise DatrInputError(f"empty mask: the {emptied.name} stage left no tree pixel with valid depth; {hint}", frame)


def assemble_masked_capture(frame: FrameContext, config: MaskConfig = MaskConfig()) -> MaskedCapture:
    """The reconstruction inputs from the stages' results (:func:`mask_stages`): the cloud in the
    camera and tree frames, the masked images and the colourised depth."""
    capture = frame.capture
    mask = frame.results[-1].mask
    plane = frame.measured.get("ground_plane")
    choice: TargetChoice = frame.require("target", "output")
    target = choice.target
    assert target is not None
    points, pixels = capture.camera.unproject(capture.depth_m, mask)
    camera_to_tree, frame_info = tree_frame_transform(
        points,
        capture.camera,
        plane,
        trunk_pixel=(target.foot_row_px, target.column_px),
        second_trunk_pixel=None if choice.run_bottom_px is None else (choice.run_bottom_px, target.column_px),
        trunk_depth_m=target.depth_m,
        config=config.tree_frame,
    )
    depth_colour, colour_range = colourise_depth(capture.depth_m, mask, depth_range_m=config.depth_colour_range_m)
    return MaskedCapture(
        capture=capture,
        mask=mask,
        stages=frame.results,
        initial_mask=frame.initial_mask,
        masked_rgb_white=masked_rgb_on_white(capture.rgb, mask),
        masked_rgba=masked_rgba(capture.rgb, mask),
        depth_colour_rgba=depth_colour,
        depth_colour_range_m=colour_range,
        points_camera_m=points,
        point_pixels=pixels,
        camera_to_tree=camera_to_tree,
        ground_plane=plane,
        tree_frame_info=frame_info,
        target=choice,
        confidence=mask_confidence(
            mask,
            choice,
            capture.camera.fx,
            probability=frame.measured.get("segment_probability"),
            mirror_agreement=frame.measured.get("mirror_agreement"),
            config=config.confidence,
        ),
        config=config,
    )


def with_final_mask(masked: MaskedCapture, mask: np.ndarray, *, name: str = "saved", info=None) -> MaskedCapture:
    """``masked`` ending with another final mask (one saved earlier and read back, an edit).

    The mask is added as one more step ``name`` after the stages that ran (they keep their
    masks and decisions; the ground plane and the target's trunk are theirs), and what follows
    from the final mask is made again from it: the partial cloud, the masked images, the
    colourised depth, the tree frame and the confidence.

    Parameters
    ----------
    masked : MaskedCapture
        The capture view masked by :func:`mask_capture`.
    mask : ndarray of bool, shape (H, W)
        The final mask (the capture view's pixels).
    name : str
        The added step's name (its ``StageResult.name``).
    info : mapping, optional
        What is recorded as the added step's decisions (e.g. where the mask was read from).

    Raises
    ------
    DatrInputError
        When ``mask`` is not of the capture view's shape.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != masked.mask.shape:
        raise DatrInputError(f"a mask of {mask.shape} pixels for a capture view of {masked.mask.shape}")
    measured: dict[str, Any] = {}
    for stage in masked.stages:
        measured.update(stage.products or {})
    prior = masked.config.use_prior_mask and masked.capture.prior_mask is not None
    frame = FrameContext(masked.capture, masked.initial_mask, prior, measured=measured, results=masked.stages)
    return assemble_masked_capture(frame.after(StageResult(name, mask, dict(info or {}))), masked.config)


OUTPUT_FILES = {
    "mask": "mask.png",
    "masked_rgb_white": "masked_rgb_white.png",
    "masked_rgba": "masked_rgba.png",
    "depth_colour": "masked_depth_colour.png",
    "cloud_camera": "partial_cloud_camera.ply",
    "cloud_tree": "partial_cloud_tree.ply",
    "report": "mask.json",
}


def _write_png(path: Path, image: np.ndarray) -> None:
    import cv2

    if image.ndim == 3:
        image = image[..., [2, 1, 0, 3]] if image.shape[2] == 4 else image[..., ::-1]
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(image)):
            raise DatrInputError("cannot write image", path)


def save_masked_capture(masked: MaskedCapture, out_dir: str | Path, *, debug_images: bool = False) -> dict[str, Path]:
    """Write the outputs of :func:`mask_capture` into ``out_dir`` (atomically, one by one).

    Files: ``mask.png`` (uint8, 255 = tree), ``masked_rgb_white.png``, ``masked_rgba.png``,
    ``masked_depth_colour.png`` (RGBA, jet), ``partial_cloud_camera.ply`` and
    ``partial_cloud_tree.ply`` (metres, ``comment units m``), ``mask.json`` (parameters, pixel
    counts per stage, decisions, camera, ground plane, camera-to-tree transform, the target
    choice and the mask's confidence), ``target.json`` when a click, a drop or an expected
    position told the masking which tree (:mod:`datr_tools.io.targets`) and, with
    ``debug_images``, ``stages/<k>_<stage>.png`` (the mask after each stage).

    Returns
    -------
    dict of str to Path
    """
    from datr_tools.io.clouds import write_cloud

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {key: out / name for key, name in OUTPUT_FILES.items()}
    _write_png(paths["mask"], np.where(masked.mask, np.uint8(255), np.uint8(0)))
    _write_png(paths["masked_rgb_white"], masked.masked_rgb_white)
    _write_png(paths["masked_rgba"], masked.masked_rgba)
    _write_png(paths["depth_colour"], masked.depth_colour_rgba)
    colours = masked.capture.rgb[masked.point_pixels[:, 0], masked.point_pixels[:, 1]] / 255.0
    write_cloud(paths["cloud_camera"], masked.points_camera_m, colors=colours)
    write_cloud(paths["cloud_tree"], masked.points_tree_m, colors=colours)
    target = masked.config.target
    hint = TargetHint(target_px=target.click_px, drop_px=target.drop_px, expected_px=target.expected_px)
    if hint.to_dict():  # the correction travels with the outputs
        paths["target"] = write_target_hint(out, hint)
    if debug_images:
        for index, (name, stage_mask) in enumerate(masked.stage_masks.items()):
            paths[f"stage_{name}"] = out / "stages" / f"{index}_{name}.png"
            _write_png(paths[f"stage_{name}"], np.where(stage_mask, np.uint8(255), np.uint8(0)))
    write_json_atomic(
        paths["report"],
        {**masked.report(), "outputs": {key: path.name for key, path in paths.items() if key != "report"}},
    )
    return paths
