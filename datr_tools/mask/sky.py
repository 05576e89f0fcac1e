"""Stage 2: sky mask, behind one interface for sky / monocular-depth estimators.

ZED depth is unreliable against the sky (no texture, no disparity): the sky gets invalid or
spurious depth, and thin branches in front of it bleed. DATR removes sky pixels with a sky mask
from a monocular depth model (DepthPro). Here any :class:`SkyEstimator` can supply the sky
probability; estimators are looked up by name in a registry (:func:`register_sky_estimator`).

Built in:

- ``"colour"`` (default, offline, no weights): per-frame sky colours (K-means clusters of smooth,
  light pixels without near depth) against foreground colours (clusters of pixels with near
  depth); see
  :class:`ColourSkyEstimator`. The decision is per pixel (no window), so 1-2 px branches survive.
- ``"depth_pro"``: Apple's DepthPro (``pip install depth_pro`` and a local checkpoint; nothing
  is downloaded): sky is where the predicted depth exceeds ``depth_pro_sky_depth_m``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera, sensor_scale
from datr_tools.mask.stage import StageResult


@dataclass(frozen=True)
class SkyMaskConfig(Config):
    """Parameters of the sky stage and of the built-in estimators.

    Attributes
    ----------
    estimator : str
        Name of a registered :class:`SkyEstimator` (``"colour"``, ``"depth_pro"``).
    max_sky_probability : float
        Pixels with a sky probability above this are dropped.
    colour_tolerance_sigma : float
        ``colour``: Mahalanobis distance (in standard deviations of a sky colour cluster) within
        which a colour can be sky.
    colour_tolerance_with_depth_sigma : float
        ``colour``: the (tighter) tolerance for pixels that have depth: sky-lit bark is nearly
        sky-coloured, and spurious sky depth comes in blobs of pure sky colour.
    min_colour_sigma : float
        ``colour``: floor of a colour cluster's per-channel spread (Lab units), so that a
        perfectly flat sky does not make the model reject its own slightly noisy pixels.
    seed_min_lightness : float
        ``colour``: seeds are at least this light (Lab L, 0-100).
    seed_max_texture : float
        ``colour``: seeds have a local lightness standard deviation (3 px window at the working
        scale) below this.
    seed_rows_fraction : float
        ``colour``: seeds come from the upper part of the image (this fraction of the rows).
    seed_min_depth_m : float
        ``colour``: seeds have invalid depth or depth at least this far.
    min_seed_fraction : float
        ``colour``: below this fraction of seed pixels the frame is taken to show no sky.
    sky_clusters : int
        ``colour``: colour clusters of the seeds (the sky model).
    foreground_clusters : int
        ``colour``: colour clusters of the pixels with near depth (the foreground model).
    working_scale_of_sensor : float
        ``colour``: resolution at which seeds and the colour model are fitted, relative to the
        1920x1200 sensor (240x150 px for any frame size, at most the frame's own), so that the
        model sees the same image at every resolution.
    depth_pro_checkpoint : str or None
        ``depth_pro``: path of the local DepthPro checkpoint (``depth_pro.pt``).
    depth_pro_sky_depth_m : float
        ``depth_pro``: predicted depths beyond this are sky.
    enabled : bool
        False passes the mask through (for ablations).
    """

    estimator: str = "colour"
    max_sky_probability: float = 0.5
    colour_tolerance_sigma: float = 4.0
    colour_tolerance_with_depth_sigma: float = 2.5
    min_colour_sigma: float = 2.5
    seed_min_lightness: float = 45.0
    seed_max_texture: float = 3.0
    seed_rows_fraction: float = 1.0
    seed_min_depth_m: float = 6.0
    min_seed_fraction: float = 0.002
    sky_clusters: int = 6
    foreground_clusters: int = 8
    working_scale_of_sensor: float = 0.125
    depth_pro_checkpoint: str | None = None
    depth_pro_sky_depth_m: float = 40.0
    enabled: bool = True


@runtime_checkable
class SkyEstimator(Protocol):
    """Anything that gives each pixel a sky probability.

    ``sky_probability(rgb, depth_m, camera)`` takes the (H, W, 3) uint8 RGB image, the (H, W)
    float32 depth in metres (NaN invalid) and the camera, and returns an (H, W) float32 array
    in [0, 1]. ``details`` (optional) returns a dict of JSON-able facts about the last call.
    """

    name: str

    def sky_probability(self, rgb: np.ndarray, depth_m: np.ndarray, camera: Camera) -> np.ndarray: ...


SkyEstimatorFactory = Callable[[SkyMaskConfig], SkyEstimator]
_REGISTRY: dict[str, SkyEstimatorFactory] = {}


def register_sky_estimator(name: str, factory: SkyEstimatorFactory) -> None:
    """Make a sky estimator available by name: ``factory(config)`` returns the estimator."""
    _REGISTRY[name] = factory


def sky_estimator_names() -> tuple[str, ...]:
    return tuple(sorted(_REGISTRY))


def make_sky_estimator(config: SkyMaskConfig) -> SkyEstimator:
    """The estimator named by ``config.estimator``."""
    try:
        factory = _REGISTRY[config.estimator]
    except KeyError:
        raise DatrInputError(
            f"unknown sky estimator '{config.estimator}'; registered: {', '.join(sky_estimator_names())}"
        ) from None
    return factory(config)


def lab_colours(rgb: np.ndarray) -> np.ndarray:
    """Lab colours (L 0-100, a and b signed) of an (..., 3) uint8 RGB array, float32."""
    import cv2

    flat = np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1, 1, 3)
    return lab_from_opencv(cv2.cvtColor(flat, cv2.COLOR_RGB2Lab).reshape(np.shape(rgb)))


def lab_from_opencv(lab8: np.ndarray) -> np.ndarray:
    """Lab colours (float32) from OpenCV's 8-bit Lab, which stores L*255/100, a+128, b+128."""
    lab = np.asarray(lab8, dtype=np.float32) - np.array([0.0, 128.0, 128.0], np.float32)
    lab[..., 0] *= 100.0 / 255.0
    return lab


def _colour_clusters(colours: np.ndarray, count: int, min_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """K-means colour clusters (started from colours spread over lightness) and their spreads."""
    from datr_tools.mask.kmeans import kmeans

    colours = np.asarray(colours, dtype=np.float64)
    colours = colours[:: max(1, len(colours) // 20000)]  # an even subsample is plenty for a few clusters
    order = np.argsort(colours[:, 0])
    start = colours[order[np.linspace(0, len(order) - 1, count).astype(int)]]
    centres, labels = kmeans(colours, start, 8)
    spread = np.stack([colours[labels == k].std(axis=0) for k in range(len(centres))])
    return centres, np.maximum(spread, min_sigma)


def _nearest_cluster_sq(colours: np.ndarray, centres: np.ndarray, spreads: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance (diagonal) of each colour to its nearest cluster."""
    # Channel by channel on contiguous columns: eight times faster than summing (N, 3) rows.
    channels = np.asarray(colours, dtype=np.float32).T.copy()
    best = np.full(channels.shape[1], np.inf, dtype=np.float32)
    for centre, spread in zip(np.asarray(centres, np.float32), np.asarray(spreads, np.float32), strict=True):
        distance_sq = ((channels[0] - centre[0]) / spread[0]) ** 2
        for k in (1, 2):
            distance_sq += ((channels[k] - centre[k]) / spread[k]) ** 2
        np.minimum(best, distance_sq, out=best)
    return best


# Colour look-up: 6 bits per RGB channel, so a decision is made once per colour, not per pixel.
_LUT_BITS = 6


def _lut_index(rgb: np.ndarray) -> np.ndarray:
    levels = np.right_shift(rgb, 8 - _LUT_BITS)  # shifted while still 8-bit: half the work
    r, g, b = (levels[..., k].astype(np.int32) for k in range(3))
    return (r << (2 * _LUT_BITS)) | (g << _LUT_BITS) | b


def _lut_colours() -> np.ndarray:
    levels = (np.arange(2**_LUT_BITS) << (8 - _LUT_BITS)) + (1 << (7 - _LUT_BITS))
    r, g, b = np.meshgrid(levels, levels, levels, indexing="ij")
    return np.stack([r, g, b], axis=-1).reshape(-1, 3).astype(np.uint8)


class ColourSkyEstimator:
    """Offline sky estimator: sky colours against foreground colours, decided per pixel.

    1. Seeds: smooth (``seed_max_texture``), light (``seed_min_lightness``) pixels whose depth is
       invalid or at least ``seed_min_depth_m`` away, at ``working_scale_of_sensor``.
    2. Sky model: ``sky_clusters`` K-means clusters of the seeds' Lab colours (blue sky, haze,
       clouds), each with its per-channel spread (at least ``min_colour_sigma``).
    3. Foreground model: ``foreground_clusters`` clusters of the colours of pixels with depth
       nearer than ``seed_min_depth_m`` that are not within the sky tolerance (trees, ground,
       posts).
    4. A colour is sky when it lies within ``colour_tolerance_sigma`` of a sky cluster
       (``colour_tolerance_with_depth_sigma`` for pixels with depth) and nearer
       to the sky than to the foreground (diagonal Mahalanobis distances to the nearest cluster
       of each): probability ``1 / (1 + exp((d_sky² - d_fg²) / 2))`` inside the tolerance, 0
       outside. A pixel half bark, half sky (a blurred branch edge) goes to the nearer model.
       The decisions are tabulated for every colour (6 bits per channel) and looked up per pixel.
    """

    name = "colour"

    def __init__(self, config: SkyMaskConfig):
        self.config = config
        self.last_details: dict = {}

    def details(self) -> dict:
        return dict(self.last_details)

    def _seeds(self, lab_small: np.ndarray, depth_small: np.ndarray) -> np.ndarray:
        import cv2

        config = self.config
        l_small = lab_small[..., 0]
        mean = cv2.blur(l_small, (3, 3))
        texture = np.sqrt(np.maximum(cv2.blur(l_small * l_small, (3, 3)) - mean * mean, 0))
        rows = np.arange(l_small.shape[0])[:, None] < config.seed_rows_fraction * l_small.shape[0]
        far_or_invalid = ~np.isfinite(depth_small) | (depth_small >= config.seed_min_depth_m)
        return rows & (l_small >= config.seed_min_lightness) & (texture <= config.seed_max_texture) & far_or_invalid

    def _colour_models(self, rgb: np.ndarray, depth_m: np.ndarray):
        """The sky and foreground colour clusters (centres, spreads), from the frame at ``working_scale_of_sensor``;
        None when the frame shows too little sky."""
        import cv2

        config = self.config
        height, width = rgb.shape[:2]
        scale = min(1.0, config.working_scale_of_sensor / sensor_scale(rgb.shape[:2]))
        small_size = (max(1, int(round(width * scale))), max(1, int(round(height * scale))))
        lab_small = lab_colours(cv2.resize(np.ascontiguousarray(rgb), small_size, interpolation=cv2.INTER_AREA))
        # nearest-neighbour resizing copies values, so NaN can be replaced after it, on the small image
        depth_small = np.nan_to_num(
            cv2.resize(np.asarray(depth_m, np.float32), small_size, interpolation=cv2.INTER_NEAREST),
            nan=np.inf,
            posinf=np.inf,
        )
        seeds = self._seeds(lab_small, depth_small)
        details = {"seed_fraction": float(seeds.mean())}
        if seeds.mean() < config.min_seed_fraction or seeds.sum() < 10 * config.sky_clusters:
            return None, {**details, "sky_found": False}
        sky = _colour_clusters(lab_small[seeds], config.sky_clusters, config.min_colour_sigma)
        near = np.isfinite(depth_small) & (depth_small < config.seed_min_depth_m)
        near_colours = lab_small[near]
        near_colours = near_colours[_nearest_cluster_sq(near_colours, *sky) > config.colour_tolerance_sigma**2]
        foreground = (
            _colour_clusters(near_colours, config.foreground_clusters, config.min_colour_sigma)
            if len(near_colours) >= 10 * config.foreground_clusters
            else None
        )
        return (sky, foreground), details

    def sky_probability(self, rgb: np.ndarray, depth_m: np.ndarray, camera: Camera) -> np.ndarray:
        config = self.config
        colours = 2 ** (3 * _LUT_BITS)
        models, details = self._colour_models(rgb, depth_m)
        # Decide once per colour present in the frame (6 bits per channel), then look it up.
        index = _lut_index(rgb)
        present = np.nonzero(np.bincount(index.ravel(), minlength=colours))[0]
        table_lab = lab_colours(_lut_colours()[present])
        self.last_details = details
        if models is None:
            return np.zeros(rgb.shape[:2], dtype=np.float32)
        (sky_centres, sky_spreads), foreground = models
        tolerance_sq = config.colour_tolerance_sigma**2
        sky_sq = _nearest_cluster_sq(table_lab, sky_centres, sky_spreads)
        odds = np.ones(len(table_lab), dtype=np.float32)
        if foreground is not None:
            inside = sky_sq <= tolerance_sq
            fg_sq = _nearest_cluster_sq(table_lab[inside], *foreground)
            odds[inside] = 1.0 / (1.0 + np.exp(np.clip((sky_sq[inside] - fg_sq) / 2, -50, 50)))
        # One table, colours without depth then with depth: one look-up per pixel.
        table = np.zeros(2 * colours, dtype=np.float32)
        table[present] = np.where(sky_sq <= tolerance_sq, odds, 0)
        table[colours + present] = np.where(sky_sq <= config.colour_tolerance_with_depth_sigma**2, odds, 0)
        index += np.isfinite(depth_m).view(np.uint8).astype(np.int32) * colours
        fg_centres = np.zeros((0, 3)) if foreground is None else foreground[0]
        self.last_details.update(
            {
                "sky_found": True,
                "sky_lab_centres": np.round(sky_centres, 1).tolist(),
                "foreground_lab_centres": np.round(fg_centres, 1).tolist(),
            }
        )
        return table[index]


class DepthProSkyEstimator:
    """Sky from Apple's DepthPro monocular metric depth (optional; needs ``depth_pro`` and a checkpoint)."""

    name = "depth_pro"

    def __init__(self, config: SkyMaskConfig):
        self.config = config
        if config.depth_pro_checkpoint is None:
            raise DatrInputError(
                "the depth_pro sky estimator needs depth_pro_checkpoint (a local depth_pro.pt; nothing is downloaded)"
            )
        checkpoint = Path(config.depth_pro_checkpoint)
        if not checkpoint.is_file():
            raise DatrInputError("DepthPro checkpoint not found", checkpoint)
        try:
            import depth_pro
            from depth_pro.depth_pro import DEFAULT_MONODEPTH_CONFIG_DICT
        except ImportError:
            raise DatrInputError(
                "the depth_pro sky estimator needs the depth_pro package (github.com/apple/ml-depth-pro)"
            ) from None
        import dataclasses

        model_config = dataclasses.replace(DEFAULT_MONODEPTH_CONFIG_DICT, checkpoint_uri=str(checkpoint))
        self._model, self._transform = depth_pro.create_model_and_transforms(config=model_config)
        self._model.eval()
        self.last_details: dict = {}

    def details(self) -> dict:
        return dict(self.last_details)

    def sky_probability(self, rgb: np.ndarray, depth_m: np.ndarray, camera: Camera) -> np.ndarray:
        import torch

        with torch.no_grad():
            prediction = self._model.infer(self._transform(np.ascontiguousarray(rgb)), f_px=torch.tensor(camera.fx))
        mono_depth = prediction["depth"].detach().cpu().numpy().reshape(rgb.shape[:2])
        sky = mono_depth >= self.config.depth_pro_sky_depth_m
        self.last_details = {"sky_fraction": float(sky.mean()), "mono_depth_median_m": float(np.median(mono_depth))}
        return sky.astype(np.float32)


register_sky_estimator("colour", ColourSkyEstimator)
register_sky_estimator("depth_pro", DepthProSkyEstimator)


def sky_mask(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    mask: np.ndarray,
    *,
    config: SkyMaskConfig = SkyMaskConfig(),
    estimator: SkyEstimator | None = None,
    debug: bool = False,
) -> StageResult:
    """Drop sky pixels from a mask.

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    camera : Camera
    mask : ndarray of bool, shape (H, W)
        Mask after the previous stage.
    config : SkyMaskConfig
    estimator : SkyEstimator, optional
        An estimator instance (reused across frames); ``make_sky_estimator(config)`` by default.
    debug : bool
        Also return the sky probability image.

    Returns
    -------
    StageResult
        ``info``: the estimator's name and details and the fraction of the image taken as sky.
    """
    mask = np.asarray(mask, dtype=bool)
    if not config.enabled:
        return StageResult("sky", mask, {"enabled": False})
    estimator = make_sky_estimator(config) if estimator is None else estimator
    probability = estimator.sky_probability(rgb, depth_m, camera)
    probability = np.asarray(probability, dtype=np.float32)
    if probability.shape != mask.shape:
        raise DatrInputError(
            f"sky estimator '{estimator.name}' returned shape {probability.shape}, expected {mask.shape}"
        )
    sky = probability > config.max_sky_probability
    info = {"enabled": True, "estimator": estimator.name, "sky_fraction": float(sky.mean())}
    if hasattr(estimator, "details"):
        info.update(estimator.details())
    return StageResult("sky", mask & ~sky, info, {"sky_probability": probability} if debug else None)


def sky_stage(frame, mask: np.ndarray, config: SkyMaskConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`sky_mask`,
    with the estimator the caller put in ``frame.measured["sky_estimator"]`` (built from ``config``
    when there is none)."""
    estimator = frame.measured.get("sky_estimator")
    return sky_mask(frame.rgb, frame.depth_m, frame.camera, mask, config=config, estimator=estimator, debug=frame.debug)
