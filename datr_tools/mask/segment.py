"""The learned segmenter: the target tree's pixels, given where its trunk stands.

The rule-based stages decide pixel by pixel what is near enough, not sky and not ground; which
tree a branch belongs to is a question of the whole frame — where the branch leads, what it
crosses, which trunk it grows from — and the rules answer it worst (a neighbour's branch crossing
in front of the target at its depth, the crown of a tall tree against the sky, a thin young
tree beside a post). The segmenter answers it with a network that sees the whole frame and is
told where the target stands:

- a **coarse U-Net** on a grid of about ``working_px_per_m`` cells per metre at the tree's depth
  (a quarter of the sensor's pixels at 1.4 m; the same metric grid at every resolution). Per cell:
  mean colour, depth relative to the target trunk's and how much of the cell has depth, height
  above the ground plane, the sideways and vertical offset from the target's trunk (the target
  stage's anchor, metres), and how much of the cell the rule-based stages keep (depth, sky and
  ground). Five levels (16x coarser at the bottom) see about 1.4 m around each cell: a branch and
  the trunk it leads to. It gives each cell a probability and features;
- a **pixel head** (two hidden layers, per pixel) decides the full-resolution pixels of the cells
  the coarse net is unsure of (probability within ``uncertain_band``) from those features
  (bilinear between cells) and the pixel's own colour, colour against its surroundings, depth
  relative to the trunk's, whether it has depth and the rule-based mask: edges, thin twigs and
  stereo bleeding are decided at full resolution. Other pixels keep the coarse decision.

Pixels with probability at least ``threshold`` stay where they connect to the target trunk's
component across gaps of at most ``max_gap_m`` (detached fragments are neighbours' twigs).
Trained only on the data engine's labelled frames (``datr mask-train``); the shipped weights and
their card are in ``datr_tools/data/segmenter/``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError
from datr_tools.io.camera import Camera
from datr_tools.mask.cleanup import attached_components, drop_regions
from datr_tools.mask.stage import StageResult
from datr_tools.mask.target import TrunkCandidate

COARSE_CHANNELS = 9
PIXEL_CHANNELS = 9
# Inputs are metres divided by these, so that they stay within a few units.
DEPTH_SCALE_M = 0.5
OFFSET_SCALE_M = 1.0
HEIGHT_SCALE_M = 1.0
MAX_RELATIVE_DEPTH = 3.0
# The pixel head's colour context: the mean colour of a window this wide (metres at the tree's depth).
COLOUR_WINDOW_M = 0.012
WEIGHTS = ("segmenter", "segmenter.pt")


@dataclass(frozen=True)
class SegmentConfig(Config):
    """Options of the learned segmenter.

    Attributes
    ----------
    weights : str
        A weights file (``.pt`` state dict with its ``.json`` architecture beside it); empty: the
        shipped ones.
    working_px_per_m : float
        Cells per metre of the coarse grid at the target's depth (the shipped net's training value).
    threshold : float
        Pixels with at least this probability are the target's.
    uncertain_band : (float, float)
        Cells with a coarse probability inside this range are decided pixel by pixel.
    mirror_check : bool
        Also read the mirrored frame (one more coarse pass) and report how far the two readings
        agree (:class:`Segmentation`: ``mirror_agreement``), for the mask's confidence.
    max_gap_m : float
        Kept pixels connect to the trunk's component across gaps of at most this (metres at the
        tree's depth); 0 keeps every pixel above the threshold.
    enabled : bool
        False passes the mask through.
    """

    weights: str = ""
    working_px_per_m: float = 225.0
    threshold: float = 0.5
    uncertain_band: tuple[float, float] = (0.03, 0.97)
    mirror_check: bool = True
    max_gap_m: float = 0.03
    enabled: bool = True

    def __post_init__(self):
        check_range(self, "working_px_per_m", low=10.0, high=2000.0)
        check_range(self, "threshold", low=0.0, high=1.0, low_open=True, high_open=True)
        check_range(self, "max_gap_m", low=0.0, high=1.0)
        low, high = self.uncertain_band
        if not 0 <= low < high <= 1:
            raise DatrInputError(
                f"SegmentConfig 'uncertain_band' must be (low, high) in [0, 1], got {self.uncertain_band}"
            )


# Integer cells (whole pixels per cell, as the training frames were prepared) are kept while they
# give the working grid within this share of ``working_px_per_m``; other frames are resampled.
CELL_TOLERANCE = 0.15


def cells_per_px(pixels_per_m: float, working_px_per_m: float) -> float:
    """The coarse grid's scale: cells per image pixel.

    ``1 / n`` for a whole number of pixels per cell when that grid lies within ``CELL_TOLERANCE``
    of ``working_px_per_m`` (the ZED frames at 0.5 and 1 of the sensor: 2 and 4 px per cell at
    1.4 m); otherwise exactly ``working_px_per_m / pixels_per_m`` (any other resolution or distance).
    """
    block = max(1, round(pixels_per_m / working_px_per_m))
    if abs(pixels_per_m / block - working_px_per_m) <= CELL_TOLERANCE * working_px_per_m:
        return 1.0 / block
    return working_px_per_m / pixels_per_m


def grid_shape(shape: tuple[int, int], scale: float) -> tuple[int, int]:
    """(rows, columns) of the coarse grid of an image of ``shape`` at ``scale`` cells per pixel."""
    return max(1, int(np.ceil(shape[0] * scale - 1e-6))), max(1, int(np.ceil(shape[1] * scale - 1e-6)))


def _cell_mean(image: np.ndarray, scale: float, shape: tuple[int, int]) -> np.ndarray:
    """Mean of the image over each cell (float32, ``shape`` cells; edge cells padded with the image's edge)."""
    import cv2

    image = image.astype(np.float32)
    block = 1.0 / scale
    if float(block).is_integer():  # whole cells: their exact means
        pad_rows, pad_cols = shape[0] * int(block) - image.shape[0], shape[1] * int(block) - image.shape[1]
        image = cv2.copyMakeBorder(image, 0, pad_rows, 0, pad_cols, cv2.BORDER_REPLICATE)
    interpolation = cv2.INTER_AREA if scale <= 1 else cv2.INTER_LINEAR
    return cv2.resize(image, (shape[1], shape[0]), interpolation=interpolation)


def _nearest_depth(depth_m: np.ndarray, scale: float, shape: tuple[int, int]) -> np.ndarray:
    """The nearest valid depth within each cell (inf without one)."""
    import cv2

    side = max(1, int(np.ceil(1.0 / scale - 1e-6)))
    nearest = cv2.erode(
        np.where(np.isfinite(depth_m), depth_m, np.inf).astype(np.float32),
        np.ones((side, side), np.uint8),
        anchor=(0, 0),
        borderType=cv2.BORDER_CONSTANT,
        borderValue=np.inf,
    )
    rows = np.minimum((np.arange(shape[0]) / scale).astype(int), depth_m.shape[0] - 1)
    cols = np.minimum((np.arange(shape[1]) / scale).astype(int), depth_m.shape[1] - 1)
    return nearest[np.ix_(rows, cols)]


def coarse_inputs(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    plane: np.ndarray | None,
    foreground: np.ndarray,
    anchor: TrunkCandidate,
    tree_depth_m: float,
    scale: float,
) -> np.ndarray:
    """The coarse net's inputs, float32 (``COARSE_CHANNELS``, h, w) on the grid of ``scale`` cells per pixel.

    Channels: mean colour (3, 0-1), the nearest depth of the cell relative to the target's
    (``DEPTH_SCALE_M``, 0 without depth), the fraction of the cell with depth, height above the
    ground plane of that nearest point (``HEIGHT_SCALE_M``, 0 without depth or plane), sideways and
    vertical offset from the target's anchor (``OFFSET_SCALE_M``, metres at the tree's depth) and
    the fraction of the cell in ``foreground`` (the rule-based stages' mask).
    """
    shape = grid_shape(depth_m.shape, scale)
    nearest = _nearest_depth(depth_m, scale, shape)
    has_depth = np.isfinite(nearest)
    relative = np.where(
        has_depth, np.clip((nearest - tree_depth_m) / DEPTH_SCALE_M, -MAX_RELATIVE_DEPTH, MAX_RELATIVE_DEPTH), 0
    )
    heights = np.zeros(shape, np.float32)
    rows, cols = (np.arange(shape[0]) + 0.5) / scale - 0.5, (np.arange(shape[1]) + 0.5) / scale - 0.5
    if plane is not None:
        ray = plane[0] * (cols[None, :] - camera.cx) / camera.fx + plane[1] * (rows[:, None] - camera.cy) / camera.fy
        heights = np.where(
            has_depth, (np.where(has_depth, nearest, 0) * (ray + plane[2]) + plane[3]) / HEIGHT_SCALE_M, 0
        )
    metres_per_cell = tree_depth_m / (camera.fx * scale)
    anchor_row, anchor_col = anchor.anchor_px
    sideways = (np.arange(shape[1]) - anchor_col * scale)[None, :] * metres_per_cell / OFFSET_SCALE_M
    downward = (np.arange(shape[0]) - anchor_row * scale)[:, None] * metres_per_cell / OFFSET_SCALE_M
    colour = _cell_mean(rgb, scale, shape) / 255.0
    return np.stack(
        [
            *np.moveaxis(colour, -1, 0),
            relative,
            _cell_mean(np.isfinite(depth_m), scale, shape),
            np.clip(heights, -1.0, 5.0),
            np.broadcast_to(sideways, shape),
            np.broadcast_to(downward, shape),
            _cell_mean(foreground, scale, shape),
        ]
    ).astype(np.float32)


def colour_context(rgb: np.ndarray, pixels_per_m: float) -> np.ndarray:
    """Each pixel's colour minus the mean colour of a ``COLOUR_WINDOW_M`` window around it
    (float32 (H, W, 3), 0-1 units): a twig against the sky, a trunk's edge against the grass."""
    import cv2

    window = max(3, int(round(COLOUR_WINDOW_M * pixels_per_m)) | 1)
    image = rgb.astype(np.float32) / 255.0
    return image - cv2.blur(image, (window, window))


def pixel_inputs(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    foreground: np.ndarray,
    context: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    tree_depth_m: float,
) -> np.ndarray:
    """The pixel head's own inputs, float32 (P, ``PIXEL_CHANNELS``), of the pixels (rows, cols).

    Colour (3, 0-1), colour against its surroundings (3, :func:`colour_context`), depth relative
    to the target's (``DEPTH_SCALE_M``, 0 without depth), whether it has depth, and the rule-based mask.
    """
    depth = depth_m[rows, cols]
    has_depth = np.isfinite(depth)
    relative = np.where(
        has_depth,
        np.clip(
            (np.where(has_depth, depth, 0) - tree_depth_m) / DEPTH_SCALE_M, -MAX_RELATIVE_DEPTH, MAX_RELATIVE_DEPTH
        ),
        0,
    )
    return np.concatenate(
        [
            rgb[rows, cols].astype(np.float32) / 255.0,
            context[rows, cols],
            relative[:, None],
            has_depth[:, None],
            foreground[rows, cols][:, None],
        ],
        axis=1,
    ).astype(np.float32)


DEFAULT_WIDTHS = (16, 32, 48, 64, 96)


def build_segment_net(widths: tuple[int, ...] = DEFAULT_WIDTHS, head_width: int = 32):
    """The segmenter (torch.nn.Module): a coarse U-Net with ``len(widths)`` levels and a pixel head.

    ``net.coarse(x)`` maps inputs (N, ``COARSE_CHANNELS``, h, w) to logits (N, 1, h, w) and
    features (N, widths[0], h, w); ``net.head(features, inputs)`` maps the features sampled at
    pixels (P, widths[0] + 1, the coarse logit last) and the pixels' inputs (P, ``PIXEL_CHANNELS``)
    to logits (P,).
    """
    import torch
    from torch import nn

    def block(cin: int, cout: int) -> nn.Module:
        return nn.Sequential(
            nn.Conv2d(cin, cout, 3, padding=1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
            nn.Conv2d(cout, cout, 3, padding=1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )

    class SegmentNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.levels = len(widths)
            self.encoders = nn.ModuleList(
                block(a, b) for a, b in zip((COARSE_CHANNELS, *widths[:-1]), widths, strict=True)
            )
            self.decoders = nn.ModuleList(
                block(widths[k + 1] + widths[k], widths[k]) for k in reversed(range(len(widths) - 1))
            )
            self.coarse_out = nn.Conv2d(widths[0], 1, 1)
            self.pixel_head = nn.Sequential(
                nn.Linear(widths[0] + 1 + PIXEL_CHANNELS, head_width),
                nn.ReLU(inplace=True),
                nn.Linear(head_width, head_width),
                nn.ReLU(inplace=True),
                nn.Linear(head_width, 1),
            )

        def coarse(self, x):
            f = nn.functional
            height, width = x.shape[-2:]
            multiple = 2 ** (self.levels - 1)
            x = f.pad(x, (0, -width % multiple, 0, -height % multiple), mode="replicate")
            skips = []
            for level, encoder in enumerate(self.encoders):
                x = encoder(x if level == 0 else f.max_pool2d(x, 2))
                skips.append(x)
            x = skips.pop()
            for decoder in self.decoders:
                x = decoder(
                    torch.cat(
                        [f.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False), skips.pop()], 1
                    )
                )
            return self.coarse_out(x)[..., :height, :width], x[..., :height, :width]

        def head(self, features, inputs):
            return self.pixel_head(torch.cat([features, inputs], 1))[:, 0]

    return SegmentNet()


def sample_cells(features, logits, rows: np.ndarray, cols: np.ndarray, scale: float):
    """Coarse features and logit at full-resolution pixels, bilinear between cell centres: a tensor (P, F + 1).

    ``features`` (1, F, h, w) and ``logits`` (1, 1, h, w) are torch tensors of one frame.
    """
    import torch

    grid_h, grid_w = features.shape[-2:]
    # a pixel's position in cell units, normalised to [-1, 1] over the cell centres (align_corners)
    x = ((cols + 0.5) * scale - 0.5) / max(grid_w - 1, 1) * 2 - 1
    y = ((rows + 0.5) * scale - 0.5) / max(grid_h - 1, 1) * 2 - 1
    grid = torch.from_numpy(np.stack([x, y], axis=1).astype(np.float32))[None, None]
    both = torch.cat([features, logits], 1)
    sampled = torch.nn.functional.grid_sample(both, grid, mode="bilinear", padding_mode="border", align_corners=True)
    return sampled[0, :, 0].T


def default_weights_path() -> Path:
    from datr_tools.data import packaged_path

    return packaged_path(*WEIGHTS)


_NETS: dict = {}


def load_segment_net(path: str | Path | None = None):
    """The segmenter with its weights (cached per file and modification time); None: the shipped ones.

    The architecture is read from the ``.json`` beside the weights; the weights with
    ``torch.load(weights_only=True)``.
    """
    import torch

    path = Path(path) if path else default_weights_path()
    if not path.exists():
        raise DatrInputError("segmenter weights not found (train them with datr mask-train)", path)
    key = (str(path.resolve()), path.stat().st_mtime)
    if key not in _NETS:
        card = path.with_suffix(".json")
        architecture = json.loads(card.read_text()).get("architecture", {}) if card.exists() else {}
        net = build_segment_net(
            widths=tuple(architecture.get("widths", DEFAULT_WIDTHS)), head_width=int(architecture.get("head_width", 32))
        )
        try:
            net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
        except Exception as error:  # an unreadable or mismatched file is a bad input
            raise DatrInputError(f"cannot load the segmenter weights ({type(error).__name__}: {error})", path) from None
        _NETS[key] = net.eval()
    return _NETS[key]


@dataclass(frozen=True)
class Segmentation:
    """What the segmenter decided.

    Attributes
    ----------
    mask : ndarray of bool, shape (H, W)
        The target's pixels (attached to its trunk).
    probability : ndarray of float32, shape (H, W)
        Each pixel's probability of being the target's (the pixel head's where it ran, else the
        coarse cell's).
    cells_per_px : float
        Scale of the coarse grid (:func:`cells_per_px`).
    head_pixels : int
        Pixels the pixel head decided.
    detached_px : int
        Pixels above the threshold dropped as detached from the trunk.
    mirror_agreement : float
        IoU of the coarse decisions of the frame and of its mirror image (flipped back): a net
        sure of the tree reads it the same both ways (NaN when not checked).
    """

    mask: np.ndarray
    probability: np.ndarray
    cells_per_px: float
    head_pixels: int
    detached_px: int
    mirror_agreement: float = float("nan")


def cell_of_pixels(shape: tuple[int, int], scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(row index (H, 1), column index (1, W)) of the coarse cell each image pixel lies in."""
    return (np.arange(shape[0]) * scale).astype(int)[:, None], (np.arange(shape[1]) * scale).astype(int)[None, :]


def _coarse_pass(net, inputs: np.ndarray, config: SegmentConfig):
    """The coarse net on one frame: (logits, features) tensors and the cells to decide pixel by pixel."""
    import cv2
    import torch

    logits, features = net.coarse(torch.from_numpy(inputs)[None])
    coarse = torch.sigmoid(logits)[0, 0].numpy()
    low, high = config.uncertain_band
    unsure = cv2.dilate(((coarse > low) & (coarse < high)).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return logits, features, coarse, unsure


def _mirror_agreement(net, inputs: np.ndarray, coarse: np.ndarray) -> float:
    """IoU of the coarse decisions (probability >= 0.5) of the frame and of its mirror, flipped back."""
    import torch

    mirrored = inputs[..., ::-1].copy()
    mirrored[6] = -mirrored[6]  # the sideways offset changes sign
    logits, _ = net.coarse(torch.from_numpy(mirrored)[None])
    other = torch.sigmoid(logits)[0, 0].numpy()[..., ::-1] >= 0.5
    ours = coarse >= 0.5
    union = (ours | other).sum()
    return float((ours & other).sum() / union) if union else 1.0


def segment(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    camera: Camera,
    plane: np.ndarray | None,
    foreground: np.ndarray,
    anchor: TrunkCandidate,
    *,
    config: SegmentConfig = SegmentConfig(),
) -> Segmentation:
    """The target's mask from the frame and where its trunk stands (see the module notes).

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
    depth_m : ndarray, shape (H, W), float
        Metric depth, NaN where invalid.
    camera : Camera
    plane : ndarray, shape (4,), or None
        Ground plane (camera frame, upward unit normal).
    foreground : ndarray of bool, shape (H, W)
        The rule-based stages' mask (distance, sky, ground).
    anchor : TrunkCandidate
        The target's trunk (the target stage's choice); its ``depth_m`` is the tree's depth.

    Returns
    -------
    Segmentation
    """
    import torch

    net = load_segment_net(config.weights or None)
    pixels_per_m = camera.fx / anchor.depth_m
    scale = cells_per_px(pixels_per_m, config.working_px_per_m)
    inputs = coarse_inputs(rgb, depth_m, camera, plane, foreground, anchor, anchor.depth_m, scale)
    cell_rows, cell_cols = cell_of_pixels(depth_m.shape, scale)
    with torch.inference_mode():
        logits, features, coarse, unsure = _coarse_pass(net, inputs, config)
        rows, cols = np.nonzero(unsure[cell_rows, cell_cols])
        own = pixel_inputs(rgb, depth_m, foreground, colour_context(rgb, pixels_per_m), rows, cols, anchor.depth_m)
        head = torch.sigmoid(net.head(sample_cells(features, logits, rows, cols, scale), torch.from_numpy(own))).numpy()
        agreement = _mirror_agreement(net, inputs, coarse) if config.mirror_check else float("nan")
    probability = coarse[cell_rows, cell_cols].astype(np.float32)
    probability[rows, cols] = head
    decided = probability >= config.threshold
    mask = decided
    if config.max_gap_m > 0:
        seed_box = max(3, int(round(0.03 * pixels_per_m)))
        mask, _ = attached_components(
            decided, anchor.anchor_px, config.max_gap_m * pixels_per_m, 3, seed_box_px=seed_box
        )
    return Segmentation(mask, probability, scale, int(rows.size), int((decided & ~mask).sum()), agreement)


def segment_stage(frame, mask: np.ndarray, config: SegmentConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`segment`
    of the target the target stage chose, from the mask the rule-based stages left.

    ``products``: ``segment_probability`` (the probability image) and ``mirror_agreement``, for
    the mask's confidence.
    """
    if not config.enabled:
        return StageResult("segment", mask, {"enabled": False})
    choice = frame.require("target", "segment")
    anchor = choice.target
    if not np.isfinite(anchor.depth_m):
        raise DatrInputError(f"the target at pixel {anchor.anchor_px[::-1]} has no depth: click on the trunk itself")
    result = segment(
        frame.rgb, frame.depth_m, frame.camera, frame.measured.get("ground_plane"), mask, anchor, config=config
    )
    # The net may restore what the sky and ground stages took, never what lies beyond the depth band.
    in_band = result.mask & frame.mask_after("distance")
    kept = drop_regions(in_band, anchor.anchor_px, frame.measured.get("drop_px", ()))
    info = {
        "enabled": True,
        "weights": config.weights or "/".join(("datr_tools/data", *WEIGHTS)),
        "cells_per_px": round(result.cells_per_px, 5),
        "head_pixels": result.head_pixels,
        "detached_px": result.detached_px,
        "beyond_depth_band_px": int((result.mask & ~in_band).sum()),
        "dropped_px": int((in_band & ~kept).sum()),
        "mirror_agreement": round(result.mirror_agreement, 4) if np.isfinite(result.mirror_agreement) else None,
    }
    debug = {"probability": result.probability} if frame.debug else None
    products = {"segment_probability": result.probability, "mirror_agreement": result.mirror_agreement}
    return StageResult("segment", kept, info, debug, products)
