"""Figures of MM-Recon's inputs (matplotlib; nothing here is needed by the reconstruction itself)."""

from __future__ import annotations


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
