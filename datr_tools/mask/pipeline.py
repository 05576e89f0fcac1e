"""Background removal, stage by stage: :func:`mask_capture` turns a Capture into a MaskedCapture.

Stages, in order (each one a function with its own configuration; see their modules):

1. ``distance`` — drop pixels beyond the central tree's depth (:mod:`datr_tools.mask.distance`);
2. ``sky`` — drop sky pixels (a pluggable :class:`~datr_tools.mask.sky.SkyEstimator`);
3. ``ground`` — drop pixels on a RANSAC ground plane (:mod:`datr_tools.mask.ground`);
4. ``neighbours`` — K-means clusters of neighbouring trees dropped (:mod:`datr_tools.mask.neighbours`);
5. ``cleanup`` — keep components attached to the tree, fill small holes (:mod:`datr_tools.mask.cleanup`);
6. ``refine`` — a small learned net re-decides the ground stage's pixels from the stages' masks,
   colour, depth and trunk geometry (:mod:`datr_tools.mask.refine`).

The mask after stage k is the mask with stages 1..k applied, so one run gives the stage-by-stage
ablation. A frame that comes with a mask (DATR's RGBA) starts from it when ``use_prior_mask``;
such a mask is DATR's own masking output, so the ground and neighbour stages keep all its pixels
(and find no ground plane for the tree frame), and the learned refinement is skipped.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.atomic import atomic_path, write_json_atomic
from datr_tools.io.camera import Camera, sensor_scale
from datr_tools.io.frames import Capture
from datr_tools.mask.cleanup import CleanupConfig, clean_up
from datr_tools.mask.concurrency import run_concurrently
from datr_tools.mask.distance import DistanceFilterConfig, distance_filter
from datr_tools.mask.ground import GroundFilterConfig, ground_filter
from datr_tools.mask.neighbours import NeighbourFilterConfig, neighbour_filter
from datr_tools.mask.outputs import colourise_depth, masked_rgb_on_white, masked_rgba
from datr_tools.mask.refine import RefineConfig, refine_mask
from datr_tools.mask.sky import SkyEstimator, SkyMaskConfig, sky_mask
from datr_tools.mask.stage import StageResult
from datr_tools.mask.tree_frame import TreeFrameConfig, to_tree_frame, tree_frame_transform

STAGES = ("distance", "sky", "ground", "neighbours", "cleanup", "refine")
PRIOR_MASK_KEPT = "prior mask (DATR's own masking): every pixel kept"


@dataclass(frozen=True)
class MaskConfig(Config):
    """The whole masking configuration: one dataclass per stage.

    Attributes
    ----------
    use_prior_mask : bool
        Start from the frame's own mask (the alpha channel of DATR's RGBA frames) when it has one.
    distance, sky, ground, neighbours, cleanup, refine : stage configurations
        (``refine.enabled = False`` gives the heuristic pipeline alone)
    tree_frame : TreeFrameConfig
    depth_colour_range_m : (near, far) or None
        Range of the depth colour map; the tree's 1st-99th depth percentile when None.
    threads : int
        CPU threads for a frame's independent computations
        (:func:`~datr_tools.mask.concurrency.run_concurrently`); the outputs are the same for
        any number. Set 1 when frames are masked in parallel processes.
    """

    use_prior_mask: bool = True
    distance: DistanceFilterConfig = field(default_factory=DistanceFilterConfig)
    sky: SkyMaskConfig = field(default_factory=SkyMaskConfig)
    ground: GroundFilterConfig = field(default_factory=GroundFilterConfig)
    neighbours: NeighbourFilterConfig = field(default_factory=NeighbourFilterConfig)
    cleanup: CleanupConfig = field(default_factory=CleanupConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    tree_frame: TreeFrameConfig = field(default_factory=TreeFrameConfig)
    depth_colour_range_m: tuple[float, float] | None = None
    threads: int = 2

    def __post_init__(self):
        check_range(self, "threads", low=1)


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


def _timed(function, *args, **kwargs) -> StageResult:
    """Run a stage and record its wall time (seconds) in its info."""
    start = time.perf_counter()
    result = function(*args, **kwargs)
    return dataclasses.replace(result, info={**result.info, "seconds": round(time.perf_counter() - start, 4)})


def run_stages(
    capture: Capture,
    config: MaskConfig = MaskConfig(),
    *,
    debug: bool = False,
    sky_estimator: SkyEstimator | None = None,
) -> tuple[np.ndarray, tuple[StageResult, ...]]:
    """Run the six stages; returns the initial mask and each stage's result (with its wall time).

    The learned refinement was trained on frames with dense stereo depth; a frame with a prior
    mask (DATR's release: sparse cloud-as-depth, the mask given) keeps the clean-up mask.
    """
    height, width = capture.shape
    prior_mask = capture.prior_mask
    use_prior = config.use_prior_mask and prior_mask is not None
    initial = prior_mask.copy() if use_prior and prior_mask is not None else np.ones((height, width), dtype=bool)
    # The first three stages each drop pixels found from the whole frame, whatever the mask
    # before them, so they run side by side on the initial mask and are chained afterwards.
    distance, sky, ground = run_concurrently(
        [
            lambda: _timed(distance_filter, capture.depth_m, initial, config=config.distance, debug=debug),
            lambda: _timed(
                sky_mask,
                capture.rgb,
                capture.depth_m,
                capture.camera,
                initial,
                config=config.sky,
                estimator=sky_estimator,
                threads=config.threads,
                debug=debug,
            ),
            lambda: _timed(ground_filter, capture.depth_m, capture.camera, initial, config=config.ground, debug=debug),
        ],
        threads=config.threads,
    )
    sky = dataclasses.replace(sky, mask=distance.mask & sky.mask)
    if use_prior:
        # A prior mask is the output of DATR's own masking (depth, sky, ground, neighbours): its
        # cloud holds no ground, and re-deciding ground and neighbours finds them in the tree
        # itself (planes in a trunk, a scaffold branch taken for a neighbour). Those two stages
        # still run for what they measure (the trunk's image position), and keep every pixel.
        ground = dataclasses.replace(
            ground, mask=sky.mask, info={**ground.info, "plane": None, "skipped": PRIOR_MASK_KEPT}
        )
    else:
        ground = dataclasses.replace(ground, mask=sky.mask & ground.mask)
    tree_depth = distance.info["tree_depth_m"]
    # A prior mask vouches for its pixels without depth (DATR's sparse cloud-as-depth).
    neighbours = _timed(
        neighbour_filter,
        capture.depth_m,
        capture.camera,
        ground.mask,
        tree_depth,
        trust_depthless=use_prior,
        single_tree=use_prior,
        config=config.neighbours,
        threads=config.threads,
        debug=debug,
    )
    if use_prior:
        neighbours = dataclasses.replace(
            neighbours, mask=ground.mask, info={**neighbours.info, "skipped": PRIOR_MASK_KEPT}
        )
    trunk_pixel = (neighbours.info["lowest_row_px"], neighbours.info["target_trunk_column_px"])
    frame_scale = sensor_scale(capture.shape)
    cleanup = _timed(
        clean_up,
        neighbours.mask,
        rgb=capture.rgb,
        depth_m=capture.depth_m,
        trunk_pixel=trunk_pixel,
        pixels_per_m=capture.camera.fx / tree_depth,
        sensor_scale=frame_scale,
        within=initial if use_prior else None,
        config=config.cleanup,
        threads=config.threads,
        debug=debug,
    )
    refine_config = dataclasses.replace(config.refine, enabled=config.refine.enabled and not use_prior)
    refine = _timed(
        refine_mask,
        capture.rgb,
        capture.depth_m,
        ground.mask,
        neighbours.mask,
        cleanup.mask,
        pixels_per_m=capture.camera.fx / tree_depth,
        tree_depth_m=tree_depth,
        target_column_px=neighbours.info["target_trunk_column_px"],
        trunk_columns_px=neighbours.info["trunk_columns_px"],
        lowest_row_px=neighbours.info["lowest_row_px"],
        sensor_scale=frame_scale,
        ownership=neighbours.products,
        before_ground=sky.mask,
        config=refine_config,
        threads=config.threads,
        debug=debug,
    )
    if use_prior and config.refine.enabled:
        refine = dataclasses.replace(
            refine, info={**refine.info, "skipped": "prior mask (sparse depth): clean-up mask kept"}
        )
    return initial, (distance, sky, ground, neighbours, cleanup, refine)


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
    """
    initial, stages = run_stages(capture, config, debug=debug, sky_estimator=sky_estimator)
    if require_tree:
        check_mask_not_empty(capture, initial, stages)
    return assemble_masked_capture(capture, initial, stages, config)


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


def assemble_masked_capture(
    capture: Capture, initial: np.ndarray, stages: tuple[StageResult, ...], config: MaskConfig = MaskConfig()
) -> MaskedCapture:
    """The reconstruction inputs from the stages' results (:func:`run_stages`): the cloud in the
    camera and tree frames, the masked images and the colourised depth."""
    mask = stages[-1].mask
    plane_list = stages[2].info.get("plane")
    plane = None if plane_list is None else np.asarray(plane_list, dtype=np.float64)

    neighbours = stages[3].info
    trunk_pixel = (
        (neighbours["lowest_row_px"], neighbours["target_trunk_column_px"]) if "lowest_row_px" in neighbours else None
    )
    run_foot = (
        (neighbours["trunk_run_bottom_px"], neighbours["target_trunk_column_px"])
        if "trunk_run_bottom_px" in neighbours
        else None
    )

    def cloud_and_tree_frame():
        points, pixels = capture.camera.unproject(capture.depth_m, mask)
        return (
            points,
            pixels,
            tree_frame_transform(
                points,
                capture.camera,
                plane,
                trunk_pixel=trunk_pixel,
                second_trunk_pixel=run_foot,
                config=config.tree_frame,
            ),
        )

    (points, pixels, (camera_to_tree, frame_info)), (depth_colour, colour_range), on_white, with_alpha = (
        run_concurrently(
            [
                cloud_and_tree_frame,
                lambda: colourise_depth(capture.depth_m, mask, depth_range_m=config.depth_colour_range_m),
                lambda: masked_rgb_on_white(capture.rgb, mask),
                lambda: masked_rgba(capture.rgb, mask),
            ],
            threads=config.threads,
        )
    )
    return MaskedCapture(
        capture=capture,
        mask=mask,
        stages=stages,
        initial_mask=initial,
        masked_rgb_white=on_white,
        masked_rgba=with_alpha,
        depth_colour_rgba=depth_colour,
        depth_colour_range_m=colour_range,
        points_camera_m=points,
        point_pixels=pixels,
        camera_to_tree=camera_to_tree,
        ground_plane=plane,
        tree_frame_info=frame_info,
        config=config,
    )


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
    counts per stage, decisions, camera, ground plane, camera-to-tree transform) and, with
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
    if debug_images:
        for index, (name, stage_mask) in enumerate(masked.stage_masks.items()):
            paths[f"stage_{name}"] = out / "stages" / f"{index}_{name}.png"
            _write_png(paths[f"stage_{name}"], np.where(stage_mask, np.uint8(255), np.uint8(0)))
    write_json_atomic(
        paths["report"],
        {**masked.report(), "outputs": {key: path.name for key, path in paths.items() if key != "report"}},
    )
    return paths
