"""Held-out synthetic views scored against their ground truth: zed-single vs mm-recon vs rgb-only.

Definitions are those of :mod:`datr_tools.evaluate.metrics` (8,192 points per cloud, ICP to the
ground truth, CD-l2 = mean_a d(a,B) + mean_b d(b,A) in metres, F-score at 1 cm, share of
ground truth farther than 5 cm from the reconstruction). The views are the data engine's frozen
validation split (tree seeds 2**32 + i), disjoint from the training seeds.
"""

from __future__ import annotations

import time

import numpy as np

from datr_tools.camera import transform_points
from datr_tools.evaluate.metrics import geometry_scores
from datr_tools.recon.mmrecon.reconstruct import reconstruct_view
from datr_tools.recon.mmrecon.scene import TrainingView, synthetic_view


def validation_view(index: int) -> TrainingView:
    """The capture view of validation tree ``index`` (0-29, the data engine's ``r2s_val_<index>``)."""
    from datr_tools.synth.dataset import tree_seeds

    return synthetic_view(tree_seeds(index + 1, 0, split="val")[index][1])


def _trait_row(points_cam: np.ndarray, view: TrainingView) -> dict:
    try:
        from datr_tools.traits import extract_traits  # noqa: PLC0415  (trait extraction is another stage)
    except ImportError:
        return {}
    points_tree = transform_points(view.camera.pose, points_cam)
    try:
        traits = extract_traits(points_tree)
    except Exception as error:  # noqa: BLE001 - a failed extraction is a measured failure, recorded as NaN
        return {"trunk_diameter_cm": float("nan"), "branch_count": float("nan"), "trait_error": str(error)[:120]}
    return {"trunk_diameter_cm": traits.trunk_diameter_cm, "branch_count": traits.branch_count}


def score_views(models: dict, n_views: int, *, start: int = 0, samples: int = 1, traits: bool = True, progress=print) -> list[dict]:
    """One row per (view, method): geometry scores, and traits through ``extract_traits`` when asked.

    Parameters
    ----------
    models : dict of str -> MMRecon
        Methods to score besides ``zed-single`` (the partial cloud itself).
    """
    from datr_tools.traits.definitions import traits_from_skeleton

    rows = []
    for i in range(start, start + n_views):
        view = validation_view(i)
        truth = traits_from_skeleton(view.skeleton)
        clouds = {"zed-single": (view.partial_points.astype(np.float64), 0.0)}
        for name, model in models.items():
            t0 = time.perf_counter()
            result = reconstruct_view(model, view.rgb, view.depth_color, view.mask, view.camera, view.partial_points, samples=samples)
            clouds[name] = (result.points_m, time.perf_counter() - t0)
        for name, (points, seconds) in clouds.items():
            row = {"view": i, "method": name, "points": len(points), "seconds": round(seconds, 2),
                   **geometry_scores(points, view.gt_points.astype(np.float64)).as_row(),
                   "true_trunk_diameter_cm": truth.trunk_diameter_cm, "true_branch_count": truth.branch_count}
            if traits:
                row.update(_trait_row(points, view))
            rows.append(row)
            progress({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()})
    return rows
