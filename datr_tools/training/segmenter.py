"""Training the learned segmenter (:mod:`datr_tools.mask.segment`) on the data engine's labelled frames.

Each frame of the ``datr synth`` folders is prepared once (:func:`prepare_frame`, cached as
``.npz``): the rule-based stages before the segmenter (distance, sky, ground, target) run as at
inference; the net is told where the target stands by the target stage's candidate on the true
target (the one the stage chose, or, when it chose another, the candidate on the target; when
none stands on it, the true trunk projected at the band's middle height), so that it learns from
the anchors it will be given. The coarse inputs and the fraction of each cell that is the target
(labels == 1) are kept whole; for the pixel head, ``samples_per_frame`` full-resolution pixels
(half within two cells of the target's outline, a third around the target, the rest anywhere
the rule-based stages keep).

Training (:func:`train`): windows of ``crop_cells`` columns (the whole height) around the
anchor, mirrored at random, colours jittered, the anchor moved by a few centimetres; binary cross
entropy of the coarse cells (soft labels) plus that of the sampled pixels of the window; Adam with
a cosine schedule. The log, the configuration and each epoch's validation IoU go beside the weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.config import Config, check_range
from datr_tools.errors import DatrInputError

TARGET_LABEL = 1
# Where the conditioning anchor came from, per frame (the preparation's record).
ANCHOR_CHOSEN, ANCHOR_OTHER_CANDIDATE, ANCHOR_TRUTH = "chosen candidate", "another candidate", "true trunk"
# The true trunk's point the net is told about when no candidate stands on the target (metres above its base).
ANCHOR_HEIGHT_M = 0.28


@dataclass(frozen=True)
class SegmenterTrainingConfig(Config):
    """Options of ``datr mask-train``.

    Attributes
    ----------
    epochs : int
    batch_size : int
    crop_cells : int
        Width of a training window in coarse cells (the whole height is kept).
    learning_rate : float
    samples_per_frame : int
        Full-resolution pixels kept per frame for the pixel head.
    head_samples_per_crop : int
        Pixels of a window the head is trained on per step.
    anchor_jitter_m : (float, float)
        Standard deviation of the anchor's random move, sideways and vertically (metres).
    seed : int
    widths : tuple of int
        Channels of the U-Net's levels.
    head_width : int
    threads : int
        torch CPU threads.
    bfloat16 : bool
        Train under bfloat16 autocast (the weights stay float32): 1.5x faster steps on CPUs with
        bfloat16 instructions (this machine: 12 s against 18 s per step of 6 windows, shared cores).
    init_weights : str
        Start from these weights (a segmenter ``.pt`` of the same architecture) instead of at
        random: training continues (fine-tuning) with this configuration's schedule.
    """

    epochs: int = 12
    batch_size: int = 6
    crop_cells: int = 224
    learning_rate: float = 3e-3
    samples_per_frame: int = 12000
    head_samples_per_crop: int = 3000
    anchor_jitter_m: tuple[float, float] = (0.01, 0.04)
    seed: int = 0
    widths: tuple[int, ...] = (16, 32, 48, 64, 96)
    head_width: int = 32
    threads: int = 2
    bfloat16: bool = True
    init_weights: str = ""

    def __post_init__(self):
        for name in ("epochs", "batch_size", "crop_cells", "samples_per_frame", "head_samples_per_crop", "threads"):
            check_range(self, name, low=1)
        check_range(self, "learning_rate", low=0, low_open=True)


def _label_at(labels: np.ndarray, row: int, col: int) -> int:
    """The most common label in a small window around (row, col)."""
    window = labels[max(0, row - 3) : row + 4, max(0, col - 1) : col + 2].ravel()
    return int(np.bincount(window).argmax())


def conditioning_anchor(frame, labels: np.ndarray):
    """(candidate, source) the net is told about for a prepared frame (see the module notes)."""
    from dataclasses import replace

    from datr_tools.mask.target import candidate_at

    choice = frame.measured["target"]
    on_target = [k for k, c in enumerate(choice.candidates) if _label_at(labels, *c.anchor_px) == TARGET_LABEL]
    if choice.index in on_target:
        return choice.target, ANCHOR_CHOSEN
    if on_target:
        return choice.candidates[on_target[0]], ANCHOR_OTHER_CANDIDATE
    camera = frame.camera
    # datr synth: the target's trunk base stands at the world origin
    uv, depth = camera.project(np.array([[0.0, 0.0, ANCHOR_HEIGHT_M]]), world=True)
    x, y = int(np.clip(round(uv[0, 0]), 0, camera.width - 1)), int(np.clip(round(uv[0, 1]), 0, camera.height - 1))
    return replace(candidate_at(x, y, frame.depth_m, camera), depth_m=float(depth[0])), ANCHOR_TRUTH


def _head_samples(
    truth: np.ndarray, foreground: np.ndarray, block: float, count: int, rng
) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the pixels kept for the pixel head (see the module notes)."""
    import cv2

    ring = np.ones((2 * round(2 * block) + 1,) * 2, np.uint8)
    near = cv2.dilate(truth.astype(np.uint8), ring).astype(bool)
    outline = near & ~cv2.erode(truth.astype(np.uint8), ring).astype(bool)
    around = cv2.dilate(truth.astype(np.uint8), np.ones((round(6 * block) + 1,) * 2, np.uint8)).astype(bool)
    pools = [(outline, count // 2), (around, count // 3), (foreground | around, count - count // 2 - count // 3)]
    chosen = []
    for pool, n in pools:
        index = np.flatnonzero(pool)
        if index.size:
            chosen.append(rng.choice(index, size=min(n, index.size), replace=False))
    flat = np.unique(np.concatenate(chosen)) if chosen else np.zeros(0, np.int64)
    rows, cols = np.unravel_index(flat, truth.shape)
    return rows, cols


def prepare_frame(tree_dir: str | Path, index: int, *, samples_per_frame: int = 12000, seed: int = 0) -> dict:
    """One labelled frame as the segmenter's training example (arrays, see the module notes).

    Returns
    -------
    dict
        ``coarse`` (float16, (9, h, w)), ``coarse_label`` (float16, (h, w): the target's share of
        each cell), ``cells_per_px`` (the grid's scale), ``anchor`` ((row, col), px), ``rows``/``cols``
        (int32, the sampled pixels), ``pixels`` (float16, (P, 9)), ``pixel_label`` (uint8),
        ``anchor_source``.
    """
    import cv2

    from datr_tools.io.frames import load_capture
    from datr_tools.io.synth_layout import synth_frame_paths
    from datr_tools.mask.context import run_stages
    from datr_tools.mask.pipeline import SHARED_STAGES, MaskConfig, frame_context
    from datr_tools.mask.segment import (
        SegmentConfig,
        _cell_mean,
        cells_per_px,
        coarse_inputs,
        colour_context,
        pixel_inputs,
    )

    paths = synth_frame_paths(tree_dir, index)
    labels = cv2.imread(str(Path(tree_dir) / "frames" / f"labels_{index:04d}.png"), cv2.IMREAD_UNCHANGED)
    if labels is None:
        raise DatrInputError("cannot read the label image", Path(tree_dir) / "frames" / f"labels_{index:04d}.png")
    capture = load_capture(paths["rgb"], depth=paths["depth"], camera=paths["camera"])
    config = MaskConfig()
    frame, _ = run_stages(frame_context(capture, config), SHARED_STAGES, config)
    anchor, source = conditioning_anchor(frame, labels)
    truth = labels == TARGET_LABEL
    foreground = frame.mask_after("target")
    scale = cells_per_px(capture.camera.fx / anchor.depth_m, SegmentConfig().working_px_per_m)
    coarse = coarse_inputs(
        capture.rgb,
        capture.depth_m,
        capture.camera,
        frame.measured.get("ground_plane"),
        foreground,
        anchor,
        anchor.depth_m,
        scale,
    )
    coarse_label = _cell_mean(truth, scale, coarse.shape[1:])
    rows, cols = _head_samples(truth, foreground, 1 / scale, samples_per_frame, np.random.default_rng([seed, index]))
    context = colour_context(capture.rgb, capture.camera.fx / anchor.depth_m)
    return {
        "coarse": coarse.astype(np.float16),
        "coarse_label": coarse_label.astype(np.float16),
        "cells_per_px": np.float64(scale),
        "anchor": np.array(anchor.anchor_px, np.int32),
        "rows": rows.astype(np.int32),
        "cols": cols.astype(np.int32),
        "pixels": pixel_inputs(capture.rgb, capture.depth_m, foreground, context, rows, cols, anchor.depth_m).astype(
            np.float16
        ),
        "pixel_label": truth[rows, cols].astype(np.uint8),
        "anchor_source": np.array(source),
    }


def synth_frames(folders: list[str | Path]) -> list[tuple[Path, int]]:
    """(tree folder, frame index) of every frame of ``datr synth`` folders (finished trees only)."""
    from datr_tools.io.synth_layout import synth_frame_indices

    frames = []
    for folder in folders:
        trees = sorted(p for p in Path(folder).iterdir() if p.is_dir() and (p / "manifest.json").exists())
        if not trees:
            raise DatrInputError("no finished datr synth tree in the folder", folder)
        frames += [(tree, index) for tree in trees for index in synth_frame_indices(tree)]
    return frames


def prepare_dataset(
    folders: list[str | Path], cache_dir: str | Path, *, samples_per_frame: int = 12000, seed: int = 0, progress=None
) -> list[Path]:
    """Prepare every frame of ``folders`` into ``cache_dir/<folder>/<tree>_<frame>.npz`` (kept when
    already there: a rerun prepares only new frames). Returns the files, in frame order."""
    from datr_tools.io.atomic import atomic_path

    paths = []
    for tree, index in synth_frames(folders):
        path = Path(cache_dir) / tree.parent.name / f"{tree.name}_{index:04d}.npz"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            example = prepare_frame(tree, index, samples_per_frame=samples_per_frame, seed=seed)
            with atomic_path(path) as tmp, open(tmp, "wb") as handle:
                np.savez(handle, **example)
            if progress is not None:
                progress(path, str(example["anchor_source"]))
        paths.append(path)
    return paths


@dataclass
class _Example:
    """A prepared frame in memory (see :func:`prepare_frame`)."""

    coarse: np.ndarray
    coarse_label: np.ndarray
    scale: float
    anchor: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    pixels: np.ndarray
    pixel_label: np.ndarray


def load_examples(paths: list[Path]) -> list[_Example]:
    """The prepared frames, in memory."""
    examples = []
    for path in paths:
        with np.load(path) as data:
            examples.append(
                _Example(
                    **{name: data[name] for name in _Example.__dataclass_fields__ if name != "scale"},
                    # frames prepared before the grid could be resampled kept whole pixels per cell
                    scale=float(data["cells_per_px"]) if "cells_per_px" in data else 1.0 / int(data["block"]),
                )
            )
    return examples


# Training windows are this many cells high (the whole height of a frame at the default distance
# is 480 cells; taller frames lose their edges to the window, the anchor always inside).
CROP_ROWS = 448


def _window(example: _Example, crop_cols: int, rng) -> tuple[int, int]:
    """(top, left) cell of a random window holding the anchor."""
    height, width = example.coarse.shape[1:]
    anchor_row, anchor_col = (example.anchor * example.scale).astype(int)
    top = int(rng.integers(max(0, anchor_row - CROP_ROWS + 8), max(1, min(anchor_row - 8, height - CROP_ROWS) + 1)))
    left = int(rng.integers(max(0, anchor_col - crop_cols + 8), max(1, min(anchor_col - 8, width - crop_cols) + 1)))
    return max(0, min(top, max(0, height - CROP_ROWS))), max(0, min(left, max(0, width - crop_cols)))


def _crop(array: np.ndarray, top: int, left: int, rows: int, cols: int) -> np.ndarray:
    """``array[..., top:top+rows, left:left+cols]``, edge-padded where the frame is smaller."""
    part = array[..., top : top + rows, left : left + cols]
    pad = [(0, 0)] * (part.ndim - 2) + [(0, rows - part.shape[-2]), (0, cols - part.shape[-1])]
    return np.pad(part, pad, mode="edge") if any(p[1] for p in pad) else part


def training_batch(examples: list[_Example], indices, config: SegmenterTrainingConfig, rng) -> dict:
    """One augmented batch: coarse inputs and labels of windows, and the head's pixels inside them."""
    from datr_tools.mask.segment import OFFSET_SCALE_M

    coarse, labels, head = [], [], []
    for item, index in enumerate(indices):
        example = examples[index]
        top, left = _window(example, config.crop_cells, rng)
        x = _crop(example.coarse.astype(np.float32), top, left, CROP_ROWS, config.crop_cells).copy()
        y = _crop(example.coarse_label.astype(np.float32), top, left, CROP_ROWS, config.crop_cells).copy()
        gain, shift = rng.uniform(0.8, 1.2), rng.uniform(-0.05, 0.05)
        x[:3] = np.clip(x[:3] * gain + shift, 0, 1)
        x[6] += rng.normal(0, config.anchor_jitter_m[0]) / OFFSET_SCALE_M
        x[7] += rng.normal(0, config.anchor_jitter_m[1]) / OFFSET_SCALE_M
        rows, cols = example.rows - top / example.scale, example.cols - left / example.scale
        inside = (
            (rows >= 0) & (rows < CROP_ROWS / example.scale) & (cols >= 0) & (cols < config.crop_cells / example.scale)
        )
        chosen = rng.permutation(np.flatnonzero(inside))[: config.head_samples_per_crop]
        pixels = example.pixels[chosen].astype(np.float32)
        pixels[:, :3] = np.clip(pixels[:, :3] * gain + shift, 0, 1)
        pixels[:, 3:6] *= gain
        rows, cols = rows[chosen], cols[chosen]
        if rng.random() < 0.5:  # mirrored: the sideways offset changes sign
            x, y = x[..., ::-1].copy(), y[..., ::-1].copy()
            x[6] = -x[6]
            cols = config.crop_cells / example.scale - 1 - cols
        coarse.append(x)
        labels.append(y)
        head.append((item, rows, cols, example.scale, pixels, example.pixel_label[chosen].astype(np.float32)))
    return {"coarse": np.stack(coarse), "labels": np.stack(labels), "head": head}


def batch_loss(net, batch: dict):
    """Cross entropy and soft Dice of the coarse cells plus cross entropy of the head's pixels (a torch scalar)."""
    import torch
    from torch.nn import functional

    from datr_tools.mask.segment import sample_cells

    labels = torch.from_numpy(batch["labels"])[:, None]
    logits, features = net.coarse(torch.from_numpy(batch["coarse"]))
    probability = torch.sigmoid(logits)
    overlap = (probability * labels).sum((1, 2, 3))
    dice = 1 - (2 * overlap + 1) / (probability.sum((1, 2, 3)) + labels.sum((1, 2, 3)) + 1)
    loss = functional.binary_cross_entropy_with_logits(logits, labels) + dice.mean()
    head_logits, head_labels = [], []
    for item, rows, cols, scale, pixels, pixel_labels in batch["head"]:
        if len(rows):
            sampled = sample_cells(features[item : item + 1], logits[item : item + 1], rows, cols, scale)
            head_logits.append(net.head(sampled, torch.from_numpy(pixels)))
            head_labels.append(torch.from_numpy(pixel_labels))
    if head_logits:
        loss = loss + functional.binary_cross_entropy_with_logits(torch.cat(head_logits), torch.cat(head_labels))
    return loss


def validation_scores(net, examples: list[_Example]) -> dict:
    """IoU of the coarse cells (probability >= 0.5 against a target share >= 0.5) and of the sampled
    pixels (the head at every sample), over whole frames."""
    import torch

    from datr_tools.mask.segment import sample_cells

    cells = [0, 0]
    pixels = [0, 0]
    net.eval()
    with torch.inference_mode():
        for example in examples:
            logits, features = net.coarse(torch.from_numpy(example.coarse.astype(np.float32))[None])
            predicted, truth = logits[0, 0].numpy() >= 0, example.coarse_label.astype(np.float32) >= 0.5
            cells[0] += int((predicted & truth).sum())
            cells[1] += int((predicted | truth).sum())
            sampled = sample_cells(features, logits, example.rows, example.cols, example.scale)
            head = net.head(sampled, torch.from_numpy(example.pixels.astype(np.float32))).numpy() >= 0
            label = example.pixel_label.astype(bool)
            pixels[0] += int((head & label).sum())
            pixels[1] += int((head | label).sum())
    net.train()
    return {"cell_iou": cells[0] / max(cells[1], 1), "pixel_iou": pixels[0] / max(pixels[1], 1)}


def train(
    examples: list[_Example],
    validation: list[_Example],
    config: SegmenterTrainingConfig = SegmenterTrainingConfig(),
    *,
    progress=None,
):
    """Train a segmenter (see the module notes); returns (net, log: one dict per epoch)."""
    import time

    import torch

    from datr_tools.mask.segment import build_segment_net

    if not examples:
        raise DatrInputError("no training frames")
    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    rng = np.random.default_rng(config.seed)
    net = build_segment_net(config.widths, config.head_width)
    if config.init_weights:
        try:
            net.load_state_dict(torch.load(config.init_weights, map_location="cpu", weights_only=True))
        except (OSError, RuntimeError) as error:
            raise DatrInputError(f"cannot start from these weights ({error})", config.init_weights) from None
    optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate)
    steps_per_epoch = max(1, len(examples) // config.batch_size)
    schedule = torch.optim.lr_scheduler.OneCycleLR(
        optimiser, max_lr=config.learning_rate, total_steps=config.epochs * steps_per_epoch, pct_start=0.1
    )
    log = []
    for epoch in range(config.epochs):
        start, losses = time.perf_counter(), []
        order = rng.permutation(len(examples))
        for step in range(steps_per_epoch):
            batch = training_batch(
                examples, order[step * config.batch_size : (step + 1) * config.batch_size], config, rng
            )
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=config.bfloat16):
                loss = batch_loss(net, batch)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            losses.append(loss.item())
        record = {
            "epoch": epoch + 1,
            "loss": float(np.mean(losses)),
            "seconds": round(time.perf_counter() - start, 1),
            **validation_scores(net, validation),
        }
        log.append(record)
        if progress is not None:
            progress(record)
    return net.eval(), log


def _anchor_sources(paths: list[Path]) -> dict[str, int]:
    """How many prepared frames took their anchor from each source."""
    counts: dict[str, int] = {}
    for path in paths:
        with np.load(path) as data:
            source = str(data["anchor_source"])
        counts[source] = counts.get(source, 0) + 1
    return counts


def train_segmenter(
    synth_dirs: list[str | Path],
    out_path: str | Path,
    *,
    validation_dirs: Sequence[str | Path] = (),
    cache_dir: str | Path,
    config: SegmenterTrainingConfig = SegmenterTrainingConfig(),
    command: str = "",
    progress=print,
) -> Path:
    """Prepare the frames of ``synth_dirs`` (cached in ``cache_dir``), train a segmenter and write
    ``out_path`` (``.pt``: the state dict), ``.json`` (architecture, training configuration, data,
    every epoch's loss and validation IoU, the command) and ``_log.txt``. Returns the weights file."""
    import json
    import time

    import torch

    from datr_tools.io.atomic import atomic_path, write_json_atomic
    from datr_tools.mask.segment import SegmentConfig

    out_path = Path(out_path).with_suffix(".pt")
    lines: list[str] = []

    def say(line: str) -> None:
        lines.append(line)
        if progress is not None:
            progress(line)

    start = time.perf_counter()
    train_paths = prepare_dataset(
        list(synth_dirs), cache_dir, samples_per_frame=config.samples_per_frame, seed=config.seed
    )
    validation_paths = prepare_dataset(list(validation_dirs), cache_dir, seed=config.seed) if validation_dirs else []
    say(
        f"prepared {len(train_paths)} training and {len(validation_paths)} validation frames ({time.perf_counter() - start:.0f} s)"
    )
    net, log = train(
        load_examples(train_paths),
        load_examples(validation_paths),
        config,
        progress=lambda record: say(json.dumps(record)),
    )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_path) as tmp:
        torch.save(net.state_dict(), tmp)
    write_json_atomic(
        out_path.with_suffix(".json"),
        {
            "architecture": {"widths": list(config.widths), "head_width": config.head_width},
            "working_px_per_m": SegmentConfig().working_px_per_m,
            "training": config.to_dict(),
            "data": {
                "train": [str(d) for d in synth_dirs],
                "train_frames": len(train_paths),
                "train_anchor_sources": _anchor_sources(train_paths),
                "validation": [str(d) for d in validation_dirs],
                "validation_frames": len(validation_paths),
            },
            "epochs": log,
            "command": command,
            "seconds": round(time.perf_counter() - start, 1),
        },
    )
    with atomic_path(out_path.with_name(out_path.stem + "_log.txt")) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return out_path
