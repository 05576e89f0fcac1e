"""Configuration of MM-Recon: model size, canonical frame, diffusion and training (one frozen dataclass)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.io.json_files import read_json_object

VARIANTS = ("mm-recon", "rgb-only")


@dataclass(frozen=True)
class MMReconConfig(Config):
    """Everything that defines an MM-Recon model and how it is trained.

    Lengths named ``*_canon`` are in the canonical frame: camera-frame metres divided by the
    median depth of the partial cloud (scale-free; a tree 2 m away has depth ~1).

    Attributes
    ----------
    variant : str
        ``"mm-recon"`` (RGB + colourised depth + partial cloud) or ``"rgb-only"`` (the ablation:
        the depth and point tokens are dropped; anchors are mask pixels lifted with a depth the
        RGB encoder predicts).
    image_height_px, image_width_px : int
        Size the masked RGB and colourised depth are resized to (a crop around the mask).
    image_channels : int
        Feature channels of each image encoder's output map (stride 2).
    point_tokens : int
        Patch tokens of the point-cloud transformer (centres drawn from the input cloud).
    input_points : int
        Points of the partial cloud the point transformer reads.
    patch_neighbours : int
        Points per patch (and per anchor's local neighbourhood).
    width : int
        Transformer and conditioning width.
    transformer_layers, heads : int
        Point-cloud transformer depth and attention heads.
    denoiser_width, denoiser_blocks : int
        Width and residual blocks of the per-point denoiser.
    slots_per_anchor : int
        Most completion points one anchor may add (k).
    voxel_canon : float
        Voxel size of the anchor set and the ground-truth targets (~1 cm at 2 m).
    max_offset_canon : float
        Unseen ground-truth points farther than this from every anchor are not targets.
    offset_std_canon : float
        Offsets are divided by this before diffusion (unit-variance data).
    diffusion_steps : int
        Training timesteps T of the DDPM (cosine schedule).
    sampling_steps : int
        DDIM steps at inference (<= 50).
    batch_trees, query_anchors : int
        Views per training step and anchors per view that carry the loss.
    learning_rate, weight_decay : float
    steps : int
        Training steps.
    bf16 : bool
        bf16 autocast. Off for ``small``: on this shared 2-core machine it measured slower than fp32.
    """

    variant: str = "mm-recon"
    image_height_px: int = 256
    image_width_px: int = 160
    image_channels: int = 16
    point_tokens: int = 128
    input_points: int = 2048
    patch_neighbours: int = 16
    width: int = 128
    transformer_layers: int = 3
    heads: int = 4
    denoiser_width: int = 192
    denoiser_blocks: int = 3
    slots_per_anchor: int = 4
    voxel_canon: float = 0.005
    max_offset_canon: float = 0.075
    offset_std_canon: float = 0.02
    diffusion_steps: int = 1000
    sampling_steps: int = 25
    batch_trees: int = 4
    query_anchors: int = 256
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    steps: int = 2000
    bf16: bool = False

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise DatrInputError(f"unknown MM-Recon variant {self.variant!r}; choose one of {', '.join(VARIANTS)}")
        if not 1 <= self.sampling_steps <= self.diffusion_steps:
            raise DatrInputError("sampling_steps must lie between 1 and diffusion_steps")

    @property
    def uses_depth(self) -> bool:
        return self.variant == "mm-recon"

    @classmethod
    def load(cls, path: str | Path) -> MMReconConfig:
        return cls.from_dict(read_json_object(path, what="MM-Recon configuration"), source=path)


PRESETS = {
    # a model that runs in seconds (tests)
    "tiny": MMReconConfig(
        image_height_px=64,
        image_width_px=40,
        image_channels=8,
        point_tokens=32,
        input_points=256,
        patch_neighbours=8,
        width=32,
        transformer_layers=1,
        heads=2,
        denoiser_width=32,
        denoiser_blocks=1,
        batch_trees=2,
        query_anchors=64,
        steps=2,
        sampling_steps=4,
        bf16=False,
    ),
    # the shipped CPU model: trains in <= 90 min on 2 cores
    "small": MMReconConfig(),
    # GPU size (--device cuda)
    "base": MMReconConfig(
        image_height_px=512,
        image_width_px=320,
        image_channels=64,
        point_tokens=512,
        input_points=8192,
        width=384,
        transformer_layers=8,
        heads=8,
        denoiser_width=512,
        denoiser_blocks=6,
        batch_trees=16,
        query_anchors=2048,
        steps=60000,
        learning_rate=5e-4,
        sampling_steps=50,
    ),
}


def preset(name: str, *, variant: str = "mm-recon", **overrides) -> MMReconConfig:
    """A named configuration (``tiny``, ``small``, ``base``) for ``variant``."""
    if name not in PRESETS:
        raise DatrInputError(f"unknown configuration {name!r}; choose one of {', '.join(PRESETS)}")
    return replace(PRESETS[name], variant=variant, **overrides)
