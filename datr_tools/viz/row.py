"""Figures of a row pass for notebook 05: the pass seen from above with the trees found, and
each tree's capture view."""

from __future__ import annotations

import numpy as np

from datr_tools.row.find import FOUND, FoundTree, driving_direction
from datr_tools.row.passes import RowPass

STATUS_COLOURS = {FOUND: "tab:green", "cut": "0.55"}


def _colour(tree: FoundTree) -> str:
    return STATUS_COLOURS[FOUND] if tree.status == FOUND else STATUS_COLOURS["cut"]


def pass_overview_figure(row_pass: RowPass, trees: list[FoundTree], *, truth_m: list[float] | None = None):
    """The pass along the row: the camera's track (position along the row of every frame, time
    on the vertical axis) and every tree found at its position (green measured, grey cut by
    the pass), its capture view marked on the track; ``truth_m`` adds true positions.

    Examples
    --------
    A virtual row of two trees (a tenth of the ZED X Mini's resolution), its trees found at
    0.24 m and 1.33 m along the row, beside their true positions:

    >>> import json
    >>> import tempfile
    >>> from pathlib import Path
    >>> import matplotlib.pyplot as plt
    >>> from datr_tools.row.find import find_trees
    >>> from datr_tools.row.passes import open_row_pass
    >>> from datr_tools.synth.row_pass import small_row_pass
    >>> work = tempfile.TemporaryDirectory()
    >>> row = small_row_pass(Path(work.name) / "row", 2, resolution_scale=0.1)
    >>> row_pass = open_row_pass(row / "pass")
    >>> trees = find_trees(row_pass)
    >>> truth_m = [tree["position_m"] for tree in json.loads((row / "row.json").read_text())["trees"]]
    >>> figure = pass_overview_figure(row_pass, trees, truth_m=truth_m)
    >>> (axis,) = figure.axes
    >>> [round(float(line.get_xdata()[0]), 2) for line in axis.lines[1:]]  # one line per tree found
    [0.24, 1.33]
    >>> [text.get_text() for text in axis.texts], axis.get_legend_handles_labels()[1]
    (['t000', 't001'], ['camera (one dot per frame)', 'true trunk positions'])
    >>> plt.close(figure)
    >>> work.cleanup()
    """
    import matplotlib.pyplot as plt

    start = row_pass.camera_centres_m()[0, :2]
    along = (row_pass.camera_centres_m()[:, :2] - start) @ driving_direction(row_pass)
    figure, axis = plt.subplots(figsize=(10, 3.6))
    axis.plot(along, np.arange(len(along)), color="0.3", lw=1, label="camera (one dot per frame)")
    axis.scatter(along, np.arange(len(along)), s=6, color="0.3")
    for tree in trees:
        index = row_pass.frames.index(tree.capture_frame)
        axis.axvline(tree.position_m, color=_colour(tree), lw=2, alpha=0.8)
        axis.scatter([along[index]], [index], s=60, facecolors="none", edgecolors=_colour(tree), zorder=3)
        axis.annotate(
            tree.tree_id.rsplit("_", 1)[-1],
            (tree.position_m, len(along) - 1),
            xytext=(3, 0),
            textcoords="offset points",
            fontsize=8,
            rotation=90,
            va="top",
        )
    if truth_m is not None:
        axis.scatter(truth_m, np.full(len(truth_m), -1.5), marker="^", color="k", s=30, label="true trunk positions")
    axis.set_xlabel("position along the row (m from the pass's first frame)")
    axis.set_ylabel("frame (time order)")
    handles = [
        plt.Line2D([], [], color=STATUS_COLOURS[FOUND], lw=2, label="tree found (measured)"),
        plt.Line2D([], [], color=STATUS_COLOURS["cut"], lw=2, label="cut by the pass (reported)"),
        plt.Line2D([], [], marker="o", ls="", mfc="none", color="0.3", label="its capture view"),
    ]
    axis.legend(handles=handles + axis.get_legend_handles_labels()[0], loc="lower right", fontsize=8)
    figure.tight_layout()
    return figure


def capture_views_figure(row_pass: RowPass, trees: list[FoundTree], *, columns: int = 6):
    """Each tree's capture view (the frame with its trunk nearest the image's middle column,
    dashed), titled with its id, position and status.

    Examples
    --------
    The capture views of the two trees of a virtual row (a tenth of the ZED X Mini's resolution):

    >>> import json
    >>> import tempfile
    >>> from pathlib import Path
    >>> import matplotlib.pyplot as plt
    >>> from datr_tools.row.find import find_trees
    >>> from datr_tools.row.passes import open_row_pass
    >>> from datr_tools.synth.row_pass import small_row_pass
    >>> work = tempfile.TemporaryDirectory()
    >>> row = small_row_pass(Path(work.name) / "row", 2, resolution_scale=0.1)
    >>> row_pass = open_row_pass(row / "pass")
    >>> trees = find_trees(row_pass)
    >>> figure = capture_views_figure(row_pass, trees)
    >>> [axis.get_title().splitlines() for axis in figure.axes]
    [['t000 at 0.24 m', 'found'], ['t001 at 1.33 m', 'found']]
    >>> figure.axes[0].images[0].get_array().shape  # the frame's photo
    (192, 120, 3)
    >>> plt.close(figure)
    >>> work.cleanup()
    """
    import matplotlib.pyplot as plt

    from datr_tools.io.images import read_rgb

    columns = max(1, min(columns, len(trees)))
    rows = max(1, int(np.ceil(len(trees) / columns)))
    figure, axes = plt.subplots(rows, columns, figsize=(2.0 * columns, 3.3 * rows), squeeze=False)
    for axis in axes.flat:
        axis.axis("off")
    for axis, tree in zip(axes.flat, trees, strict=False):
        rgb, _ = read_rgb(row_pass.frame_path(tree.capture_frame, "rgb"))
        axis.imshow(rgb)
        axis.axvline((rgb.shape[1] - 1) / 2, color="white", lw=0.6, ls="--")
        axis.set_title(
            f"{tree.tree_id.rsplit('_', 1)[-1]} at {tree.position_m:.2f} m\n{tree.status}",
            fontsize=8,
            color="k" if tree.status == FOUND else "0.45",
        )
    figure.tight_layout()
    return figure
