"""Views of reconstructions in the colour convention of every notebook (:data:`~datr_tools.viz.common.COLOURS`):
points the camera measured blue, points the model filled in orange, the crown the crown prior
inferred above the frame teal, the ground truth dark grey,
the spread between samples (uncertainty) in :data:`~datr_tools.viz.common.UNCERTAINTY_CMAP`
with a colour bar in centimetres; axes in metres, z up from the ground.
"""

from __future__ import annotations

import numpy as np

from datr_tools.viz.common import COLOUR_MEANINGS, COLOURS, UNCERTAINTY_CMAP, add_scale_bar, colour, new_plotter

COLOUR_NAMES = {"observed": "blue", "generated": "orange", "inferred": "teal"}

# Which colour a named cloud gets when it has no per-point colouring.
CLOUD_COLOURS = {"ground truth": "ground_truth"}


def _project(points: np.ndarray, azimuth_deg: float) -> tuple[np.ndarray, np.ndarray]:
    a = np.radians(azimuth_deg)
    return points[:, 0] * np.cos(a) + points[:, 1] * np.sin(a), points[:, 2]


def reconstruction_figure(
    clouds: dict,
    *,
    observed: dict | None = None,
    spread_m: dict | None = None,
    azimuths_deg=(0.0, 90.0),
    max_points: int = 20000,
    seed: int = 0,
    title: str | None = None,
):
    """Clouds side by side (columns), seen from the front and the side (rows), tree frame (z up).

    Parameters
    ----------
    clouds : dict of str -> ndarray, shape (N, 3)
        Named clouds in one frame, metres.
    observed : dict of str -> ndarray of bool, optional
        Per cloud, which points the camera measured (blue) and which the model filled in (orange).
    spread_m : dict of str -> ndarray, optional
        Per cloud, the spread of each point between samples, metres (drawn in cm, with a colour bar).
    azimuths_deg : sequence of float
        Viewing directions about the vertical: 0 as the camera sees the tree, 90 from the side.

    Returns
    -------
    matplotlib Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    observed, spread_m = observed or {}, spread_m or {}
    rng = np.random.default_rng(seed)
    fig, axes = plt.subplots(
        len(azimuths_deg), len(clouds), figsize=(3.3 * len(clouds), 4.4 * len(azimuths_deg)), squeeze=False
    )
    heights = np.concatenate([np.asarray(c)[:, 2] for c in clouds.values()])
    for col, (name, points) in enumerate(clouds.items()):
        points = np.asarray(points)
        keep = rng.permutation(len(points))[:max_points]
        for row, azimuth in enumerate(azimuths_deg):
            ax = axes[row, col]
            x, z = _project(points[keep], azimuth)
            if name in spread_m:
                image = ax.scatter(
                    x, z, s=0.4, c=100 * np.asarray(spread_m[name])[keep], cmap=UNCERTAINTY_CMAP, linewidths=0
                )
                fig.colorbar(image, ax=ax, shrink=0.7, label="spread between samples (cm)")
            elif name in observed:
                seen = np.asarray(observed[name], bool)[keep]
                ax.scatter(x[~seen], z[~seen], s=0.4, color=colour("generated", unit=True), linewidths=0)
                ax.scatter(x[seen], z[seen], s=0.4, color=colour("observed", unit=True), linewidths=0)
            else:
                ax.scatter(x, z, s=0.4, color=colour(CLOUD_COLOURS.get(name, "observed"), unit=True), linewidths=0)
            ax.set_aspect("equal")
            ax.set_ylim(heights.min() - 0.05, heights.max() + 0.05)
            ax.set_title(f"{name}\n{'front' if azimuth == 0 else f'side ({azimuth:.0f} deg)'}", fontsize=9)
            ax.set_xlabel("across (m)", fontsize=8)
            ax.set_ylabel("height (m)", fontsize=8)
            ax.tick_params(labelsize=7)
    handles = [
        Line2D([], [], marker="o", linestyle="", color=colour(key, unit=True), label=label)
        for key, label in (
            ("observed", "measured by the camera"),
            ("generated", "filled in by the model"),
            ("ground_truth", "ground truth"),
        )
    ]
    fig.legend(handles=handles, loc="lower center", ncol=3, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return fig


# The colour of each point label of a pipeline's reconstruction (datr_tools.pipeline.POINT_LABELS).
LABEL_COLOURS = {"observed": "observed", "completed": "generated", "inferred": "inferred"}


def reconstruction_plotter(
    points_m: np.ndarray,
    *,
    labels: np.ndarray | None = None,
    spread_m: np.ndarray | None = None,
    reference_m: np.ndarray | None = None,
    plotter=None,
    window_size=(700, 800),
    point_size: float = 2.0,
):
    """A 3D view of a reconstruction (tree frame, z up): with ``labels`` (per point, its index in
    :data:`datr_tools.pipeline.POINT_LABELS`, as ``TreeResult.point_labels`` and the ``label`` of
    ``reconstruction.ply`` hold it) measured points blue, filled-in orange, inferred above the
    frame teal; or coloured by their spread (cm, with a colour bar); ``reference_m`` (e.g. the
    ground truth) dark grey."""
    import pyvista as pv

    from datr_tools.pipeline import POINT_LABELS

    if plotter is None:
        plotter = new_plotter(window_size=window_size)
    else:
        plotter.clear()
    points_m = np.asarray(points_m, float)
    if reference_m is not None:
        plotter.add_mesh(
            pv.PolyData(np.asarray(reference_m, float)), color=COLOURS["ground_truth"], point_size=1.0, opacity=0.3
        )
    if spread_m is not None:
        cloud = pv.PolyData(points_m)
        cloud["spread (cm)"] = 100 * np.asarray(spread_m, float)
        plotter.add_mesh(
            cloud,
            scalars="spread (cm)",
            cmap=UNCERTAINTY_CMAP,
            point_size=point_size,
            scalar_bar_args={"title": "spread between samples (cm)", "vertical": True},
        )
        text = "colour: how much the samples disagree (cm)"
    elif labels is not None:
        labels = np.asarray(labels)
        lines = []
        for value, name in enumerate(POINT_LABELS):
            chosen = labels == value
            key = LABEL_COLOURS[name]
            if chosen.any():
                plotter.add_mesh(pv.PolyData(points_m[chosen]), color=COLOURS[key], point_size=point_size)
            lines.append(f"{COLOUR_NAMES[key]}: {COLOUR_MEANINGS[key]} ({int(chosen.sum())})")
        text = "\n".join(lines)
    else:
        plotter.add_mesh(pv.PolyData(points_m), color=COLOURS["observed"], point_size=point_size)
        text = f"{len(points_m)} points"
    plotter.add_text(text + "\n(metres, z up from the ground)", font_size=9, position="lower_left")
    add_scale_bar(plotter)
    plotter.view_xz()
    plotter.reset_camera()
    return plotter
