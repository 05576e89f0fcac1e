"""Training the learned refinement (:mod:`datr_tools.mask.refine`) on ``datr synth`` frames.

Each frame is masked by the heuristic stages (refinement off); the net sees their masks,
colour, depth and trunk geometry and learns the ground-truth label (``labels == 1``) of every
candidate pixel (the mask after the ground stage) by binary cross-entropy, one window of one frame per step,
frames shuffled and mirrored left-right at random. Deterministic for a given seed and data.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from datr_tools.errors import DatrInputError

# Thresholds scored on the validation frames after training (the stage's threshold is chosen there).
VALIDATION_THRESHOLDS = (0.3, 0.4, 0.5, 0.6, 0.7)
# The refiner trained by default: the block U-Net and a two-layer per-pixel head over the
# local-context inputs (a third pooling scored no better on the validation seeds).
ARCHITECTURE: dict[str, Any] = {
    "block_features": 8,
    "width": 16,
    "context": True,
    "head_width": 24,
    "head_layers": 2,
    "poolings": 2,
}


@dataclasses.dataclass(frozen=True)
class TrainingFrame:
    """One frame's refinement inputs at its candidate pixels, and their labels."""

    frame_id: str
    block_inputs: np.ndarray
    block: int
    rows: np.ndarray
    cols: np.ndarray
    pixel_inputs: np.ndarray
    labels: np.ndarray
    cleanup_at_candidates: np.ndarray
    truth_px: int
    thin: np.ndarray | None = None


def heuristic_stages(capture, config) -> dict:
    """The heuristic stages' outputs the refiner's inputs are made of (arrays and trunk geometry);
    ``candidate`` holds the pixels the refiner decides (:func:`~datr_tools.mask.refine.refine_candidates`)."""
    from datr_tools.io.camera import sensor_scale
    from datr_tools.mask.pipeline import mask_stages
    from datr_tools.mask.refine import refine_candidates

    frame = mask_stages(capture, config.with_values({"refine.enabled": False}))
    by_name = {stage.name: stage for stage in frame.results}
    tree_depth = frame.tree_depth_m
    pixels_per_m = capture.camera.fx / tree_depth
    choice = frame.measured["target"]
    candidate = refine_candidates(
        by_name["ground"].mask,
        by_name["sky"].mask,
        by_name["cleanup"].mask,
        target_column_px=choice.target.column_px,
        pixels_per_m=pixels_per_m,
        trunk_foot_m=config.refine.trunk_foot_m,
    )
    return {
        "rgb": capture.rgb,
        "depth_m": capture.depth_m,
        "candidate": candidate,
        "neighbour_mask": by_name["neighbours"].mask,
        "cleanup_mask": by_name["cleanup"].mask,
        "pixels_per_m": pixels_per_m,
        "tree_depth_m": tree_depth,
        "target_column_px": choice.target.column_px,
        "trunk_columns_px": [c.column_px for c in choice.candidates],
        "lowest_row_px": choice.target.foot_row_px,
        "sensor_scale": sensor_scale(capture.shape),
        "ownership": frame.measured.get("ownership"),
    }


def frame_from_stages(
    frame_id, stages: dict, truth, *, working_px_per_m: float = 100.0, context: bool = True
) -> TrainingFrame:
    """The refiner's inputs and labels at a frame's candidates, from :func:`heuristic_stages`."""
    from datr_tools.evaluate.masks import thin_structure_mask
    from datr_tools.mask.refine import refine_inputs

    block_inputs, pixel_inputs, block, (rows, cols) = refine_inputs(
        **stages, working_px_per_m=working_px_per_m, context=context
    )
    return TrainingFrame(
        frame_id,
        block_inputs,
        block,
        rows,
        cols,
        pixel_inputs,
        truth[rows, cols].astype(np.float32),
        stages["cleanup_mask"][rows, cols],
        int(truth.sum()),
        thin_structure_mask(truth)[rows, cols],
    )


def training_frame(frame_id, capture, truth, config, *, context: bool = True) -> TrainingFrame:
    """Run the heuristic stages on a frame and gather the refiner's inputs at its candidates."""
    return frame_from_stages(
        frame_id,
        heuristic_stages(capture, config),
        truth,
        working_px_per_m=config.refine.working_px_per_m,
        context=context,
    )


def _mirrored(frame: TrainingFrame) -> TrainingFrame:
    block_inputs = frame.block_inputs[:, :, ::-1].copy()
    block_inputs[8] *= -1  # sideways offset from the target trunk
    cells = block_inputs.shape[2]
    cols = (cells - 1 - frame.cols // frame.block) * frame.block
    return dataclasses.replace(frame, block_inputs=block_inputs, cols=cols)


def _crop(frame: TrainingFrame, size: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A random ``size`` x ``size`` window of the block grid centred on a candidate pixel's cell.

    Returns the window's block inputs, the chosen candidates' cell rows and columns in it, and
    the chosen candidates' indices.
    """
    cell_rows, cell_cols = frame.rows // frame.block, frame.cols // frame.block
    rows, cols = frame.block_inputs.shape[1:]
    centre = rng.integers(len(cell_rows))
    top = int(np.clip(cell_rows[centre] - size // 2, 0, max(0, rows - size)))
    left = int(np.clip(cell_cols[centre] - size // 2, 0, max(0, cols - size)))
    chosen = np.nonzero(
        (cell_rows >= top) & (cell_rows < top + size) & (cell_cols >= left) & (cell_cols < left + size)
    )[0]
    return (
        np.ascontiguousarray(frame.block_inputs[:, top : top + size, left : left + size]),
        cell_rows[chosen] - top,
        cell_cols[chosen] - left,
        chosen,
    )


def _iou_at(frames: Sequence[TrainingFrame], probabilities: list[np.ndarray], threshold: float) -> float:
    scores = []
    for frame, p in zip(frames, probabilities, strict=True):
        kept = p >= threshold
        overlap = float((kept & (frame.labels > 0.5)).sum())
        scores.append(overlap / (kept.sum() + frame.truth_px - overlap))
    return float(np.mean(scores))


def predict_frames(net, frames: Sequence[TrainingFrame]) -> list[np.ndarray]:
    """Target probabilities at each frame's candidate pixels."""
    from datr_tools.mask.refine import refine_probability

    return [refine_probability(net, f.block_inputs, f.pixel_inputs, f.block, (f.rows, f.cols)) for f in frames]


def fit_refiner(
    train_frames: list[TrainingFrame],
    validation_frames: Sequence[TrainingFrame] = (),
    *,
    epochs: int = 10,
    crops_per_frame: int = 6,
    crop_cells: int = 96,
    learning_rate: float = 5e-3,
    seed: int = 0,
    architecture: dict | None = None,
    thin_weight: float = 1.0,
    note=print,
    start: float | None = None,
):
    """Fit a fresh refiner to prepared frames; returns (net, architecture, loss per epoch, validation scores).

    Each step sees one window of ``crop_cells`` x ``crop_cells`` cells of one frame (the
    geometry inputs carry where the window lies); an epoch takes ``crops_per_frame`` windows
    of every frame. ``architecture``: :func:`~datr_tools.mask.refine.build_refine_net`'s
    options (:data:`ARCHITECTURE` when None; its ``context`` must match the frames' inputs).
    ``thin_weight``: loss weight of thin-branch pixels (ground truth ≤ 3 px wide) relative to
    the others, which are few and cheap to drop otherwise.
    """
    import torch

    from datr_tools.mask.refine import build_refine_net

    start = time.perf_counter() if start is None else start
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    architecture = dict(ARCHITECTURE if architecture is None else architecture)
    net = build_refine_net(**architecture)
    optimiser = torch.optim.Adam(net.parameters(), lr=learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=epochs * len(train_frames) * crops_per_frame)
    loss_function = torch.nn.BCEWithLogitsLoss(reduction="none")
    losses = []
    for epoch in range(epochs):
        net.train()
        total = 0.0
        for index in rng.permutation(np.repeat(np.arange(len(train_frames)), crops_per_frame)):
            frame = train_frames[index]
            if rng.random() < 0.5:
                frame = _mirrored(frame)
            block_inputs, cell_rows, cell_cols, chosen = _crop(frame, crop_cells, rng)
            cells = net.cells(torch.from_numpy(block_inputs)[None])[0]
            gathered = cells[:, torch.from_numpy(cell_rows), torch.from_numpy(cell_cols)]
            logits = net.pixel_logits(gathered, torch.from_numpy(frame.pixel_inputs[:, chosen]))
            pixel_loss = loss_function(logits, torch.from_numpy(frame.labels[chosen]))
            if thin_weight != 1.0 and frame.thin is not None:
                weights = torch.from_numpy(np.where(frame.thin[chosen], thin_weight, 1.0).astype(np.float32))
                loss = (pixel_loss * weights).sum() / weights.sum()
            else:
                loss = pixel_loss.mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            total += float(loss.detach())
        losses.append(total / (len(train_frames) * crops_per_frame))
        message = f"epoch {epoch + 1}/{epochs}: loss {losses[-1]:.4f}"
        if validation_frames:
            net.eval()
            message += f", validation IoU {_iou_at(validation_frames, predict_frames(net, validation_frames), 0.5):.4f}"
        note(message + f" ({time.perf_counter() - start:.0f} s)")
    net.eval()
    scores: dict[str, Any] = {}
    if validation_frames:
        probabilities = predict_frames(net, validation_frames)
        heuristic = [f.cleanup_at_candidates.astype(np.float32) for f in validation_frames]
        scores = {
            "heuristic_iou": _iou_at(validation_frames, heuristic, 0.5),
            "refined_iou": _iou_at(validation_frames, probabilities, 0.5),
            "refined_iou_by_threshold": {
                f"{t:.1f}": _iou_at(validation_frames, probabilities, t) for t in VALIDATION_THRESHOLDS
            },
        }
        note(
            f"validation mean IoU: heuristic (clean-up) {scores['heuristic_iou']:.4f}, refined {scores['refined_iou']:.4f}"
        )
        note(
            "refined IoU by threshold: "
            + ", ".join(f"{t} {v:.4f}" for t, v in scores["refined_iou_by_threshold"].items())
        )
    return net, architecture, losses, scores


def train_refiner(
    train: Iterable,
    *,
    validation: Iterable = (),
    out_path: str | Path,
    epochs: int = 10,
    crops_per_frame: int = 6,
    crop_cells: int = 96,
    learning_rate: float = 5e-3,
    seed: int = 0,
    thin_weight: float = 1.0,
    config=None,
    command: str = "",
    log=print,
) -> dict:
    """Train the refiner and write its state dict, configuration and log.

    Parameters
    ----------
    train, validation : iterables of (frame id, Capture, ground-truth mask)
        (:func:`datr_tools.evaluate.masks.synth_frames`).
    out_path : path
        ``<name>.pt`` (state dict); ``<name>.json`` (architecture, inputs, data, scores, the
        command) and ``<name>_log.txt`` are written next to it, atomically.
    epochs, crops_per_frame, crop_cells, learning_rate, seed, thin_weight : training settings (:func:`fit_refiner`)
    config : MaskConfig
        The heuristic stages' configuration (defaults when None).

    Returns
    -------
    dict
        The written configuration (``validation`` IoU of the heuristic and refined masks on
        candidates, training loss per epoch).
    """
    from datr_tools.mask.pipeline import MaskConfig

    config = config or MaskConfig()
    out_path = Path(out_path)
    lines: list[str] = []

    def note(text):
        lines.append(text)
        log(text)

    start = time.perf_counter()
    context = ARCHITECTURE["context"]
    # mypy maps *item (of unknown length) onto the keyword-only context as well: a false "multiple values"
    train_frames = [training_frame(*item, config, context=context) for item in train]  # type: ignore[misc]
    validation_frames = [training_frame(*item, config, context=context) for item in validation]  # type: ignore[misc]
    note(
        f"{len(train_frames)} training / {len(validation_frames)} validation frames prepared in {time.perf_counter() - start:.0f} s"
    )
    return fit_and_save_refiner(
        train_frames,
        validation_frames,
        out_path=out_path,
        epochs=epochs,
        crops_per_frame=crops_per_frame,
        crop_cells=crop_cells,
        learning_rate=learning_rate,
        seed=seed,
        thin_weight=thin_weight,
        config=config,
        command=command,
        note=note,
        lines=lines,
        start=start,
    )


def fit_and_save_refiner(
    train_frames: list[TrainingFrame],
    validation_frames: list[TrainingFrame],
    *,
    out_path: str | Path,
    epochs: int,
    crops_per_frame: int,
    crop_cells: int,
    learning_rate: float,
    seed: int,
    thin_weight: float,
    config,
    command: str,
    note,
    lines: list[str],
    start: float,
) -> dict:
    """:func:`fit_refiner` on prepared frames, then write the weights, configuration and log
    (see :func:`train_refiner`; ``lines`` are the log lines so far, ``note`` adds one)."""
    import torch

    from datr_tools.io.atomic import atomic_path, write_json_atomic

    out_path = Path(out_path)
    if not train_frames:
        raise DatrInputError("no training frames", out_path)
    net, architecture, losses, scores = fit_refiner(
        train_frames,
        validation_frames,
        epochs=epochs,
        crops_per_frame=crops_per_frame,
        crop_cells=crop_cells,
        learning_rate=learning_rate,
        seed=seed,
        thin_weight=thin_weight,
        note=note,
        start=start,
    )
    out_path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_path) as tmp:
        torch.save(net.state_dict(), tmp)
    record = {
        "architecture": architecture,
        "parameters": int(sum(p.numel() for p in net.parameters())),
        "working_px_per_m": config.refine.working_px_per_m,
        "training": {
            "epochs": epochs,
            "crops_per_frame": crops_per_frame,
            "crop_cells": crop_cells,
            "learning_rate": learning_rate,
            "seed": seed,
            "optimiser": "Adam, cosine schedule",
            "loss": "binary cross-entropy on candidate pixels (the ground stage's mask and the trunk's foot)",
            "thin_weight": thin_weight,
            "frames": [f.frame_id for f in train_frames],
            "loss_per_epoch": losses,
        },
        "validation": {"frames": [f.frame_id for f in validation_frames], **scores},
        "heuristic_config": {k: v for k, v in config.to_dict().items() if k != "refine"},
        "command": command,
        "torch": torch.__version__,
    }
    write_json_atomic(out_path.with_suffix(".json"), record)
    with atomic_path(out_path.with_name(out_path.stem + "_log.txt")) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return record
