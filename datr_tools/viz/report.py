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


def save_figure(figure, path: str | Path | None, *, dpi: int = 110):
    """Save ``figure`` as PNG atomically (when a path is given) and return it."""
    if path is not None:
        with atomic_path(path) as tmp:
            figure.savefig(tmp, dpi=dpi, bbox_inches="tight")
    return figure


def view_axes(azimuth_deg: float, *, forward_xy: np.ndarray = np.array([0.0, 1.0])) -> tuple[np.ndarray, np.ndarray]:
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


def project_side_view(points_m: np.ndarray, azimuth_deg: float, *, forward_xy: np.ndarray = np.array([0.0, 1.0])) -> np.ndarray:
    """(N, 2) screen coordinates (metres) of a z-up cloud seen from ``azimuth_deg``."""
    right, up = view_axes(azimuth_deg, forward_xy=forward_xy)
    points = np.asarray(points_m, dtype=np.float64)
    return np.stack([points @ right, points @ up], axis=1)


def overlay_figure(reconstruction_m: np.ndarray, ground_truth_m: np.ndarray, *, azimuths_deg=(0.0, 45.0),
                   forward_xy: np.ndarray = np.array([0.0, 1.0]), title: str = "", path: str | Path | None = None):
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
    for axis, azimuth in zip(axes[0], azimuths_deg):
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


def metric_bar_chart(values: dict[str, float], *, published: dict[str, float] | None = None, ylabel: str,
                     title: str = "", path: str | Path | None = None):
    """One bar per method (ours solid, the paper's published rows hatched and labelled as such)."""
    published = published or {}
    labels = list(values) + [f"{name}\n(published)" for name in published]
    heights = list(values.values()) + list(published.values())
    figure = Figure(figsize=(max(4.0, 1.1 * len(labels)), 3.6))
    axis = figure.subplots()
    bars = axis.bar(range(len(labels)), [np.nan_to_num(h, nan=0.0) for h in heights],
                    color=["#1f77b4"] * len(values) + ["#c7c7c7"] * len(published), edgecolor="black")
    for bar in bars[len(values):]:
        bar.set_hatch("//")
    for bar, height in zip(bars, heights):
        axis.annotate("n/a" if not np.isfinite(height) else f"{height:.3g}", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                      ha="center", va="bottom", fontsize=8)
    axis.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=8)
    axis.set_ylabel(ylabel)
    if title:
        axis.set_title(title)
    return save_figure(figure, path)
