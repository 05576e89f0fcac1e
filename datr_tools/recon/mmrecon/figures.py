"""Figures of MM-Recon results (matplotlib; nothing here is needed by the reconstruction itself)."""

from __future__ import annotations

import numpy as np


def _project(points: np.ndarray, azimuth_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal coordinate seen from ``azimuth_deg`` about the vertical (z up), and height."""
    a = np.radians(azimuth_deg)
    return points[:, 0] * np.cos(a) + points[:, 1] * np.sin(a), points[:, 2]


def reconstruction_panels(
    clouds: dict,
    *,
    azimuths_deg=(0.0, 90.0),
    colours: dict | None = None,
    max_points: int = 20000,
    seed: int = 0,
    title: str | None = None,
):
    """Clouds side by side (columns) from several azimuths (rows), tree frame (z up).

    Parameters
    ----------
    clouds : dict of str -> ndarray, shape (N, 3)
        Named clouds in one frame, metres.
    azimuths_deg : sequence of float
        Viewing directions about the vertical; 0 looks along +y (the camera's view across
        the row for ``datr synth`` trees), 90 from the side, where the completion shows.
    colours : dict of str -> ndarray, shape (N,), optional
        Per-point values to colour a cloud by (e.g. observed vs generated, or uncertainty).

    Returns
    -------
    matplotlib Figure
    """
    import matplotlib.pyplot as plt

    colours = colours or {}
    rng = np.random.default_rng(seed)
    fig, axes = plt.subplots(
        len(azimuths_deg), len(clouds), figsize=(3.2 * len(clouds), 4.2 * len(azimuths_deg)), squeeze=False
    )
    limits = np.concatenate([np.asarray(c)[:, 2] for c in clouds.values()])
    for col, (name, points) in enumerate(clouds.items()):
        points = np.asarray(points)
        keep = rng.permutation(len(points))[:max_points]
        value = colours.get(name)
        for row, azimuth in enumerate(azimuths_deg):
            ax = axes[row, col]
            x, z = _project(points[keep], azimuth)
            if value is None:
                ax.scatter(x, z, s=0.3, c="0.25", linewidths=0)
            else:
                ax.scatter(x, z, s=0.3, c=np.asarray(value)[keep], cmap="viridis", linewidths=0)
            ax.set_aspect("equal")
            ax.set_ylim(limits.min() - 0.05, limits.max() + 0.05)
            ax.set_title(f"{name} ({azimuth:.0f} deg)", fontsize=9)
            ax.tick_params(labelsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def input_panels(model_inputs, *, title: str | None = None):
    """The model's two image inputs (masked RGB and colourised depth crops) and its anchors' pixels."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(9, 4.5))
    axes[0].imshow(model_inputs.rgb)
    axes[0].set_title("masked RGB (crop)", fontsize=9)
    axes[1].imshow(model_inputs.depth_color)
    axes[1].set_title("colourised depth (crop)", fontsize=9)
    fx, fy, cx, cy = model_inputs.intrinsics
    anchors = model_inputs.anchors
    if len(anchors):
        dots = axes[2].scatter(
            fx * anchors[:, 0] / anchors[:, 2] + cx,
            fy * anchors[:, 1] / anchors[:, 2] + cy,
            s=0.2,
            c=anchors[:, 2],
            cmap="jet_r",
            linewidths=0,
        )
        fig.colorbar(dots, ax=axes[2], shrink=0.7, label="depth / the tree's median depth")
    axes[2].set_xlim(0, model_inputs.rgb.shape[1])
    axes[2].set_ylim(model_inputs.rgb.shape[0], 0)
    axes[2].set_aspect("equal")
    axes[2].set_title(f"{len(anchors)} anchors (partial cloud)", fontsize=9)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig
