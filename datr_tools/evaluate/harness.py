"""The evaluation harness behind ``datr evaluate``: every method on the same synthetic trees,
scored like the paper's Tables I-III.

For each tree (a ``datr synth`` folder with ``tree.ply`` and ``traits.json``) and each method,
the whole pipeline (:func:`datr_tools.pipeline.run_tree`) runs on the capture view; the metric
reconstruction is put in the world frame through the capture camera's pose (the same known
transform for every method; no ground-truth geometry is used to place it) and scored against
points sampled on the ground-truth mesh (:func:`datr_tools.evaluate.metrics.geometry_scores`);
its traits are compared with the ground truth's (:func:`ground_truth_traits`). The ``gt`` method is the ground truth itself:
a second, independent sample of the mesh for the geometry (the floor of CD at the point
count), and the ground-truth cloud through the trait extractor for the traits (the paper's
R2S-Val row).

Outputs in the report folder (rows are written as each (tree, method) finishes, and a rerun
skips the pairs already in ``per_tree.csv``):

- ``per_tree.csv``: one row per (tree, method) with every number;
- ``clouds/<method>/<tree_id>.ply``: the scored reconstruction (the ICP-aligned subsample) and
  ``clouds/gt/<tree_id>.ply`` the ground-truth subsample it was scored against (the same for
  every method) — CD recomputed from these two files is the reported one; the ``gt`` row's
  independent resample is ``clouds/gt_resample/<tree_id>.ply``;
- ``recon/<method>/<tree_id>.ply``: the whole reconstruction in the world frame (before ICP);
- ``figures/<method>/<tree_id>.png``: reconstruction over ground truth at 0° and 45° azimuth;
- ``summary.csv`` and ``report.md`` (:mod:`datr_tools.evaluate.report`), ``config.json``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from datr_tools.config import Config
from datr_tools.errors import DatrInputError
from datr_tools.evaluate.crown import (
    CROWN_COLUMNS,
    above_frame_scores,
    capture_camera_of,
    tree_is_cut,
    whole_tree_columns,
)
from datr_tools.evaluate.metrics import MetricConfig, geometry_scores
from datr_tools.evaluate.report import GT_METHOD, method_agreement, summarise, write_csv_atomic, write_report
from datr_tools.io.atomic import write_json_atomic
from datr_tools.io.json_files import read_json_object

GT_RESAMPLE = "gt_resample"
PER_TREE_COLUMNS = (
    "tree_id",
    "method",
    "status",
    "error",
    "warnings",
    "mask_iou",
    "mask_precision",
    "mask_recall",
    "n_points",
    "cd_l2_m",
    "cd_l2_sq_m2",
    "jsd",
    "fscore_1cm",
    "fscore_2cm",
    "gt_uncovered_5cm",
    "trunk_diameter_cm",
    "gt_trunk_diameter_cm",
    "branch_count",
    "gt_branch_count",
    "tree_height_m",
    "gt_tree_height_m",
    *CROWN_COLUMNS,
    "scale_factor",
    "seconds_mask",
    "seconds_recon",
    "seconds_traits",
    "seconds_crown",
    "seconds_total",
)


@dataclass(frozen=True)
class EvaluationConfig(Config):
    """Parameters of the harness.

    Attributes
    ----------
    metrics : MetricConfig
        Point count, seed, ICP, grid (stated in the report).
    gt_surface_points : int
        Points sampled on the ground-truth mesh: the reference the metrics subsample from.
    gt_trait_points : int
        Points of the ground-truth cloud given to the trait extractor for the ``gt`` row.
    figures : bool
        Draw the per-tree overlay figures.
    """

    metrics: MetricConfig = field(default_factory=MetricConfig)
    gt_surface_points: int = 100_000
    gt_trait_points: int = 50_000
    figures: bool = True


@dataclass(frozen=True)
class GroundTruth:
    """A synthetic tree's ground truth: surface samples (world = tree frame, metres) and traits."""

    tree_id: str
    surface_m: np.ndarray
    traits: dict
    mesh_path: Path
    camera: object = None  # the capture view's Camera (world pose): what lies above the frame


def load_ground_truth(tree_dir: str | Path, *, points: int, seed: int) -> GroundTruth:
    """Sample ``tree.ply`` (metres, world frame: the ``datr synth`` layout) and read ``traits.json``."""
    from datr_tools.io.clouds import read_cloud

    tree_dir = Path(tree_dir)
    mesh_path = tree_dir / "tree.ply"
    traits_path = tree_dir / "traits.json"
    if not mesh_path.exists() or not traits_path.exists():
        raise DatrInputError("not a datr synth tree folder with ground truth (tree.ply, traits.json)", tree_dir)
    traits = ground_truth_traits(tree_dir)
    surface = read_cloud(mesh_path, units="m", mesh_points=points, seed=seed).points_m
    return GroundTruth(tree_dir.name, surface, traits, mesh_path, capture_camera_of(tree_dir))


def ground_truth_traits(tree_dir: str | Path) -> dict:
    """The ground-truth traits of a ``datr synth`` tree: its skeleton (``skeleton.json``) through
    today's trait definitions, so that truth and estimate cannot drift apart when a definition
    changes; ``traits.json`` (as written) for a folder without a skeleton."""
    from datr_tools.skeleton.graph import TreeSkeleton
    from datr_tools.traits.definitions import traits_from_skeleton

    tree_dir = Path(tree_dir)
    if (tree_dir / "skeleton.json").exists():
        return traits_from_skeleton(TreeSkeleton.load(tree_dir / "skeleton.json"), method="ground_truth").to_dict()
    return read_json_object(tree_dir / "traits.json", what="ground-truth traits")


def tree_folders(data_dir: str | Path) -> list[Path]:
    """The complete ``datr synth`` tree folders of ``data_dir`` (sorted by id)."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise DatrInputError("evaluation data folder not found", data_dir)
    folders = sorted(
        p for p in data_dir.iterdir() if p.is_dir() and (p / "tree.ply").exists() and (p / "frames").is_dir()
    )
    if not folders:
        raise DatrInputError("no datr synth tree folder (tree.ply + frames/) in the evaluation data", data_dir)
    return folders


def _trait_columns(traits) -> dict:
    if traits is None:
        return {"trunk_diameter_cm": np.nan, "branch_count": np.nan, "tree_height_m": np.nan}
    return {
        "trunk_diameter_cm": float(traits.trunk_diameter_cm),
        "branch_count": float(traits.branch_count),
        "tree_height_m": float(traits.tree_height_m),
    }


def _save_scored(
    out: Path, method: str, tree_id: str, scores, whole_world_m: np.ndarray | None, figures: bool, forward_xy
) -> None:
    from datr_tools.io.clouds import write_cloud

    scored_name = GT_RESAMPLE if method == GT_METHOD else method
    write_cloud(out / "clouds" / scored_name / f"{tree_id}.ply", scores.reconstruction_points)
    gt_path = out / "clouds" / GT_METHOD / f"{tree_id}.ply"
    if not gt_path.exists():
        write_cloud(gt_path, scores.ground_truth_points)
    if whole_world_m is not None:
        write_cloud(out / "recon" / method / f"{tree_id}.ply", whole_world_m)
    if figures:
        from datr_tools.export.figures import overlay_figure

        overlay_figure(
            scores.reconstruction_points,
            scores.ground_truth_points,
            forward_xy=forward_xy,
            title=f"{tree_id} — {method}",
            path=out / "figures" / method / f"{tree_id}.png",
        )


def _camera_forward_xy(tree_dir: Path) -> np.ndarray:
    """Horizontal viewing direction of the capture camera (azimuth 0 of the figures)."""
    from datr_tools.io.camera import Camera

    forward = Camera.load(tree_dir / "frames" / "camera_0000.json").pose[:3, 2]
    return forward[:2] if np.linalg.norm(forward[:2]) > 1e-6 else np.array([0.0, 1.0])


def score_ground_truth(gt: GroundTruth, *, config: EvaluationConfig) -> tuple[dict, object]:
    """The ``gt`` row of one tree: an independent mesh sample scored against the reference, and
    the ground-truth cloud through the trait extractor (tree frame: world, z up)."""
    from datr_tools.io.clouds import read_cloud
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.traits.extract import extract_traits

    start = time.perf_counter()
    resample = read_cloud(
        gt.mesh_path, units="m", mesh_points=config.gt_trait_points, seed=config.metrics.seed + 7
    ).points_m
    scores = geometry_scores(resample, gt.surface_m, config=config.metrics)
    row = {
        "status": "ok",
        "error": "",
        "n_points": len(resample),
        **scores.as_row(),
        **above_frame_scores(scores.reconstruction_points, scores.ground_truth_points, gt.camera),
        "scale_factor": 1.0,
    }
    clock = time.perf_counter()
    try:
        row.update(_trait_columns(extract_traits(resample, config=PipelineConfig().traits).traits))
    except Exception as error:
        row.update(_trait_columns(None), status="failed", error=f"traits: {error}")
    row.update(
        seconds_mask=0.0,
        seconds_recon=0.0,
        seconds_crown=0.0,
        seconds_traits=time.perf_counter() - clock,
        seconds_total=time.perf_counter() - start,
    )
    return row, scores


def score_method(
    tree_dir: Path, gt: GroundTruth, pipeline_config, *, config: EvaluationConfig
) -> tuple[dict, object, np.ndarray | None]:
    """One method (``pipeline_config.method``) on one tree: the pipeline, then geometry and trait
    scores (a row of per_tree.csv), the scores and the whole reconstruction in the world frame."""
    from datr_tools.pipeline import failure_status, run_tree

    try:
        result = run_tree(tree_dir, pipeline_config)
    except Exception as error:
        return (
            {"status": "failed", "error": str(failure_status(error)), "n_points": 0, **_trait_columns(None)},
            None,
            None,
        )
    world = result.points_world_m()
    scores = geometry_scores(world, gt.surface_m, config=config.metrics)
    above = above_frame_scores(scores.reconstruction_points, scores.ground_truth_points, capture_camera_of(tree_dir))
    whole = {}
    if result.extraction is not None:
        truth = {"tree_height_m": gt.traits["tree_height_m"], "branch_count": gt.traits["branch_count"]}
        whole = whole_tree_columns(result.extraction.traits.summary(), truth)
    failed = result.status.failed
    row = {
        "status": "failed" if failed else "ok",
        "error": str(result.status) if failed else "",
        "warnings": "; ".join(result.status.reasons) if result.status.is_warning else "",
        **mask_scores(tree_dir, result.masked.mask),
        "n_points": len(world),
        **scores.as_row(),
        **_trait_columns(None if result.extraction is None else result.extraction.traits),
        **above,
        **whole,
        "scale_factor": result.scale_factor,
        "seconds_mask": result.seconds["mask"],
        "seconds_recon": result.seconds["recon"],
        "seconds_traits": result.seconds["traits"],
        "seconds_crown": result.seconds.get("crown", 0.0),
        "seconds_total": result.seconds["total"],
    }
    return row, scores, world


def mask_scores(tree_dir: Path, mask: np.ndarray) -> dict:
    """IoU, precision and recall of a tree's capture-view mask against its labels (NaN for a
    capture without labels, such as a release-form frame)."""
    from datr_tools.evaluate.masks import read_tree_labels, score_mask

    labels = Path(tree_dir) / "frames" / "labels_0000.png"
    if not labels.exists():
        return {"mask_iou": np.nan, "mask_precision": np.nan, "mask_recall": np.nan}
    score = score_mask(mask, read_tree_labels(labels))
    return {"mask_iou": score.iou, "mask_precision": score.precision, "mask_recall": score.recall}


def read_per_tree(path: Path) -> pd.DataFrame:
    if not path.exists():
        return pd.DataFrame(columns=list(PER_TREE_COLUMNS))
    frame = pd.read_csv(
        path, keep_default_na=True, dtype={"error": str, "warnings": str, "status": str, "tree_id": str, "method": str}
    )
    for column in ("error", "warnings"):
        frame[column] = frame[column].fillna("") if column in frame else ""
    return frame


def _evaluate_tree(
    tree_dir: Path, todo: list[str], per_tree: pd.DataFrame, out: Path, pipeline_configs, config, progress
) -> pd.DataFrame:
    """Score ``todo`` (methods, the ground truth included) on one tree; each row is appended to
    ``out/per_tree.csv`` as soon as it is measured (a rerun resumes). Returns the grown table."""
    gt = load_ground_truth(tree_dir, points=config.gt_surface_points, seed=config.metrics.seed)
    truth = {
        "gt_trunk_diameter_cm": float(gt.traits["trunk_diameter_cm"]),
        "gt_branch_count": float(gt.traits["branch_count"]),
        "gt_tree_height_m": float(gt.traits["tree_height_m"]),
        "cut": tree_is_cut(tree_dir),
    }
    forward_xy = _camera_forward_xy(tree_dir)
    for method in todo:
        if method == GT_METHOD:
            row, scores = score_ground_truth(gt, config=config)
            whole = None
        else:
            row, scores, whole = score_method(tree_dir, gt, pipeline_configs[method], config=config)
        if scores is not None:
            _save_scored(out, method, gt.tree_id, scores, whole, config.figures, forward_xy)
        row = {"tree_id": gt.tree_id, "method": method, **truth, **row}
        per_tree = (
            pd.concat([per_tree, pd.DataFrame([row])], ignore_index=True) if len(per_tree) else pd.DataFrame([row])
        )
        write_csv_atomic(per_tree.reindex(columns=list(PER_TREE_COLUMNS)), out / "per_tree.csv")
        if progress is not None:
            progress(gt.tree_id, method)
    return per_tree


def _write_summary(
    out: Path, per_tree: pd.DataFrame, tree_paths: list[Path], methods: list[str], config, description: str
) -> pd.DataFrame:
    """The summary, the agreement table and the report of the evaluated trees; returns the summary."""
    per_tree = per_tree[per_tree["tree_id"].astype(str).isin([p.name for p in tree_paths])].reindex(
        columns=list(PER_TREE_COLUMNS)
    )
    summary = summarise(per_tree)
    write_csv_atomic(summary, out / "summary.csv")
    write_csv_atomic(method_agreement(per_tree), out / "agreement.csv")
    figures = {
        m: sorted(Path("figures", m, p.name) for p in (out / "figures" / m).glob("*.png"))
        for m in methods
        if (out / "figures" / m).is_dir()
    }
    write_report(
        summary, per_tree, out, metric_config=config.metrics, data_description=description, tree_figures=figures
    )
    return summary


def evaluate(
    tree_dirs: Iterable[str | Path],
    methods: Iterable[str],
    out: str | Path,
    *,
    config: EvaluationConfig = EvaluationConfig(),
    pipeline_configs: dict | None = None,
    data_description: str = "",
    progress: Callable | None = None,
) -> pd.DataFrame:
    """Evaluate ``methods`` (plus ``gt``) on the trees; write the report folder; return the summary.

    Parameters
    ----------
    tree_dirs : iterable of path
        ``datr synth`` tree folders (with trajectory frames for ``zed-planar``).
    methods : iterable of str
        Registered reconstruction methods.
    out : path
        Report folder; rows already in its ``per_tree.csv`` are kept and not recomputed.
    config : EvaluationConfig
    pipeline_configs : dict, optional
        Per method, a :class:`~datr_tools.pipeline.PipelineConfig` (defaults otherwise).
    data_description : str
        Which trees these are, for the report.
    progress : callable, optional
        Called with (tree_id, method) after each pair (a tqdm ``update`` for instance).
    """
    from datr_tools.pipeline import PipelineConfig
    from datr_tools.recon import get_method

    methods = [m for m in dict.fromkeys(methods) if m != GT_METHOD]
    for method in methods:
        get_method(method)
    pipeline_configs = {m: (pipeline_configs or {}).get(m) or PipelineConfig(method=m) for m in methods}
    tree_paths = [Path(p) for p in tree_dirs]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(
        out / "config.json",
        {
            "methods": methods,
            "trees": [p.name for p in tree_paths],
            "evaluation": asdict(config),
            "pipeline": {m: c.to_dict() for m, c in pipeline_configs.items()},
        },
    )
    per_tree = read_per_tree(out / "per_tree.csv")
    done = set(zip(per_tree["tree_id"].astype(str), per_tree["method"].astype(str), strict=True))
    for tree_dir in tree_paths:
        todo = [m for m in [GT_METHOD, *methods] if (tree_dir.name, m) not in done]
        if not todo:
            continue
        per_tree = _evaluate_tree(tree_dir, todo, per_tree, out, pipeline_configs, config, progress)
    return _write_summary(out, per_tree, tree_paths, [GT_METHOD, *methods], config, data_description)
