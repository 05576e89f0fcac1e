"""Scoring tree masks against ground-truth labels, stage by stage (the masking ablation).

Metrics (per frame, on the full image):

- IoU = |P ∩ T| / |P ∪ T|, precision = |P ∩ T| / |P|, recall = |P ∩ T| / |T|, with P the
  predicted mask and T the target tree's ground-truth pixels (``datr synth`` labels == 1);
- thin-branch recall: recall on the tree pixels whose local width is at most 3 px. The local
  width of a tree pixel is the largest value, within its 3x3 neighbourhood, of the Euclidean
  distance transform of the ground-truth mask upsampled 2x (nearest) — i.e. twice the
  distance to the background, measured on a half-pixel grid so that even widths count right.
  For a straight strip it equals the strip's rasterised width (1, 2, 3... px), at any angle.

Two ablations: *cumulative* (the mask after each stage of one run: stages added in turn) and
*leave-one-out* (the full pipeline with one stage disabled).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.io.frames import Capture
from datr_tools.mask.pipeline import MaskConfig, mask_capture, stage_names

THIN_BRANCH_MAX_WIDTH_PX = 3.0
TREE_LABEL = 1


@dataclass(frozen=True)
class MaskScore:
    """Scores of one mask against ground truth (fractions in [0, 1]; NaN where undefined)."""

    iou: float
    precision: float
    recall: float
    thin_recall: float
    predicted_px: int
    truth_px: int
    thin_px: int


def local_width_px(mask: np.ndarray) -> np.ndarray:
    """Local width (pixels) of every mask pixel (see the module notes); 0 outside the mask."""
    from scipy import ndimage

    mask = np.asarray(mask, dtype=bool)
    upsampled = np.repeat(np.repeat(mask, 2, axis=0), 2, axis=1)
    distance = ndimage.distance_transform_edt(upsampled)
    height, width = mask.shape
    per_pixel = distance.reshape(height, 2, width, 2).max(axis=(1, 3))
    return np.where(mask, ndimage.maximum_filter(per_pixel, size=3), 0.0)


def thin_structure_mask(truth: np.ndarray, *, max_width_px: float = THIN_BRANCH_MAX_WIDTH_PX) -> np.ndarray:
    """Ground-truth tree pixels of structures at most ``max_width_px`` wide.

    Examples
    --------
    >>> import numpy as np
    >>> truth = np.zeros((30, 30), bool)
    >>> truth[:, 5:15] = True  # a trunk 10 px wide
    >>> truth[10, 15:28] = True  # a twig 1 px wide
    >>> thin = thin_structure_mask(truth)
    >>> bool(thin[10, 20]), bool(thin[10, 10])
    (True, False)
    """
    truth = np.asarray(truth, dtype=bool)
    return truth & (local_width_px(truth) <= max_width_px)


def score_mask(predicted: np.ndarray, truth: np.ndarray, *, thin: np.ndarray | None = None) -> MaskScore:
    """IoU, precision, recall and thin-branch recall of a mask.

    Parameters
    ----------
    predicted, truth : ndarray of bool, shape (H, W)
    thin : ndarray of bool, shape (H, W), optional
        Thin-structure pixels of ``truth`` (computed when not given).

    Returns
    -------
    MaskScore
        NaN where a ratio has no denominator (an empty mask, no thin structure).

    Examples
    --------
    >>> import numpy as np
    >>> truth = np.zeros((20, 20), bool)
    >>> truth[2:18, 8:12] = True  # a stem 4 px wide
    >>> predicted = truth.copy()
    >>> predicted[2:18, 12] = True  # one column too many
    >>> score = score_mask(predicted, truth)
    >>> round(score.iou, 3), round(score.precision, 3), score.recall
    (0.8, 0.8, 1.0)
    """
    predicted = np.asarray(predicted, dtype=bool)
    truth = np.asarray(truth, dtype=bool)
    if predicted.shape != truth.shape:
        raise DatrInputError(f"mask shape {predicted.shape} differs from the ground truth's {truth.shape}")
    thin = thin_structure_mask(truth) if thin is None else thin
    overlap = int((predicted & truth).sum())
    union = int((predicted | truth).sum())
    n_pred, n_truth, n_thin = int(predicted.sum()), int(truth.sum()), int(thin.sum())
    nan = float("nan")
    return MaskScore(
        iou=overlap / union if union else nan,
        precision=overlap / n_pred if n_pred else nan,
        recall=overlap / n_truth if n_truth else nan,
        thin_recall=int((predicted & thin).sum()) / n_thin if n_thin else nan,
        predicted_px=n_pred,
        truth_px=n_truth,
        thin_px=n_thin,
    )


def read_tree_labels(path: str | Path) -> np.ndarray:
    """Ground-truth tree mask of a ``datr synth`` label image (labels == 1)."""
    import cv2

    path = Path(path)
    labels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if labels is None:
        raise DatrInputError("cannot read the label image", path)
    if labels.ndim != 2:
        raise DatrInputError(f"label image must be single-channel, got shape {labels.shape}", path)
    return labels == TREE_LABEL


def synth_frames(
    synth_dir: str | Path, *, frames_per_tree: int | None = None
) -> Iterator[tuple[str, Capture, np.ndarray]]:
    """(frame id, capture, ground-truth mask) for each frame of each tree in a ``datr synth`` folder."""
    from datr_tools.io.frames import load_synth_frame
    from datr_tools.io.synth_layout import synth_frame_indices
    from datr_tools.mask.target import with_trajectory_hint

    synth_dir = Path(synth_dir)
    trees = sorted(p for p in synth_dir.iterdir() if (p / "frames").is_dir()) if synth_dir.is_dir() else []
    if not trees:
        raise DatrInputError("no datr synth trees (folders with frames/) found", synth_dir)
    for tree in trees:
        indices = synth_frame_indices(tree)
        view = None
        for index in indices[:frames_per_tree] if frames_per_tree else indices:
            capture = load_synth_frame(tree, index, cloud=False)
            if index == 0:
                view = capture
            elif view is not None:  # the trajectory: the target is expected where the capture view saw it
                capture = with_trajectory_hint(capture, view)
            truth = read_tree_labels(tree / "frames" / f"labels_{index:04d}.png")
            yield f"{tree.name}/{index:04d}", capture, truth


def ablation_records(
    frames: Iterable[tuple[str, Capture, np.ndarray]], config: MaskConfig = MaskConfig(), *, leave_one_out: bool = True
) -> list[dict]:
    """Score every stage of every frame.

    Returns one record per frame and row of the ablation: ``ablation="cumulative"`` rows
    (``stage`` = the last stage applied, ``input`` = nothing applied) and, with
    ``leave_one_out``, ``ablation="without"`` rows (``stage`` = the stage disabled).
    """
    from datr_tools.mask.sky import make_sky_estimator

    estimator = make_sky_estimator(config.sky) if config.sky.enabled else None
    records = []
    for frame_id, capture, truth in frames:
        thin = thin_structure_mask(truth)
        masked = mask_capture(capture, config, sky_estimator=estimator, require_tree=False)
        for stage, mask in masked.stage_masks.items():
            records.append(
                {
                    "frame": frame_id,
                    "ablation": "cumulative",
                    "stage": stage,
                    **dataclasses.asdict(score_mask(mask, truth, thin=thin)),
                }
            )
        if leave_one_out:
            for stage in stage_names(config.method):
                if stage == "target":  # it removes nothing
                    continue
                reduced = config.with_values({stage: {"enabled": False}})
                mask = mask_capture(capture, reduced, sky_estimator=estimator, require_tree=False).mask
                records.append(
                    {
                        "frame": frame_id,
                        "ablation": "without",
                        "stage": stage,
                        **dataclasses.asdict(score_mask(mask, truth, thin=thin)),
                    }
                )
    return records


def ablation_table(records: list[dict], stages: tuple[str, ...]):
    """Mean scores per ablation row, with each stage's contribution (change of mean IoU).

    Returns a pandas DataFrame with columns ``ablation, stage, frames, iou, precision, recall,
    thin_recall, delta_iou``: for cumulative rows ``delta_iou`` is the gain over the previous
    stage; for leave-one-out rows it is the loss against the full pipeline (full minus without).
    """
    import pandas as pd

    frame = pd.DataFrame.from_records(records)
    metrics = ["iou", "precision", "recall", "thin_recall"]
    order = {name: i for i, name in enumerate(("input", *stages))}
    table = (
        frame.groupby(["ablation", "stage"], sort=False)[metrics]
        .mean()
        .join(frame.groupby(["ablation", "stage"], sort=False).size().rename("frames"))
        .reset_index()
    )
    table["order"] = table["stage"].map(order)
    table = (
        table.sort_values(["ablation", "order"], ascending=[True, True]).drop(columns="order").reset_index(drop=True)
    )
    cumulative = table["ablation"] == "cumulative"
    table.loc[cumulative, "delta_iou"] = table.loc[cumulative, "iou"].diff()
    full_iou = table.loc[cumulative & (table["stage"] == stages[-1]), "iou"]
    if len(full_iou):
        table.loc[~cumulative, "delta_iou"] = float(full_iou.iloc[0]) - table.loc[~cumulative, "iou"]
    return table[["ablation", "stage", "frames", *metrics, "delta_iou"]]


def generate_synthetic_frames(out_dir: str | Path, *, trees: int, seed: int, frames: int, scale: float) -> Path:
    """Write ``trees`` synthetic trees (training split, the data engine's defaults) into ``out_dir``."""
    from datr_tools.synth.dataset import SynthConfig, synthesize
    from datr_tools.synth.views import CaptureConfig

    out_dir = Path(out_dir)
    synthesize(out_dir, trees, seed, SynthConfig(capture=CaptureConfig(resolution_scale=scale), frames=frames))
    return out_dir


def run_mask_evaluation(
    out_dir: str | Path,
    *,
    trees: int = 20,
    seed: int = 1000,
    frames: int = 1,
    scale: float = 0.5,
    synth_dir: str | Path | None = None,
    config: MaskConfig = MaskConfig(),
    leave_one_out: bool = True,
) -> dict:
    """Generate (or reuse) synthetic frames, score every stage and write the ablation.

    Writes ``mask_eval_frames.csv`` (one row per frame and ablation row), ``mask_ablation.csv``
    and ``mask_ablation.md`` (means), and ``mask_eval.json`` (configuration, data, summary).

    Returns
    -------
    dict
        ``table`` (DataFrame), ``table_markdown``, ``summary`` (means of the full pipeline) and
        ``paths``.
    """
    from datr_tools.io.atomic import atomic_path, write_json_atomic

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if synth_dir is None:
        synth_dir = generate_synthetic_frames(out_dir / "synth", trees=trees, seed=seed, frames=frames, scale=scale)
        data: dict[str, object] = {
            "generated": True,
            "trees": trees,
            "seed": seed,
            "frames_per_tree": frames,
            "scale": scale,
        }
    else:
        data = {"generated": False, "synth_dir": str(synth_dir)}
    records = ablation_records(synth_frames(synth_dir, frames_per_tree=frames), config, leave_one_out=leave_one_out)
    import pandas as pd

    per_frame = pd.DataFrame.from_records(records)
    stages = stage_names(config.method)
    table = ablation_table(records, stages)
    full = table[(table["ablation"] == "cumulative") & (table["stage"] == stages[-1])].iloc[0]
    summary = {key: float(full[key]) for key in ("iou", "precision", "recall", "thin_recall")}
    summary["frames"] = int(full["frames"])
    markdown = _markdown_table(table)
    paths = {
        "frames": out_dir / "mask_eval_frames.csv",
        "table": out_dir / "mask_ablation.csv",
        "markdown": out_dir / "mask_ablation.md",
        "json": out_dir / "mask_eval.json",
    }
    with atomic_path(paths["frames"]) as tmp:
        per_frame.to_csv(tmp, index=False)
    with atomic_path(paths["table"]) as tmp:
        table.to_csv(tmp, index=False)
    with atomic_path(paths["markdown"]) as tmp:
        tmp.write_text(markdown + "\n")
    write_json_atomic(
        paths["json"],
        {
            "data": data,
            "config": config.to_dict(),
            "summary_full_pipeline": summary,
            "thin_branch_max_width_px": THIN_BRANCH_MAX_WIDTH_PX,
            "table": table.to_dict(orient="records"),
        },
    )
    return {"table": table, "table_markdown": markdown, "summary": summary, "paths": paths}


def _markdown_table(table) -> str:
    lines = [
        "| ablation | stage | frames | IoU | precision | recall | thin-branch recall | ΔIoU |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in table.itertuples(index=False):
        if row.ablation == "cumulative":
            label = "no stage (input)" if row.stage == "input" else f"+ {row.stage}"
        else:
            label = f"all but {row.stage}"
        delta = "" if row.delta_iou != row.delta_iou else f"{row.delta_iou:+.3f}"
        lines.append(
            f"| {row.ablation} | {label} | {row.frames} | {row.iou:.3f} | {row.precision:.3f} | "
            f"{row.recall:.3f} | {row.thin_recall:.3f} | {delta} |"
        )
    return "\n".join(lines)


def agreement_where_depth(predicted: np.ndarray, reference: np.ndarray, depth_m: np.ndarray) -> dict:
    """Compare a mask with a reference mask (e.g. DATR's own alpha mask) on the pixels with depth.

    A frame whose only depth is a projected cloud (DATR's release) has depth on part of its
    reference mask only; masks made from depth can be judged there, and the reference pixels
    without any depth show what depth alone cannot see.

    Returns
    -------
    dict
        ``reference_px``, ``reference_with_depth_fraction``, and on pixels with depth:
        ``iou``, ``precision``, ``recall`` of ``predicted`` against ``reference``.

    Examples
    --------
    A reference mask of 20 px whose lower half only has depth, and a mask made from that depth
    one column too wide (the upper half, without depth, is not held against it):

    >>> import numpy as np
    >>> reference = np.zeros((10, 10), bool)
    >>> reference[:, 4:6] = True
    >>> depth_m = np.full((10, 10), np.nan)
    >>> depth_m[5:] = 1.5
    >>> predicted = np.zeros((10, 10), bool)
    >>> predicted[5:, 4:7] = True
    >>> {k: round(v, 3) for k, v in agreement_where_depth(predicted, reference, depth_m).items()}
    {'reference_px': 20, 'reference_with_depth_fraction': 0.5, 'iou': 0.667, 'precision': 0.667, 'recall': 1.0}
    """
    with_depth = np.isfinite(depth_m)
    reference = np.asarray(reference, dtype=bool)
    score = score_mask(np.asarray(predicted, dtype=bool) & with_depth, reference & with_depth)
    return {
        "reference_px": int(reference.sum()),
        "reference_with_depth_fraction": float((reference & with_depth).sum() / max(reference.sum(), 1)),
        "iou": score.iou,
        "precision": score.precision,
        "recall": score.recall,
    }
