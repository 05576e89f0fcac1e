"""Stage 6: learned refinement of the heuristic mask (a small fully-convolutional net).

The heuristic stages leave three kinds of error: target branches that cross a neighbour's
trunk at the same depth handed to the neighbour (and the converse), stereo bleeding over the
back row's twigs, and trellis wires the Hough test misses; the ground cut also takes the
trunk's foot. The refiner re-decides every *candidate* pixel (:func:`refine_candidates`: the
mask after the ground stage, which holds almost all of the tree, and the box under the target
trunk's lowest pixel) from

- a block grid of about ``working_px_per_m`` cells per metre at the tree's distance (the
  neighbour stage's grid), with per cell: the fractions of candidate / neighbour-stage /
  clean-up pixels, depth relative to the tree's (and how much of the cell has depth), mean
  colour, sideways offset from the target trunk, height above the trunk base, distance
  to the nearest other trunk (all in metres) and the neighbour stage's ownership margin and
  path length to the target trunk (:func:`datr_tools.mask.neighbours.ownership_grids`: a
  close call between two trunks is where that stage errs). A small U-Net (two poolings) turns
  them into ``block_features`` features per cell;
- per pixel: the three stage masks, colour, colour minus its local mean, depth relative to
  the tree's and whether there is depth, and (``context`` nets, the shipped one) the
  full-resolution local context of :func:`pixel_context` (window means of the masks, distances
  to their edges, colour gradient, local depth contrast) — combined with the pixel's cell
  features by a per-pixel head (1x1 layers) into the probability that the pixel is the target
  tree's. Thin branches are narrower than a cell: without the local context the head cannot
  tell a branch pixel from the sky beside it.

Pixels with probability ≥ ``threshold`` (0.5) stay where they connect to the trunk's component
across gaps of at most ``max_gap_m`` (3 cm). Inputs are metric (depth and sizes at the
tree's distance) so one model serves every resolution. The shipped weights
(``datr_tools/data/mask_refiner/refine_net.pt``, a state dict read with ``weights_only=True``) were trained
by ``datr mask-train`` on ``datr synth`` frames; see ``refine_net.json`` next to them.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from itertools import pairwise
from typing import cast

import numpy as np

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.mask.cleanup import attached_components
from datr_tools.mask.concurrency import run_concurrently
from datr_tools.mask.stage import StageResult

BLOCK_CHANNELS = 13
PIXEL_CHANNELS = 12
CONTEXT_CHANNELS = 10
CLEANUP_CHANNEL = 2
DEPTH_RANGE_M = 0.5
MAX_TRUNK_DISTANCE_M = 2.0
# Distances to a mask's edge saturate here (cm at the tree's distance): beyond, a pixel is
# inside a trunk or far from the tree, and the exact distance does not matter.
MAX_EDGE_DISTANCE_CM = 5.0
HEAD_CHUNK_PX = 4096


@dataclass(frozen=True)
class RefineConfig(Config):
    """Parameters of the learned refinement.

    Attributes
    ----------
    weights : str
        State-dict file of the net; ``""`` = the bundled ``datr_tools/data/mask_refiner/refine_net.pt``.
    threshold : float
        Candidate pixels with a target probability at least this stay.
    working_px_per_m : float
        Resolution of the net's block grid at the tree's distance (pixels per metre); must match
        the one the weights were trained with.
    torch_threads : int
        CPU threads for the net while it runs (restored after): the net is small, and on a
        shared machine more threads spend more CPU time waiting than they save.
    trunk_foot_m : float
        The net also re-decides the sky stage's pixels up to this far below the target trunk's
        lowest pixel, across its width (:func:`refine_candidates`): the ground cut, 3 cm above
        a plane fitted to noisy stereo, takes the trunk's foot with the soil. 0 disables it.
    max_gap_m : float
        After the net, only the components within this gap of the trunk's component stay
        (:func:`~datr_tools.mask.cleanup.attached_components`, at most ``max_growth_rounds``
        rounds, the trunk's component found in a ``trunk_box_m`` square above its base): the
        net decides pixels one by one and leaves detached fragments of neighbours. 0 disables it.
    max_growth_rounds : int
    trunk_box_m : float
    enabled : bool
        False passes the clean-up mask through (the heuristic pipeline alone; for ablations).
    """

    weights: str = ""
    threshold: float = 0.5
    working_px_per_m: float = 100.0
    torch_threads: int = 1
    trunk_foot_m: float = 0.08
    max_gap_m: float = 0.03
    max_growth_rounds: int = 4
    trunk_box_m: float = 0.3
    enabled: bool = True


def _block_mean(image: np.ndarray, block: int) -> np.ndarray:
    """Mean over ``block`` x ``block`` cells (zero-padded at the far edges) of a float32 (H, W) or (H, W, C) image."""
    import cv2

    height, width = image.shape[:2]
    rows, cols = -(-height // block), -(-width // block)
    if rows * block != height or cols * block != width:
        image = cv2.copyMakeBorder(
            image, 0, rows * block - height, 0, cols * block - width, cv2.BORDER_CONSTANT, value=0
        )
    return cv2.resize(image, (cols, rows), interpolation=cv2.INTER_AREA)


def _window_mean(mask: np.ndarray, window: int) -> np.ndarray:
    """Fraction of a bool (H, W) mask in the ``window`` x ``window`` square around each pixel, float32.

    A box filter of the 8-bit mask: the float blur of the mask within a float32 rounding
    (1e-7), in half the time.
    """
    import cv2

    return cv2.boxFilter(np.ascontiguousarray(mask, dtype=bool).view(np.uint8), cv2.CV_32F, (window, window))


def _edge_distance(mask: np.ndarray, pixels_per_m: float, at: np.ndarray) -> np.ndarray:
    """Distance (cm at the tree's distance, saturated, over its saturation) of the pixels ``at``
    (flat indices) of ``mask`` to the nearest pixel outside it."""
    import cv2

    distance = np.take(cv2.distanceTransform(np.ascontiguousarray(mask, dtype=bool).view(np.uint8), cv2.DIST_L2, 3), at)
    return np.minimum(distance * (100.0 / pixels_per_m), MAX_EDGE_DISTANCE_CM) / MAX_EDGE_DISTANCE_CM


def pixel_context(
    rgb_float: np.ndarray,
    candidate: np.ndarray,
    cleanup_mask: np.ndarray,
    has_depth: np.ndarray,
    relative_depth: np.ndarray,
    *,
    pixels_per_m: float,
    sensor_scale: float,
    at: np.ndarray | None = None,
    threads: int = 1,
) -> np.ndarray:
    """Full-resolution local context of the pixels ``at`` (10 float32 values each).

    Thin branches are 1-3 px wide at half resolution, narrower than a block cell, so the cell
    features cannot tell a branch pixel from the sky beside it; these fixed filters (cheap at
    full resolution, unlike learned convolutions on one CPU thread) can: the clean-up and
    candidate masks averaged over a small and a larger window (3 and 7 px at half resolution,
    scaled with the sensor so that they cover the same size at the tree at any resolution),
    the has-depth fraction over the small window, the distance to the edge of the candidate and
    clean-up masks inside them and to the clean-up mask outside it (cm at the tree's distance),
    the colour gradient magnitude and relative depth minus its local mean.

    Parameters
    ----------
    rgb_float : ndarray, shape (H, W, 3), float32 in [0, 1]
    candidate, cleanup_mask, has_depth : ndarray of bool, shape (H, W)
    relative_depth : ndarray, shape (H, W), float32
    at : ndarray of int, shape (P,), optional
        Flat indices (row * W + column) of the pixels; every pixel when None.
    threads : int
        CPU threads (:func:`~datr_tools.mask.concurrency.run_concurrently`).

    Returns
    -------
    ndarray, shape (10, P), float32
    """
    at = np.arange(candidate.size) if at is None else at
    context = np.empty((CONTEXT_CHANNELS, at.size), np.float32)
    run_concurrently(
        _context_tasks(
            rgb_float,
            candidate,
            cleanup_mask,
            has_depth,
            relative_depth,
            pixels_per_m=pixels_per_m,
            sensor_scale=sensor_scale,
            at=at,
            out=context,
        ),
        threads=threads,
    )
    return context


def _context_tasks(
    rgb_float: np.ndarray,
    candidate: np.ndarray,
    cleanup_mask: np.ndarray,
    has_depth: np.ndarray,
    relative_depth: np.ndarray,
    *,
    pixels_per_m: float,
    sensor_scale: float,
    at: np.ndarray,
    out: np.ndarray,
) -> list:
    """:func:`pixel_context` as two tasks of about the same cost, each writing its own rows of ``out`` (10, P)."""
    import cv2

    small = 2 * int(round(2.0 * sensor_scale)) + 1
    large = 2 * int(round(6.0 * sensor_scale)) + 1

    # cv2 filters on the whole image (an order of magnitude faster than numpy's), the rest at the pixels only.
    def mask_windows():
        for row, (mask, window) in enumerate(
            [(cleanup_mask, small), (cleanup_mask, large), (candidate, small), (candidate, large)]
        ):
            out[row] = np.take(_window_mean(mask, window), at)
        out[6] = _edge_distance(cleanup_mask, pixels_per_m, at)
        out[7] = _edge_distance(~cleanup_mask, pixels_per_m, at)

    def depth_and_colour():
        out[4] = depth_fraction = np.take(_window_mean(has_depth, small), at)
        local_depth = np.take(cv2.blur(relative_depth, (small, small)), at) / np.maximum(depth_fraction, 1e-3)
        out[8] = np.where(np.take(has_depth, at), np.take(relative_depth, at) - local_depth, 0)
        out[5] = _edge_distance(candidate, pixels_per_m, at)
        grey = cv2.transform(rgb_float, np.full((1, 3), 1.0 / 3.0, np.float32))
        # the magnitude at the pixels only (cv2.magnitude rounds differently with the arrays' alignment)
        along_x, along_y = (np.take(cv2.Sobel(grey, cv2.CV_32F, dx, 1 - dx, ksize=3), at) for dx in (1, 0))
        out[9] = np.sqrt(along_x * along_x + along_y * along_y)

    return [mask_windows, depth_and_colour]


TRUNK_SEARCH_HALF_WIDTH_M = 0.1
TRUNK_BOTTOM_SLICE_M = 0.02
TRUNK_FOOT_MARGIN_M = 0.01


def refine_candidates(
    ground_mask: np.ndarray,
    before_ground: np.ndarray | None,
    cleanup_mask: np.ndarray,
    *,
    target_column_px: int,
    pixels_per_m: float,
    trunk_foot_m: float,
) -> np.ndarray:
    """The pixels the refiner decides: the ground stage's mask and the target trunk's foot.

    The foot is the box from the lowest clean-up pixel within ``TRUNK_SEARCH_HALF_WIDTH_M`` of
    the target trunk column down ``trunk_foot_m``, as wide as the trunk's lowest
    ``TRUNK_BOTTOM_SLICE_M`` plus ``TRUNK_FOOT_MARGIN_M`` each side, where the sky stage's mask
    (``before_ground``) has pixels.

    Parameters
    ----------
    ground_mask, before_ground, cleanup_mask : ndarray of bool, shape (H, W)
        Masks after the ground stage, before it (the sky stage's) and after the clean-up;
        ``before_ground`` None gives the ground stage's mask alone.
    target_column_px : int
    pixels_per_m : float
        Image scale at the tree's distance.
    trunk_foot_m : float

    Returns
    -------
    ndarray of bool, shape (H, W)
    """
    candidates = np.array(ground_mask, dtype=bool)
    if before_ground is None or trunk_foot_m <= 0:
        return candidates
    half = int(round(TRUNK_SEARCH_HALF_WIDTH_M * pixels_per_m))
    first = max(0, target_column_px - half)
    band = cleanup_mask[:, first : target_column_px + half + 1]
    rows = np.nonzero(band.any(axis=1))[0]
    if rows.size == 0:
        return candidates
    lowest = int(rows[-1])
    bottom = band[max(0, lowest - int(round(TRUNK_BOTTOM_SLICE_M * pixels_per_m))) : lowest + 1]
    cols = np.nonzero(bottom.any(axis=0))[0] + first
    margin = int(round(TRUNK_FOOT_MARGIN_M * pixels_per_m))
    left, right = max(0, cols[0] - margin), cols[-1] + margin + 1
    below = slice(lowest + 1, lowest + 1 + int(round(trunk_foot_m * pixels_per_m)))
    candidates[below, left:right] |= np.asarray(before_ground, dtype=bool)[below, left:right]
    return candidates


def _ownership_inputs(ownership: dict | None, shape: tuple[int, int]) -> np.ndarray:
    """The ownership margin and target path grids on the block grid, shape (2, h, w)."""
    import cv2

    if ownership is None:
        return np.stack([np.zeros(shape, np.float32), np.full(shape, 2.0, np.float32)])
    grids = [ownership["target_margin"], ownership["target_path"]]
    # Both stages grid the frame the same way by default; other working resolutions are resampled.
    if grids[0].shape != shape:
        grids = [cv2.resize(grid, (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST) for grid in grids]
    return np.stack(grids).astype(np.float32)


def _frame_arrays(
    rgb: np.ndarray, depth_m: np.ndarray, candidate: np.ndarray, tree_depth_m: float, *, threads: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Colour in [0, 1] (float32), where the candidates have depth, and their depth relative to the tree's."""

    def depths():
        has_depth = candidate & np.isfinite(depth_m)
        relative = np.zeros(candidate.shape, np.float32)
        relative[has_depth] = np.clip((depth_m[has_depth] - tree_depth_m) / DEPTH_RANGE_M, -4, 4)
        return has_depth, relative

    colour, (has_depth, relative) = run_concurrently(
        [lambda: np.divide(rgb, np.float32(255.0), dtype=np.float32), depths], threads=threads
    )
    return colour, has_depth, relative


def _pixel_inputs(
    colour: np.ndarray,
    has_depth: np.ndarray,
    relative: np.ndarray,
    candidate: np.ndarray,
    neighbour_mask: np.ndarray,
    cleanup_mask: np.ndarray,
    *,
    pixels_per_m: float,
    sensor_scale: float,
    context: bool,
    threads: int,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The candidate pixels' inputs (12 or 22, P) and their (rows, columns)."""
    import cv2

    flat = np.flatnonzero(candidate)
    pixel_inputs = np.empty((PIXEL_CHANNELS + (CONTEXT_CHANNELS if context else 0), flat.size), np.float32)

    def own_inputs():
        window = max(3, 2 * int(round(2.5 * sensor_scale)) + 1)
        local_mean = cv2.blur(colour, (window, window))
        pixel_inputs[[0, 11]] = 1.0
        for channel, image in enumerate((neighbour_mask, cleanup_mask, has_depth, relative), start=1):
            pixel_inputs[channel] = np.take(image, flat)
        pixel_inputs[5:8] = np.take(colour.reshape(-1, 3), flat, axis=0).T
        pixel_inputs[8:11] = (pixel_inputs[5:8] - np.take(local_mean.reshape(-1, 3), flat, axis=0).T) * 4.0
        return np.divmod(flat, candidate.shape[1])

    context_tasks = (
        _context_tasks(
            colour,
            candidate,
            cleanup_mask,
            has_depth,
            relative,
            pixels_per_m=pixels_per_m,
            sensor_scale=sensor_scale,
            at=flat,
            out=pixel_inputs[PIXEL_CHANNELS:],
        )
        if context
        else []
    )
    pixels = run_concurrently([own_inputs, *context_tasks], threads=threads)[0]
    return pixel_inputs, pixels


def _block_inputs(
    colour: np.ndarray,
    has_depth: np.ndarray,
    relative: np.ndarray,
    candidate: np.ndarray,
    neighbour_mask: np.ndarray,
    cleanup_mask: np.ndarray,
    *,
    block: int,
    pixels_per_m: float,
    target_column_px: int,
    trunk_columns_px: list[int],
    lowest_row_px: int,
    ownership: dict | None,
) -> np.ndarray:
    """The block grid's inputs, shape (13, h, w), float32."""
    masks = [candidate, neighbour_mask, cleanup_mask, has_depth]
    pooled = np.concatenate(
        [
            np.stack([_block_mean(image.astype(np.float32), block) for image in masks]),
            _block_mean(relative, block)[None],
            _block_mean(colour, block).transpose(2, 0, 1),
        ]
    )
    cell_has_depth = pooled[3]
    pooled[4] = np.where(cell_has_depth > 0, pooled[4] / np.maximum(cell_has_depth, 1e-6), 0)
    rows, cols = pooled.shape[1:]
    centre_cols = (np.arange(cols) + 0.5) * block
    centre_rows = (np.arange(rows) + 0.5) * block
    offset = (centre_cols - target_column_px) / pixels_per_m
    height_m = (lowest_row_px - centre_rows) / pixels_per_m
    others = [c for c in trunk_columns_px if c != target_column_px]
    other_distance = (
        np.min(np.abs(centre_cols[:, None] - np.asarray(others)[None]), axis=1) / pixels_per_m
        if others
        else np.full(cols, MAX_TRUNK_DISTANCE_M)
    )
    geometry = np.stack(
        [
            np.broadcast_to(offset[None], (rows, cols)),
            np.broadcast_to(height_m[:, None], (rows, cols)),
            np.broadcast_to(np.minimum(other_distance, MAX_TRUNK_DISTANCE_M)[None], (rows, cols)),
        ]
    )
    block_inputs = np.concatenate([pooled, geometry.astype(np.float32), _ownership_inputs(ownership, (rows, cols))])
    return np.ascontiguousarray(block_inputs, dtype=np.float32)


def _input_tasks(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    candidate: np.ndarray,
    neighbour_mask: np.ndarray,
    cleanup_mask: np.ndarray,
    *,
    pixels_per_m: float,
    tree_depth_m: float,
    target_column_px: int,
    trunk_columns_px: list[int],
    lowest_row_px: int,
    sensor_scale: float,
    working_px_per_m: float,
    context: bool,
    ownership: dict | None,
    threads: int,
):
    """The working block and two tasks that make :func:`refine_inputs`' block and pixel inputs."""
    arrays = _frame_arrays(rgb, depth_m, candidate, tree_depth_m, threads=threads)
    masks = (candidate, neighbour_mask, cleanup_mask)
    block = max(1, int(round(pixels_per_m / working_px_per_m)))

    def block_inputs():
        return _block_inputs(
            *arrays,
            *masks,
            block=block,
            pixels_per_m=pixels_per_m,
            target_column_px=target_column_px,
            trunk_columns_px=trunk_columns_px,
            lowest_row_px=lowest_row_px,
            ownership=ownership,
        )

    def pixel_inputs():
        return _pixel_inputs(
            *arrays, *masks, pixels_per_m=pixels_per_m, sensor_scale=sensor_scale, context=context, threads=threads
        )

    return block, block_inputs, pixel_inputs


def refine_inputs(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    candidate: np.ndarray,
    neighbour_mask: np.ndarray,
    cleanup_mask: np.ndarray,
    *,
    pixels_per_m: float,
    tree_depth_m: float,
    target_column_px: int,
    trunk_columns_px: list[int],
    lowest_row_px: int,
    sensor_scale: float = 1.0,
    working_px_per_m: float = 100.0,
    context: bool = False,
    ownership: dict | None = None,
    threads: int = 1,
) -> tuple[np.ndarray, np.ndarray, int, tuple]:
    """The net's inputs for one frame.

    Parameters
    ----------
    rgb : ndarray, shape (H, W, 3), uint8
    depth_m : ndarray, shape (H, W), float, NaN where invalid
    candidate, neighbour_mask, cleanup_mask : ndarray of bool, shape (H, W)
        Masks after the ground, neighbour and clean-up stages.
    pixels_per_m : float
        Image scale at the tree's distance.
    tree_depth_m : float
    target_column_px, trunk_columns_px, lowest_row_px : trunk columns and base row (neighbour stage)
    sensor_scale : float
        Frame size relative to the 1920x1200 sensor (sizes the local colour window).
    working_px_per_m : float
    context : bool
        Add the 10 local-context values of :func:`pixel_context` to the pixel inputs.
    ownership : dict, optional
        The neighbour stage's ``products`` (:func:`~datr_tools.mask.neighbours.ownership_grids`,
        on its working grid). None (the stage was off) reads as "no cluster": margin 0, path 2.
    threads : int
        CPU threads (:func:`~datr_tools.mask.concurrency.run_concurrently`; the same inputs for any).

    Returns
    -------
    block_inputs : ndarray, shape (13, h, w), float32
    pixel_inputs : ndarray, shape (12, P) or (22, P) with ``context``, float32
        Inputs of the P candidate pixels.
    block : int
        Pixels per cell side.
    pixels : (rows, columns)
        The candidate pixels, each an int array of shape (P,).
    """
    block, block_task, pixel_task = _input_tasks(
        rgb,
        depth_m,
        candidate,
        neighbour_mask,
        cleanup_mask,
        pixels_per_m=pixels_per_m,
        tree_depth_m=tree_depth_m,
        target_column_px=target_column_px,
        trunk_columns_px=trunk_columns_px,
        lowest_row_px=lowest_row_px,
        sensor_scale=sensor_scale,
        working_px_per_m=working_px_per_m,
        context=context,
        ownership=ownership,
        threads=threads,
    )
    block_inputs, (pixel_inputs, pixels) = run_concurrently([block_task, pixel_task], threads=threads)
    return block_inputs, pixel_inputs, block, pixels


def build_refine_net(
    block_features: int = 8,
    width: int = 16,
    context: bool = False,
    head_width: int = 16,
    head_layers: int = 1,
    poolings: int = 2,
):
    """The refiner: a U-Net on the block grid and a per-pixel head (torch.nn.Module).

    ``poolings`` (2 or 3): levels of the U-Net below the block grid; a third pooling widens the
    cells' context towards whole branches (about 1 m). The shipped net has 2.
    ``context``: the head also sees the local-context inputs (:func:`pixel_context`); the head
    has ``head_layers`` hidden layers of ``head_width`` (1x1 convolutions: per pixel).
    """
    if poolings not in (2, 3):
        raise DatrInputError(f"the refiner's U-Net has 2 or 3 poolings, got {poolings}")
    import torch
    from torch import nn

    def conv(cin, cout, dilation=1):
        return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=dilation, dilation=dilation), nn.ReLU(inplace=True))

    class RefineNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.block_features = block_features
            self.enc1 = nn.Sequential(conv(BLOCK_CHANNELS, width), conv(width, width))
            self.enc2 = nn.Sequential(conv(width, 2 * width), conv(2 * width, 2 * width))
            self.poolings = poolings
            if poolings == 3:
                self.enc3 = nn.Sequential(conv(2 * width, 2 * width), conv(2 * width, 2 * width))
                self.enc4 = nn.Sequential(
                    conv(2 * width, 2 * width), conv(2 * width, 2 * width, 2), conv(2 * width, 2 * width, 4)
                )
                self.dec3 = conv(4 * width, 2 * width)
            else:
                self.enc3 = nn.Sequential(
                    conv(2 * width, 2 * width), conv(2 * width, 2 * width, 2), conv(2 * width, 2 * width, 4)
                )
            self.dec2 = conv(4 * width, 2 * width)
            self.dec1 = nn.Sequential(conv(3 * width, width), nn.Conv2d(width, block_features, 1))
            self.context = context
            inputs = block_features + PIXEL_CHANNELS + (CONTEXT_CHANNELS if context else 0)
            layers = []
            for _ in range(head_layers):
                layers += [nn.Conv2d(inputs, head_width, 1), nn.ReLU(inplace=True)]
                inputs = head_width
            self.head = nn.Sequential(*layers, nn.Conv2d(inputs, 1, 1))
            # The net learns corrections to the clean-up mask: it starts from that mask's decision.
            self.cleanup_gain = nn.Parameter(torch.tensor(2.0))

        def cells(self, block_inputs):
            """Cell features, shape (N, block_features, h, w), from block inputs (N, 13, h, w)."""
            f = nn.functional
            h, w = block_inputs.shape[-2:]
            multiple = 2**self.poolings
            padded_h, padded_w = -(-h // multiple) * multiple, -(-w // multiple) * multiple
            x = f.pad(block_inputs, (0, padded_w - w, 0, padded_h - h))
            e1 = self.enc1(x)
            e2 = self.enc2(f.max_pool2d(e1, 2))
            e3 = self.enc3(f.max_pool2d(e2, 2))
            if self.poolings == 3:
                e4 = self.enc4(f.max_pool2d(e3, 2))
                e3 = self.dec3(torch.cat([f.interpolate(e4, scale_factor=2.0, mode="nearest"), e3], 1))
            d2 = self.dec2(torch.cat([f.interpolate(e3, scale_factor=2.0, mode="nearest"), e2], 1))
            d1 = self.dec1(torch.cat([f.interpolate(d2, scale_factor=2.0, mode="nearest"), e1], 1))
            return d1[..., :h, :w]

        def pixel_logits(self, cell_features, pixel_inputs):
            """Logits (P,) of pixels: ``cell_features`` (F, P) gathered at them, ``pixel_inputs`` (12 or 22, P).

            The head's 1x1 convolutions run as matrix products on chunks of ``HEAD_CHUNK_PX``
            pixels, the first split between cell and pixel inputs (no concatenated copy): the
            same numbers as the convolutions on the whole frame, five times faster on one CPU
            thread because each chunk's hidden layers stay in cache.
            """
            # every head convolution has a bias (build_refine_net); the annotation allows None
            layers = [
                (layer.weight[:, :, 0, 0], cast("torch.Tensor", layer.bias)[:, None])
                for layer in self.head
                if isinstance(layer, nn.Conv2d)
            ]
            (first_weight, first_bias), hidden = layers[0], layers[1:]
            cell_weight, pixel_weight = first_weight[:, : self.block_features], first_weight[:, self.block_features :]
            chunks = []
            for start in range(0, pixel_inputs.shape[1], HEAD_CHUNK_PX):
                part = slice(start, start + HEAD_CHUNK_PX)
                x = torch.addmm(first_bias, pixel_weight, pixel_inputs[:, part]).addmm_(
                    cell_weight, cell_features[:, part]
                )
                for weight, bias in hidden:
                    x = torch.addmm(bias, weight, x.relu_())
                chunks.append(x[0])
            correction = torch.cat(chunks)
            return correction + self.cleanup_gain * (2 * pixel_inputs[CLEANUP_CHANNEL] - 1)

    return RefineNet()


def default_weights_path():
    from datr_tools.data import packaged_path

    return packaged_path("mask_refiner", "refine_net.pt")


_NETS: dict = {}


def load_refine_net(path=None):
    """The refiner with its weights (cached per file); ``path`` None = the bundled weights."""
    import json
    from pathlib import Path

    import torch

    path = Path(path) if path else default_weights_path()
    key = (str(path.resolve()) if path.exists() else str(path), path.stat().st_mtime if path.exists() else 0)
    if key in _NETS:
        return _NETS[key]
    if not path.exists():
        raise DatrInputError("refinement weights not found", path)
    config_path = path.with_suffix(".json")
    architecture = json.loads(config_path.read_text()).get("architecture", {}) if config_path.exists() else {}
    net = build_refine_net(**architecture)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
        net.load_state_dict(state)
    except Exception as error:  # any unreadable or mismatched file is a bad input
        raise DatrInputError(f"cannot load the refinement weights ({type(error).__name__}: {error})", path) from None
    net.eval()
    _NETS[key] = net
    return net


@contextmanager
def _torch_threads(threads: int | None):
    """torch's CPU threads for the calling thread (torch counts them per thread) while inside."""
    import torch

    previous = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def cell_features(net, block_inputs: np.ndarray, *, torch_threads: int | None = None):
    """The U-Net's cell features (torch.Tensor, shape (F, h, w)) from block inputs (13, h, w).

    ``torch_threads``: torch CPU threads while the net runs (the current setting when None).
    """
    import torch

    with _torch_threads(torch_threads), torch.inference_mode():
        # channels-last: a third faster convolutions on the CPU, the same numbers
        return net.cells(torch.from_numpy(block_inputs)[None].contiguous(memory_format=torch.channels_last))[0]


def pixel_probability(
    net, cells, pixel_inputs: np.ndarray, block: int, pixels, *, torch_threads: int | None = None, threads: int = 1
) -> np.ndarray:
    """Target probability (P,) of the pixels ``pixels`` = (rows, columns) from the cell features
    (:func:`cell_features`) and their inputs (12 or 22, P); ``threads`` parts of the pixels run
    side by side, each with ``torch_threads`` torch threads."""
    import torch

    rows, cols = pixels
    cell_index = (rows // block) * cells.shape[-1] + cols // block
    flat_cells = cells.reshape(cells.shape[0], -1)

    def probability(part: slice) -> np.ndarray:
        with _torch_threads(torch_threads), torch.inference_mode():
            gathered = torch.index_select(flat_cells, 1, torch.from_numpy(cell_index[part]))
            return torch.sigmoid(net.pixel_logits(gathered, torch.from_numpy(pixel_inputs[:, part]))).numpy()

    bounds = np.linspace(0, len(rows), max(1, threads) + 1).astype(int)
    parts = [slice(start, end) for start, end in pairwise(bounds)]
    return np.concatenate(run_concurrently([partial(probability, part) for part in parts], threads=threads))


def refine_probability(
    net, block_inputs: np.ndarray, pixel_inputs: np.ndarray, block: int, pixels, *, torch_threads: int | None = None
) -> np.ndarray:
    """Target probability of the pixels ``pixels`` = (rows, columns), with their inputs (12 or 22, P).

    ``torch_threads``: torch CPU threads while the net runs (the current setting when None).
    """
    return pixel_probability(
        net,
        cell_features(net, block_inputs, torch_threads=torch_threads),
        pixel_inputs,
        block,
        pixels,
        torch_threads=torch_threads,
    )


def refine_mask(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    candidate: np.ndarray,
    neighbour_mask: np.ndarray,
    cleanup_mask: np.ndarray,
    *,
    pixels_per_m: float,
    tree_depth_m: float,
    target_column_px: int,
    trunk_columns_px: list[int],
    lowest_row_px: int,
    sensor_scale: float = 1.0,
    ownership: dict | None = None,
    before_ground: np.ndarray | None = None,
    config: RefineConfig = RefineConfig(),
    threads: int = 1,
    debug: bool = False,
) -> StageResult:
    """Re-decide the candidate pixels with the learned refiner (see the module notes).

    Parameters are those of :func:`refine_inputs` (``candidate`` = the ground stage's mask),
    plus ``before_ground`` (the sky stage's mask, for the trunk's foot: :func:`refine_candidates`),
    ``config`` and ``threads`` (CPU threads for independent work; the same mask for any number);
    ``debug`` keeps the probability image (0 outside the candidates).

    Returns
    -------
    StageResult
        ``info``: the weights file, the working block, pixels added to and removed from the
        clean-up mask.
    """
    cleanup_mask = np.asarray(cleanup_mask, dtype=bool)
    if not config.enabled or not candidate.any():
        return StageResult("refine", cleanup_mask, {"enabled": config.enabled})
    net = load_refine_net(config.weights or None)
    candidate = refine_candidates(
        candidate,
        before_ground,
        cleanup_mask,
        target_column_px=target_column_px,
        pixels_per_m=pixels_per_m,
        trunk_foot_m=config.trunk_foot_m,
    )
    block, block_task, pixel_task = _input_tasks(
        rgb,
        depth_m,
        candidate,
        neighbour_mask,
        cleanup_mask,
        pixels_per_m=pixels_per_m,
        tree_depth_m=tree_depth_m,
        target_column_px=target_column_px,
        trunk_columns_px=trunk_columns_px,
        lowest_row_px=lowest_row_px,
        sensor_scale=sensor_scale,
        working_px_per_m=config.working_px_per_m,
        context=net.context,
        ownership=ownership,
        threads=threads,
    )
    # The U-Net runs on its block inputs while the pixels' inputs are computed.
    cell_grid, (pixel_inputs, pixels) = run_concurrently(
        [lambda: cell_features(net, block_task(), torch_threads=config.torch_threads), pixel_task], threads=threads
    )
    probability = pixel_probability(
        net, cell_grid, pixel_inputs, block, pixels, torch_threads=config.torch_threads, threads=threads
    )
    decided = np.zeros(candidate.shape, dtype=bool)
    decided[pixels] = probability >= config.threshold
    refined = decided
    if config.max_gap_m > 0:
        refined, _ = attached_components(
            decided,
            (lowest_row_px, target_column_px),
            config.max_gap_m * pixels_per_m,
            config.max_growth_rounds,
            seed_box_px=max(3, int(round(config.trunk_box_m * pixels_per_m))),
            threads=threads,
        )
    info = {
        "enabled": True,
        "weights": config.weights or "datr_tools/data/mask_refiner/refine_net.pt",
        "working_block_px": block,
        "added_px": int((refined & ~cleanup_mask).sum()),
        "removed_px": int((cleanup_mask & ~refined).sum()),
        "detached_px": int((decided & ~refined).sum()),
    }
    debug_images = None
    if debug:
        image = np.zeros(candidate.shape, dtype=np.float32)
        image[pixels] = probability
        debug_images = {"probability": image, "detached": decided & ~refined}
    return StageResult("refine", refined, info, debug_images)


def refine_stage(frame, mask: np.ndarray, config: RefineConfig) -> StageResult:
    """The masking stage (:class:`~datr_tools.mask.context.MaskStage` contract): :func:`refine_mask`
    of the ground stage's pixels, from the sky, ground, neighbour and clean-up masks."""
    choice = frame.require("target", "refine")
    return refine_mask(
        frame.rgb,
        frame.depth_m,
        frame.mask_after("ground"),
        frame.mask_after("neighbours"),
        mask,
        pixels_per_m=frame.pixels_per_m,
        tree_depth_m=frame.tree_depth_m,
        target_column_px=choice.target.column_px,
        trunk_columns_px=[candidate.column_px for candidate in choice.candidates],
        lowest_row_px=choice.target.foot_row_px,
        sensor_scale=frame.sensor_scale,
        ownership=frame.measured.get("ownership"),
        before_ground=frame.mask_after("sky"),
        config=config,
        debug=frame.debug,
    )
