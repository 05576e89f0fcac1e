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


def _display_step(height_px: int, *, shown_px: int = 700) -> int:
    """The pixel stride that draws an image of ``height_px`` rows with at least ``shown_px``: the
    page shows a frame about 700 px high, so a full-resolution frame is drawn from every second
    pixel (a quarter of the work, the same picture)."""
    return max(1, height_px // shown_px)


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
    """One page per tree: the input frame, the mask, the reconstruction (measured, filled in,
    inferred above the frame), the skeleton, and a table of the traits with how each was
    measured and the status in full.

    Parameters
    ----------
    result : datr_tools.pipeline.TreeResult
        A tree through :func:`datr_tools.pipeline.run_tree` (traits may have failed: the
        skeleton panel then says why).
    """
    status = _status_text(result)
    status_in = STATUS_LINE_IN * (status.count("\n") + 1)  # as tall as the wrapped status
    figure = Figure(figsize=(15, 8.5 + status_in), layout="constrained")
    grid = figure.add_gridspec(2, 4, height_ratios=[5.9, TABLE_IN + status_in], width_ratios=[1, 1, 1.2, 1.2])
    axes = [figure.add_subplot(grid[0, k]) for k in range(4)]
    step = _display_step(result.masked.capture.rgb.shape[0])
    rgb, mask = result.masked.capture.rgb[::step, ::step], result.masked.mask[::step, ::step]
    axes[0].imshow(rgb)
    axes[0].set_title("input (capture view)", fontsize=11)
    axes[1].imshow(_mask_overlay(rgb, mask))
    axes[1].set_title(f"mask: {int(result.masked.mask.sum()):,} px", fontsize=11)
    for axis in axes[:2]:
        axis.set_axis_off()
    _labelled_scatter(axes[2], result)
    axes[2].set_title(f"{result.reconstruction.method}: {len(result.points_tree_m):,} points", fontsize=11)
    axes[2].set_ylabel("height above the trunk base (m)")
    if result.extraction is None:
        axes[3].text(0.5, 0.5, "no traits", ha="center", va="center", fontsize=11)
        axes[3].set_axis_off()
    else:
        _skeleton_panel(axes[3], result.extraction)
    _traits_table(figure.add_subplot(grid[1, :]), result, status, status_share=status_in / (TABLE_IN + status_in))
    figure.suptitle(result.tree_id, fontsize=13, fontweight="bold")
    return save_figure(figure, path)


def _labelled_scatter(axis, result) -> None:
    """The reconstruction seen from the camera's side, each point coloured by what it is."""
    from datr_tools.colours import hex_colour

    points = np.asarray(result.points_tree_m, dtype=np.float64)
    labels = np.asarray(getattr(result, "point_labels", np.zeros(len(points), np.uint8)))
    if len(points) > 30_000:  # as many as the page shows apart (as _side_scatter draws)
        keep = np.random.default_rng(0).choice(len(points), 30_000, replace=False)
        points, labels = points[keep], labels[keep]
    screen = project_side_view(points, 0.0)
    names = (("observed", "measured"), ("generated", "filled in"), ("inferred", "inferred above the frame"))
    for index, (colour, label) in enumerate(names):
        chosen = labels == index
        if chosen.any():
            axis.scatter(*screen[chosen].T, s=0.3, c=hex_colour(colour), linewidths=0, label=label)
    axis.set_aspect("equal")
    axis.set_xlabel("m")
    axis.legend(loc="lower right", markerscale=15, fontsize=8, frameon=True)


def _skeleton_panel(axis, extraction) -> None:
    """The skeleton over the measured points: trunk in the trunk colour, each primary its own."""
    from datr_tools.colours import hex_colour

    _side_scatter(axis, extraction.points_m, colour="#d0d0d0", size=0.2)
    skeleton = extraction.skeleton
    from matplotlib.collections import LineCollection

    screen = project_side_view(skeleton.positions_m, 0.0)
    palette = ["#1f77b4", "#ff7f0e", "#9467bd", "#8c564b", "#17becf", "#bcbd22", "#e377c2"]
    edges = np.array(list(skeleton.edges()), dtype=int).reshape(-1, 2)
    branch = skeleton.branch_ids[edges[:, 1]].astype(int)
    colours = [hex_colour("trunk") if b == 0 else palette[b % len(palette)] for b in branch]
    # one collection for the whole skeleton, the trunk drawn over the branches (one artist per
    # edge made this panel the page's slowest)
    order = np.argsort(branch == 0, kind="stable")
    segments = screen[edges[order]]
    widths = np.where(branch[order] == 0, 2.2, 1.0)
    axis.add_collection(LineCollection(segments, colors=[colours[k] for k in order], linewidths=widths))
    axis.autoscale_view()
    axis.set_title("skeleton (trunk red)", fontsize=11)


def _trait_rows(result) -> list[list[str]]:
    """(trait, value, how it was measured) for the table of :func:`tree_sheet_figure`."""
    traits = result.extraction.traits
    quality, whole = traits.quality, traits.whole
    trunk_how = f"{quality.trunk_estimator}{', interpolated' if quality.trunk_interpolated else ''} at 30 cm"
    rows = [["trunk diameter", f"{traits.trunk_diameter_cm:.2f} ± {quality.trunk_uncertainty_cm:.2f} cm", trunk_how]]
    if whole is not None and whole.crown_inferred:
        seen = f"seen in the frame: {whole.tree_height_seen_m:.2f} m, {whole.branch_count_seen} primaries"
        drawn = f"the mean of {whole.samples} crowns sampled; the one drawn is one of them"
        rows += [
            [
                "tree height",
                f"{traits.tree_height_m:.2f} ± {whole.tree_height_sd_m:.2f} m",
                f"whole tree, crown inferred; {seen}",
            ],
            ["primary branches", f"{traits.branch_count} ± {whole.branch_count_sd:.1f}", f"whole tree, {drawn}"],
        ]
    elif whole is not None:
        rows += [_whole_row("tree height", traits.tree_height_m, whole.tree_height_sd_m, "m", "measured")]
        how = (
            "measured"
            if traits.branch_count == whole.branch_count_seen
            else f"estimated from the {whole.branch_count_seen} measured (see the status)"
        )
        rows += [_whole_row("primary branches", traits.branch_count, whole.branch_count_sd, "", how)]
    else:
        bound = "lower bound: the frame cuts the tree" if quality.height_truncated else "measured"
        rows += [
            ["tree height", f"{traits.tree_height_m:.2f} m", bound],
            ["primary branches", f"{traits.branch_count}", bound],
        ]
    rows.append(["scale", f"{result.scale_factor:.3f}", result.scale_source])
    return rows


def _whole_row(trait: str, value: float, sd: float, unit: str, how: str) -> list[str]:
    """A table row of a whole-tree value, with its sd where it has one."""
    digits = 2 if unit else 0
    text = f"{value:.{digits}f}" + (f" ± {sd:.{max(digits, 1)}f}" if np.isfinite(sd) else "")
    return [trait, f"{text} {unit}".strip(), how]


TABLE_IN = 2.1  # height of the traits table, inches ...
STATUS_LINE_IN = 0.17  # ... and of one line of the status under it (9.5 pt monospace)


def _status_text(result) -> str:
    """The tree's status with every reason, wrapped to the page's width."""
    import textwrap

    return textwrap.fill(f"status: {result.status}", width=170)


def _traits_table(axis, result, status: str, *, status_share: float) -> None:
    """The traits as a table and, under it, the status with every reason (``status_share``: the
    bottom share of the axis it takes)."""
    axis.set_axis_off()
    if result.extraction is not None:
        table = axis.table(
            cellText=_trait_rows(result),
            colLabels=["trait", "value", "how"],
            colWidths=[0.16, 0.18, 0.66],
            cellLoc="left",
            bbox=[0.0, status_share + 0.05, 1.0, 0.95 - status_share],  # a line's gap above the status
        )
        table.auto_set_font_size(False)
        table.set_fontsize(10)
    axis.text(0.0, status_share, status, transform=axis.transAxes, va="top", fontsize=9.5, family="monospace")
