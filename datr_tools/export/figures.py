"""Figures of the pipeline and the evaluation: the one-page tree sheet, metric bar charts and
reconstruction-over-ground-truth views (the paper's Fig. 5 layout: 0 and 45 degree azimuth).

All figures are plain :class:`matplotlib.figure.Figure` objects (no pyplot state, so they render
headless and leave a notebook's backend alone); each function returns the figure and, given a
path, also saves it as PNG, atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from datr_tools.io.atomic import atomic_path

RECON_COLOUR = "#d62728"
GT_COLOUR = "#7f7f7f"
# Default viewing direction of the side views (+y); only read, never written, so one array serves every default.
DEFAULT_FORWARD_XY = np.array([0.0, 1.0])


def save_figure(figure, path: str | Path | None, *, dpi: int = 110):
    """Save ``figure`` as PNG atomically (when a path is given) and return it."""
    if path is not None:
        with atomic_path(path) as tmp:
            figure.savefig(tmp, dpi=dpi, bbox_inches="tight")
    return figure


def view_axes(azimuth_deg: float, *, forward_xy: np.ndarray = DEFAULT_FORWARD_XY) -> tuple[np.ndarray, np.ndarray]:
    """Screen axes (right, up) of an orthographic side view, z up.

    Azimuth 0 looks along ``forward_xy`` (the capture camera's horizontal viewing direction, so
    0 degrees is the view the camera had); positive azimuths turn the viewer about z.
    """
    forward = np.asarray(forward_xy, dtype=np.float64)
    forward = forward / np.linalg.norm(forward)
    angle = np.radians(azimuth_deg)
    c, s = np.cos(angle), np.sin(angle)
    forward = np.array([c * forward[0] - s * forward[1], s * forward[0] + c * forward[1]])
    right = np.array([forward[1], -forward[0], 0.0])
    return right, np.array([0.0, 0.0, 1.0])


def project_side_view(
    points_m: np.ndarray, azimuth_deg: float, *, forward_xy: np.ndarray = DEFAULT_FORWARD_XY
) -> np.ndarray:
    """(N, 2) screen coordinates (metres) of a z-up cloud seen from ``azimuth_deg``."""
    right, up = view_axes(azimuth_deg, forward_xy=forward_xy)
    points = np.asarray(points_m, dtype=np.float64)
    return np.stack([points @ right, points @ up], axis=1)


def overlay_figure(
    reconstruction_m: np.ndarray,
    ground_truth_m: np.ndarray,
    *,
    azimuths_deg=(0.0, 45.0),
    forward_xy: np.ndarray = DEFAULT_FORWARD_XY,
    title: str = "",
    path: str | Path | None = None,
):
    """The reconstruction (red) over the ground truth (grey), one panel per azimuth.

    Parameters
    ----------
    reconstruction_m, ground_truth_m : ndarray, shape (N, 3) and (M, 3)
        Clouds in the same z-up frame, metres (the reconstruction after ICP, as scored).
    forward_xy : ndarray, shape (2,)
        Horizontal viewing direction of the capture camera (azimuth 0).
    """
    figure = Figure(figsize=(4.2 * len(azimuths_deg), 6))
    axes = figure.subplots(1, len(azimuths_deg), squeeze=False)
    for axis, azimuth in zip(axes[0], azimuths_deg, strict=True):
        gt = project_side_view(ground_truth_m, azimuth, forward_xy=forward_xy)
        recon = project_side_view(reconstruction_m, azimuth, forward_xy=forward_xy)
        axis.scatter(gt[:, 0], gt[:, 1], s=0.4, c=GT_COLOUR, linewidths=0, label="ground truth")
        axis.scatter(recon[:, 0], recon[:, 1], s=0.4, c=RECON_COLOUR, linewidths=0, label="reconstruction")
        axis.set_aspect("equal")
        axis.set_title(f"azimuth {azimuth:g}°")
        axis.set_xlabel("m")
    axes[0][0].set_ylabel("height (m)")
    axes[0][0].legend(loc="lower left", markerscale=12, fontsize=8)
    if title:
        figure.suptitle(title)
    return save_figure(figure, path)


def metric_bar_chart(
    values: dict[str, float],
    *,
    published: dict[str, float] | None = None,
    ylabel: str,
    title: str = "",
    path: str | Path | None = None,
):
    """One bar per method (ours solid, the paper's published rows hatched and labelled as such)."""
    published = published or {}
    labels = list(values) + [f"{name}\n(published)" for name in published]
    heights = list(values.values()) + list(published.values())
    figure = Figure(figsize=(max(4.0, 1.1 * len(labels)), 3.6))
    axis = figure.subplots()
    bars = axis.bar(
        range(len(labels)),
        [np.nan_to_num(h, nan=0.0) for h in heights],
        color=["#1f77b4"] * len(values) + ["#c7c7c7"] * len(published),
        edgecolor="black",
    )
    for bar in bars[len(values) :]:
        bar.set_hatch("//")
    for bar, height in zip(bars, heights, strict=True):
        axis.annotate(
            "n/a" if not np.isfinite(height) else f"{height:.3g}",
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    axis.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
    axis.set_ylabel(ylabel)
    if title:
        axis.set_title(title)
    return save_figure(figure, path)


def _mask_overlay(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The image dimmed outside the mask, the mask tinted."""
    image = rgb.astype(np.float32) / 255
    tint = np.array([1.0, 0.25, 0.2], dtype=np.float32)
    out = np.where(mask[..., None], 0.55 * image + 0.45 * tint, 0.35 * image)
    return np.clip(out, 0, 1)


def _side_scatter(
    axis, points_m: np.ndarray, *, colour, size: float = 0.3, max_points: int = 30_000, seed: int = 0
) -> None:
    points = np.asarray(points_m, dtype=np.float64)
    if len(points) > max_points:
        points = points[np.random.default_rng(seed).choice(len(points), max_points, replace=False)]
    screen = project_side_view(points, 0.0)
    axis.scatter(screen[:, 0], screen[:, 1], s=size, c=colour, linewidths=0)
    axis.set_aspect("equal")
    axis.set_xlabel("m")


def tree_sheet_figure(result, *, path: str | Path | None = None):
    """One page per tree: input frame, mask, reconstruction, skeleton with its traits.

    Parameters
    ----------
    result : datr_tools.pipeline.TreeResult
        A tree through :func:`datr_tools.pipeline.run_tree` (traits may have failed: the
        skeleton panel then says why).
    """
    figure = Figure(figsize=(13, 6.5), layout="constrained")
    axes = figure.subplots(1, 4, gridspec_kw={"width_ratios": [1, 1, 1.1, 1.4]})
    rgb = result.masked.capture.rgb
    axes[0].imshow(rgb)
    axes[0].set_title("input (capture view)")
    axes[1].imshow(_mask_overlay(rgb, result.masked.mask))
    axes[1].set_title(f"mask ({int(result.masked.mask.sum())} px)")
    for axis in axes[:2]:
        axis.set_axis_off()
    _side_scatter(axes[2], result.points_tree_m, colour=RECON_COLOUR)
    axes[2].set_title(f"{result.reconstruction.method}: {len(result.points_tree_m)} points")
    axes[2].set_ylabel("height above the trunk base (m)")
    skeleton_axis = axes[3]
    if result.extraction is None:
        skeleton_axis.text(0.5, 0.5, str(result.status), ha="center", va="center", wrap=True, fontsize=9)
        skeleton_axis.set_axis_off()
    else:
        extraction = result.extraction
        _side_scatter(skeleton_axis, extraction.points_m, colour="#c7c7c7", size=0.2)
        skeleton = extraction.skeleton
        screen = project_side_view(skeleton.positions_m, 0.0)
        palette = [f"C{i}" for i in range(10)]
        for parent, child in skeleton.edges():
            branch = int(skeleton.branch_ids[child])
            colour = "black" if branch == 0 else palette[branch % len(palette)]
            skeleton_axis.plot(
                screen[[parent, child], 0],
                screen[[parent, child], 1],
                color=colour,
                linewidth=2.0 if branch == 0 else 1.0,
            )
        traits = extraction.traits
        quality = traits.quality
        bound = " (lower bound: cut by the frame)" if quality.height_truncated else ""
        skeleton_axis.set_title("skeleton (trunk black)")
        skeleton_axis.text(
            0.02,
            0.98,
            "\n".join(
                [
                    f"trunk diameter {traits.trunk_diameter_cm:.2f} ± {quality.trunk_uncertainty_cm:.2f} cm ({quality.trunk_estimator}"
                    f"{', interpolated' if quality.trunk_interpolated else ''})",
                    f"primary branches {traits.branch_count}{bound}",
                    f"height {traits.tree_height_m:.2f} m{bound}",
                    f"scale {result.scale_factor:.3f} ({result.scale_source})",
                ]
            ),
            transform=skeleton_axis.transAxes,
            va="top",
            fontsize=9,
            bbox={"facecolor": "white", "alpha": 0.85, "linewidth": 0},
        )
    text = str(result.status)
    status = text if len(text) <= 110 else text[:107] + "..."
    figure.suptitle(f"{result.tree_id} — {status}", fontsize=10)
    return save_figure(figure, path)
