"""The ZED X Mini's depth errors, applied to an exact rendered depth image.

Model (each part switchable through :class:`StereoConfig`):

- **Noise**: disparity d = f B / z gets a spatially correlated Gaussian error of standard
  deviation sigma_d, so depth error has sigma_z = z^2 sigma_d / (f B) to first order.
  ``disparity_noise_px`` is sigma_d in pixels of the full 1920x1200 sensor; at a resolution
  scale s, both f and sigma_d scale by s and sigma_z does not change. The camera JSON of each
  frame records sigma_d in *its own* pixels, so sigma_z = z^2 sigma_d / (fx B) with that fx.
- **Edge fattening**: block matching gives background pixels next to a much nearer edge the
  edge's depth. Within ``fattening_px`` (full-sensor pixels, varied per region) of a
  foreground edge, pixels whose depth is more than ``fattening_depth_ratio`` times farther
  (or that see the sky) take the foreground depth: thin branches look fat against the sky and
  the far background.
- **Sky**: textureless sky has no disparity: invalid (0), except spurious blobs near the
  branches that get a wrong, nearby-looking depth (as ZED's fill-in does).
- **Edge loss**: the outer ``edge_loss_px`` (full-sensor pixels, varied per region) of a
  foreground edge have no depth where the disparity jumps by at least ``edge_jump_px`` across
  the edge (the matching window straddles the edge and fails its checks); DATR's field frames
  lose 1-3.5 px of each trunk edge.
- **Flying pixels**: on thin structures (narrower than ``thin_width_px``), a share
  ``flying_fraction`` of those edge pixels gets a depth between the edge's and the background's
  instead (mixed matches), which puts points behind thin branches along the viewing rays.
- **Strays**: patches of thin structures (``stray_fraction`` of their pixels) matched to the
  background behind, pushed back by ``stray_push_m``; and, on a share ``foot_stray_probability``
  of frames, patches at the feet of trunks (tree pixels near the ground) pushed back by
  ``foot_push_m`` — the small clusters below and behind the trunk base of the field clouds.
- **Range**: depth outside [``min_range_m``, ``max_range_m``] is invalid.

Every effect draws its randomness from its own stream, so switching one off leaves the others
as they were (``StereoConfig.v1()`` is the first model: noise, fattening and sky only).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.synth.streams import stream


@dataclass(frozen=True)
class StereoConfig(Config):
    """The stereo depth error model.

    Attributes
    ----------
    disparity_noise_px : float
        sigma_d, standard deviation of the disparity error in full-sensor (1920x1200) pixels.
    noise_correlation_px : float
        Gaussian correlation length of the disparity error (full-sensor pixels); 0 for white.
    fattening_px : float
        Largest reach of edge fattening (full-sensor pixels); 0 disables it.
    fattening_depth_ratio : float
        Fattening covers pixels at least this many times farther than the edge.
    sky_spurious_fraction : float
        Share of the sky near branches that gets spurious depth (the rest is invalid).
    sky_spurious_reach_px : float
        How far from a branch (full-sensor pixels) spurious sky depth reaches.
    edge_loss_px : tuple of float
        Range of the foreground edge band without depth (full-sensor pixels; (0, 0) disables it).
    edge_jump_px : float
        Disparity jump (full-sensor pixels) across an edge that makes its band lose depth.
    flying_fraction : float
        Share of the edge band given a depth between the edge's and the background's ...
    flying_reach_m : float
        ... at most this far behind the edge.
    stray_fraction : float
        Share of the pixels of thin structures (narrower than ``thin_width_px``) in stray patches.
    thin_width_px : float
        Structures narrower than this (full-sensor pixels) are thin.
    stray_push_m : tuple of float
        Range of the push back of a stray patch.
    foot_stray_probability : float
        Chance that a frame has stray patches at the feet of its trunks ...
    foot_reach_px : float
        ... on the tree pixels within this many full-sensor pixels of the ground ...
    foot_stray_fraction : float
        ... covering this share of them ...
    foot_push_m : tuple of float
        ... pushed back by this much.
    min_range_m, max_range_m : float
        Valid depth range.
    """

    disparity_noise_px: float = 0.10
    noise_correlation_px: float = 2.0
    fattening_px: float = 6.0
    fattening_depth_ratio: float = 1.3
    sky_spurious_fraction: float = 0.25
    sky_spurious_reach_px: float = 40.0
    edge_loss_px: tuple[float, float] = (2.0, 4.0)
    edge_jump_px: float = 2.0
    flying_fraction: float = 0.08
    flying_reach_m: float = 0.35
    stray_fraction: float = 0.02
    thin_width_px: float = 14.0
    stray_push_m: tuple[float, float] = (0.08, 0.35)
    foot_stray_probability: float = 0.5
    foot_reach_px: float = 30.0
    foot_stray_fraction: float = 0.15
    foot_push_m: tuple[float, float] = (0.15, 0.40)
    min_range_m: float = 0.3
    max_range_m: float = 8.0

    def __post_init__(self):
        if self.disparity_noise_px < 0 or self.fattening_px < 0 or not 0 <= self.sky_spurious_fraction <= 1:
            raise DatrInputError(
                "StereoConfig: noise, fattening and spurious fraction must be non-negative (fraction <= 1)"
            )
        if not 0 < self.min_range_m < self.max_range_m:
            raise DatrInputError("StereoConfig: need 0 < min_range_m < max_range_m")
        for name in ("edge_loss_px", "stray_push_m", "foot_push_m"):
            low, high = getattr(self, name)
            if not 0 <= low <= high:
                raise DatrInputError(
                    f"StereoConfig.{name} must be (low, high) with 0 <= low <= high, got {(low, high)}"
                )
        for name in ("flying_fraction", "stray_fraction", "foot_stray_probability", "foot_stray_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise DatrInputError(f"StereoConfig.{name} must lie in [0, 1], got {getattr(self, name)}")

    @classmethod
    def v1(cls, **changes) -> StereoConfig:
        """The first stereo model (frozen split ``val``): noise (sigma_d 0.2 px), edge fattening and sky only."""
        return cls(
            **{
                "disparity_noise_px": 0.20,
                "edge_loss_px": (0.0, 0.0),
                "flying_fraction": 0.0,
                "stray_fraction": 0.0,
                "foot_stray_probability": 0.0,
                **changes,
            }
        )

    def disparity_noise_for(self, camera: Camera) -> float:
        """sigma_d in pixels of ``camera``'s image (scaled from the full sensor by its width)."""
        return self.disparity_noise_px * _scale_of(camera)


@dataclass(frozen=True)
class StereoDepth:
    """A simulated ZED depth image and where each error came from.

    Attributes
    ----------
    depth_m : ndarray, shape (H, W), float32
        Depth in metres, 0 = invalid.
    fattened : ndarray of bool, shape (H, W)
        Pixels given a nearer edge's depth (edge bleeding).
    spurious : ndarray of bool, shape (H, W)
        Sky pixels given a spurious depth.
    sigma_d_px : float
        Disparity noise used, in pixels of this image.
    edge_lost : ndarray of bool, shape (H, W)
        Foreground edge pixels left without depth.
    flying : ndarray of bool, shape (H, W)
        Edge pixels given a depth between the edge's and the background's.
    stray : ndarray of bool, shape (H, W)
        Pixels of stray patches (thin structures and trunk feet) pushed back.
    """

    depth_m: np.ndarray
    fattened: np.ndarray
    spurious: np.ndarray
    sigma_d_px: float
    edge_lost: np.ndarray
    flying: np.ndarray
    stray: np.ndarray


def _scale_of(camera: Camera) -> float:
    return max(camera.width, camera.height) / 1920.0


def depth_sigma_m(depth_m, camera: Camera, config: StereoConfig = StereoConfig()):
    """The model's depth standard deviation sigma_z = z^2 sigma_d / (f B) (metres)."""
    return np.asarray(depth_m) ** 2 * config.disparity_noise_for(camera) / (camera.fx * camera.baseline_m)


def _correlated_normal(rng: np.random.Generator, shape, sigma_px: float) -> np.ndarray:
    """Unit-variance Gaussian noise with a Gaussian correlation of ``sigma_px`` pixels."""
    white = rng.standard_normal(shape).astype(np.float32)
    if sigma_px <= 0.3:
        return white
    smooth = cv2.GaussianBlur(white, (0, 0), sigma_px)
    # Rescale by the field's own spread: 1 / (4 pi s^2), the continuous variance after the
    # blur, is off by 20 % for sub-pixel s with a discrete kernel.
    return smooth / np.float32(np.std(smooth))


def _blobs(rng: np.random.Generator, shape, size_px: float, fraction: float) -> np.ndarray:
    """A random mask of smooth blobs of about ``size_px`` covering ``fraction`` of the image."""
    if fraction <= 0:
        return np.zeros(shape, bool)
    if fraction >= 1:
        return np.ones(shape, bool)
    field = _correlated_normal(rng, shape, max(size_px, 1.0))
    return field > np.quantile(field, 1 - fraction)


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def _edge_band(
    near: np.ndarray,
    hit: np.ndarray,
    reach_px: tuple[float, float],
    jump: float,
    rng: np.random.Generator,
    scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Foreground pixels within a reach (varied by region over ``reach_px``) of a pixel whose
    inverse depth is at least ``jump`` (1/m) smaller (or sky), and the farthest depth there."""
    radii = sorted({max(1, int(round(r))) for r in np.linspace(*reach_px, 3)})
    far = np.where(hit, near, np.float32(1e6)).astype(np.float32)
    region = _correlated_normal(rng, near.shape, 30 * scale)
    levels = np.digitize(region, np.quantile(region, np.linspace(0, 1, len(radii) + 1)[1:-1]))
    band = np.zeros(near.shape, bool)
    farthest = np.zeros(near.shape, np.float32)
    with np.errstate(divide="ignore"):
        inverse = np.where(hit, 1.0 / near, 0.0).astype(np.float32)
    for level, radius in enumerate(radii):
        grown = cv2.dilate(far, _disc(radius))
        here = (levels == level) & hit & (cv2.erode(inverse, _disc(radius)) <= inverse - jump)
        band |= here
        farthest[here] = grown[here]
    return band, farthest


def _thin(structure: np.ndarray, width_px: float) -> np.ndarray:
    """Pixels of ``structure`` (bool) on parts narrower than ``width_px``: no pixel of it within
    half the width lies deeper inside it."""
    from scipy.ndimage import distance_transform_edt

    half = width_px / 2
    inside = distance_transform_edt(structure).astype(np.float32)
    return structure & (cv2.dilate(inside, _disc(max(1, int(round(half))))) < half + 0.5)


def _stray_patches(
    mask: np.ndarray, fraction: float, push_m: tuple[float, float], size_px: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Smooth patches covering ``fraction`` of ``mask`` and each pixel's push back (metres)."""
    if fraction <= 0 or not mask.any():
        return np.zeros(mask.shape, bool), np.zeros(mask.shape, np.float32)
    field = _correlated_normal(rng, mask.shape, max(size_px, 1.0))
    patches = mask & (field > np.quantile(field[mask], 1 - fraction))
    # one push per patch, nearly constant within it: a patch is one wrong match
    level = 0.5 + 0.5 * np.tanh(_correlated_normal(rng, mask.shape, max(4 * size_px, 1.0)))
    push = (push_m[0] + (push_m[1] - push_m[0]) * level).astype(np.float32)
    return patches, push


def simulate_stereo(
    depth_m: np.ndarray,
    camera: Camera,
    config: StereoConfig = StereoConfig(),
    *,
    seed: int,
    frame: int = 0,
    random_streams: str = "named",
    labels: np.ndarray | None = None,
) -> StereoDepth:
    """ZED-like depth from an exact depth image.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Exact depth along the optical axis in metres; 0 (or non-finite) where nothing was hit.
    camera : Camera
        Gives f (``fx``), the baseline and the resolution scale.
    config : StereoConfig
    seed : int
        Seed of the noise, fattening regions, sky blobs, edge bands and stray patches (the
        tree seed: its ``stereo_*`` streams, :mod:`datr_tools.synth.streams`).
    frame : int
        Frame index (each frame of a tree draws its own noise).
    random_streams : {"named", "legacy"}
        The streams' numbering (``"legacy"`` for the frozen validation splits).
    labels : ndarray, shape (H, W), uint8, optional
        The scene's labels (:data:`datr_tools.synth.scene.LABELS`): the trees whose thin
        branches carry flying pixels and strays, and where trunks meet the ground, for the
        stray patches at trunk feet (without labels: structures against the sky, no feet).

    Returns
    -------
    StereoDepth
    """
    depth_m = np.asarray(depth_m, dtype=np.float32)
    if depth_m.shape != camera.shape:
        raise DatrInputError(f"depth has shape {depth_m.shape}, camera expects {camera.shape}")
    rng = stream("stereo_noise", seed, frame=frame, numbering=random_streams)
    scale = _scale_of(camera)
    hit = np.isfinite(depth_m) & (depth_m > 0)
    near = np.where(hit, depth_m, np.float32(np.inf))
    edge_lost = flying = stray = np.zeros(depth_m.shape, bool)
    realism = stream("stereo_realism", seed, frame=frame, numbering=random_streams)
    with_edges = config.edge_loss_px[1] * scale >= 0.5
    # a disparity jump of j sensor pixels is a jump of j / (f B) in inverse depth (f at any scale: j scales with it)
    jump = config.edge_jump_px * scale / (camera.fx * camera.baseline_m)
    # thin structures: the trees' branches (by label), or anything against the sky without labels
    from datr_tools.synth.scene import LABELS

    trees = (
        hit
        if labels is None
        else np.isin(labels, [LABELS["target_tree"], LABELS["neighbour_tree"], LABELS["back_row_tree"]])
    )
    thin = _thin(trees, config.thin_width_px * scale)
    if with_edges:
        band, farthest = _edge_band(
            near, hit, (config.edge_loss_px[0] * scale, config.edge_loss_px[1] * scale), jump, realism, scale
        )
        flying = band & thin & (realism.random(depth_m.shape) < config.flying_fraction)
        edge_lost = band & ~flying

    fattened = np.zeros(depth_m.shape, bool)
    out = near.copy()
    reach = config.fattening_px * scale
    if reach >= 0.5:
        # Two reaches, chosen per region: fattening varies with texture along real edges.
        grown = []
        for radius in (max(1, int(round(reach / 2))), max(1, int(round(reach)))):
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
            grown.append(cv2.erode(np.where(hit, depth_m, np.float32(1e6)), kernel))
        wide = _blobs(rng, depth_m.shape, 30 * scale, 0.5)
        nearest = np.where(wide, grown[1], grown[0])
        fattened = (nearest < 1e5) & (~hit | (near > config.fattening_depth_ratio * nearest))
        out[fattened] = nearest[fattened]

    sky = ~hit & ~fattened
    spurious = np.zeros(depth_m.shape, bool)
    if config.sky_spurious_fraction > 0 and hit.any() and sky.any():
        from scipy.ndimage import distance_transform_edt

        distance, (rows, cols) = distance_transform_edt(~hit, return_indices=True)
        close = sky & (distance < config.sky_spurious_reach_px * scale)
        spurious = close & _blobs(rng, depth_m.shape, 12 * scale, config.sky_spurious_fraction)
        # A wrong match: the branch's depth pushed back by a smooth random amount.
        push = 1.0 + 0.5 * np.abs(_correlated_normal(rng, depth_m.shape, 15 * scale))
        out[spurious] = depth_m[rows[spurious], cols[spurious]] * push[spurious]

    if with_edges:
        # a mixed match lands between the edge and what lies behind it (at most flying_reach_m behind)
        front = near[flying]
        behind = np.minimum(farthest[flying], front + np.float32(config.flying_reach_m))
        out[flying] = front + realism.uniform(0.15, 0.85, int(flying.sum())).astype(np.float32) * (behind - front)
        out[edge_lost] = np.inf
    strays = stream("stereo_strays", seed, frame=frame, numbering=random_streams)
    if config.stray_fraction > 0 and hit.any():
        stray, push = _stray_patches(
            thin & np.isfinite(out) & ~flying, config.stray_fraction, config.stray_push_m, 6 * scale, strays
        )
        out[stray] += push[stray]
    if labels is not None and config.foot_stray_probability > 0 and strays.random() < config.foot_stray_probability:
        from scipy.ndimage import distance_transform_edt

        feet = (
            np.isin(labels, [LABELS["target_tree"], LABELS["neighbour_tree"]])
            & np.isfinite(out)
            & (distance_transform_edt(labels != LABELS["ground"]) <= config.foot_reach_px * scale)
        )
        foot_stray, push = _stray_patches(feet, config.foot_stray_fraction, config.foot_push_m, 8 * scale, strays)
        out[foot_stray] += push[foot_stray]
        stray = stray | foot_stray

    valid = np.isfinite(out)
    sigma_d = config.disparity_noise_for(camera)
    if sigma_d > 0:
        focal_baseline = np.float32(camera.fx * camera.baseline_m)
        disparity = np.where(valid, focal_baseline / np.where(valid, out, 1), 0)
        disparity = disparity + sigma_d * _correlated_normal(rng, depth_m.shape, config.noise_correlation_px * scale)
        valid &= disparity > 0
        out = np.where(valid, focal_baseline / np.where(valid, disparity, 1), np.inf)
    valid &= (out >= config.min_range_m) & (out <= config.max_range_m)
    return StereoDepth(
        depth_m=np.where(valid, out, 0).astype(np.float32),
        fattened=fattened & valid,
        spurious=spurious & valid,
        sigma_d_px=float(sigma_d),
        edge_lost=edge_lost,
        flying=flying & valid,
        stray=stray & valid,
    )
