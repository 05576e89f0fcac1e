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
- **Range**: depth outside [``min_range_m``, ``max_range_m``] is invalid.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from datr_tools.camera import Camera
from datr_tools.errors import DatrInputError


@dataclass(frozen=True)
class StereoConfig:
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
    min_range_m, max_range_m : float
        Valid depth range.
    """

    disparity_noise_px: float = 0.20
    noise_correlation_px: float = 2.0
    fattening_px: float = 6.0
    fattening_depth_ratio: float = 1.3
    sky_spurious_fraction: float = 0.25
    sky_spurious_reach_px: float = 40.0
    min_range_m: float = 0.3
    max_range_m: float = 8.0

    def __post_init__(self):
        if self.disparity_noise_px < 0 or self.fattening_px < 0 or not 0 <= self.sky_spurious_fraction <= 1:
            raise DatrInputError("StereoConfig: noise, fattening and spurious fraction must be non-negative (fraction <= 1)")
        if not 0 < self.min_range_m < self.max_range_m:
            raise DatrInputError("StereoConfig: need 0 < min_range_m < max_range_m")

    def to_dict(self) -> dict:
        return asdict(self)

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
    """

    depth_m: np.ndarray
    fattened: np.ndarray
    spurious: np.ndarray
    sigma_d_px: float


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


def simulate_stereo(depth_m: np.ndarray, camera: Camera, config: StereoConfig = StereoConfig(), *, seed: int) -> StereoDepth:
    """ZED-like depth from an exact depth image.

    Parameters
    ----------
    depth_m : ndarray, shape (H, W), float
        Exact depth along the optical axis in metres; 0 (or non-finite) where nothing was hit.
    camera : Camera
        Gives f (``fx``), the baseline and the resolution scale.
    config : StereoConfig
    seed : int
        Seed of the noise, fattening regions and sky blobs.

    Returns
    -------
    StereoDepth
    """
    depth_m = np.asarray(depth_m, dtype=np.float32)
    if depth_m.shape != camera.shape:
        raise DatrInputError(f"depth has shape {depth_m.shape}, camera expects {camera.shape}")
    rng = np.random.default_rng([int(seed), 5])
    scale = _scale_of(camera)
    hit = np.isfinite(depth_m) & (depth_m > 0)
    near = np.where(hit, depth_m, np.float32(np.inf))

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
    )
