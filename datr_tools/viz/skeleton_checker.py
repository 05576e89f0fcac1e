"""The interactive skeleton checker: the cloud, its skeleton and the trunk fit, with live thresholds.

:func:`skeleton_plotter` draws one :class:`~datr_tools.traits.extract.ExtractionResult` with
pyvista: the cleaned cloud (grey), the trunk (thick, red), each primary branch in its own
colour and labelled with its branch id, higher orders thin and grey, and the trunk slice (its
points, inliers in yellow) with the fitted circle. :class:`SkeletonChecker` keeps a cloud and an
:class:`~datr_tools.traits.extract.ExtractionConfig`; :meth:`SkeletonChecker.update` re-runs the
extraction with one threshold changed (a plain function a test calls without a screen) and
:meth:`SkeletonChecker.widget` wires it to labelled sliders grouped by stage (:data:`SLIDER_HELP`),
an "updating…" status, the 3D view (live where views are live) and the traits with their quality
notes (:func:`quality_notes`). Colours: :data:`datr_tools.viz.common.COLOURS`.
"""

from __future__ import annotations

import html

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID
from datr_tools.traits.extract import ExtractionConfig, ExtractionResult, extract_traits
from datr_tools.viz.common import COLOURS, branch_palette

# The thresholds the checker offers: dotted ExtractionConfig field -> (minimum, maximum, step).
SLIDERS = {
    "preprocess.voxel_size_mm": (2.0, 15.0, 1.0),
    "skeleton.level_width_cm": (1.0, 5.0, 0.5),
    "skeleton.min_twig_length_cm": (0.5, 10.0, 0.5),
    "skeleton.max_gap_cm": (5.0, 60.0, 5.0),
    "skeleton.junction_margin_cm": (0.0, 10.0, 0.5),
    "trunk.slice_thickness_cm": (0.5, 5.0, 0.5),
    "traits.min_branch_length_cm": (2.0, 30.0, 1.0),
}
# Each slider in plain words: dotted option -> (label, what moving it does), grouped by stage.
SLIDER_HELP = {
    "skeleton.level_width_cm": (
        "slice height along the tree (cm)",
        "The skeleton follows the tree in slices this thick, from the foot up. Thicker slices give a smoother, coarser skeleton.",
    ),
    "skeleton.min_twig_length_cm": (
        "shortest twig kept (cm)",
        "Side pieces of the skeleton shorter than this are pruned away as noise.",
    ),
    "skeleton.max_gap_cm": (
        "largest hidden gap bridged (cm)",
        "Pieces of a branch hidden behind others are joined across gaps up to this long.",
    ),
    "skeleton.junction_margin_cm": (
        "junction margin (cm)",
        "How close to a fork a piece may start and still be part of that fork.",
    ),
    "traits.min_branch_length_cm": (
        "shortest branch counted (cm)",
        "Primary branches shorter than this are drawn as 'short' and not counted.",
    ),
    "trunk.slice_thickness_cm": (
        "trunk slice thickness (cm)",
        "The trunk is measured on a slice this thick around 30 cm above the ground.",
    ),
    "preprocess.voxel_size_mm": (
        "point spacing after thinning (mm)",
        "The cloud is thinned to one point per cube this big before the skeleton is built.",
    ),
}
STAGE_TITLES = {
    "preprocess": "1 \u00b7 Preparing the points",
    "skeleton": "2 \u00b7 The skeleton (the tree's centre lines)",
    "trunk": "3 \u00b7 The trunk diameter",
    "traits": "4 \u00b7 Counting branches",
}
TRUNK_COLOUR = COLOURS["trunk"]
HIGHER_ORDER_COLOUR = COLOURS["higher_order"]


def branch_colours(branch_ids) -> dict[int, tuple[int, int, int]]:
    """A distinct RGB colour per branch id (:func:`~datr_tools.viz.common.branch_palette`), the trunk red."""
    return branch_palette(branch_ids, trunk_id=TRUNK_BRANCH_ID)


# What each quality flag means for the numbers, in plain words (shown beside the traits).
FLAG_MEANINGS = {
    "height_truncated": "The tree reaches the top of the photo: its height and branch count are at least these values.",
    "trunk_interpolated": "A branch or swelling sits at 30 cm: the trunk diameter is read from the trunk above and below.",
    "trunk_junction_near": "A branch joins the trunk near 30 cm: the trunk diameter may read high.",
}


def quality_notes(result: ExtractionResult) -> list[str]:
    """The result's quality flags and warnings, in plain words (empty when all is well)."""
    quality = result.traits.quality
    assert quality is not None  # extracted traits carry their quality
    notes = [
        FLAG_MEANINGS[name]
        for name in ("height_truncated", "trunk_interpolated", "trunk_junction_near")
        if getattr(quality, name)
    ]
    notes += [
        w for w in quality.warnings if not w.startswith("height_truncated") and not w.startswith("trunk interpolated")
    ]
    return notes


def _polyline_mesh(polylines: list[np.ndarray]):
    import pyvista as pv

    points = np.concatenate(polylines)
    cells, start = [], 0
    for line in polylines:
        cells.append(np.concatenate([[len(line)], start + np.arange(len(line))]))
        start += len(line)
    return pv.PolyData(points, lines=np.concatenate(cells))


def skeleton_plotter(
    result: ExtractionResult,
    *,
    plotter=None,
    point_size: float = 1.5,
    labels: bool = True,
    window_size: tuple[int, int] = (800, 900),
    axes: bool = True,
    text: bool = True,
):
    """A pyvista plotter showing an extraction result (see the module docstring).

    Parameters
    ----------
    result : ExtractionResult
    plotter : pyvista.Plotter, optional
        Draw into this plotter (cleared first) instead of a new off-screen-capable one.
    point_size : float
    labels : bool
        Label primary branches with their branch id (counted ones in bold).
    window_size : (int, int)
    axes : bool
        Draw labelled axes in metres (the view's scale).
    text : bool
        Write the main traits into the view (the checker shows them beside it instead).
    """
    import pyvista as pv

    from datr_tools.viz.common import add_scale_bar, new_plotter

    if plotter is None:
        plotter = new_plotter(window_size=window_size)
    else:
        plotter.clear()
    skeleton, trunk = result.skeleton, result.trunk
    plotter.add_mesh(
        pv.PolyData(np.asarray(result.points_m)),
        color=COLOURS["cloud"],
        point_size=point_size,
        render_points_as_spheres=False,
        opacity=0.15,
    )
    colours = branch_colours(np.unique(skeleton.branch_ids))
    pixels = plotter.window_size[0] / 800  # line widths follow the window so that thin views stay legible
    counted = {b.branch_id for b in result.traits.branches if b.counted}
    tips, tip_text = [], []
    for branch in np.unique(skeleton.branch_ids):
        line = skeleton.branch_polyline(int(branch))
        if len(line) < 2:
            continue
        order = skeleton.branch_order(int(branch))
        colour = colours[int(branch)] if order <= 1 else HIGHER_ORDER_COLOUR
        width = max(1.0, pixels * (6 if branch == TRUNK_BRANCH_ID else 4 if order == 1 else 2))
        plotter.add_mesh(_polyline_mesh([line]), color=colour, line_width=width, render_lines_as_tubes=True)
        if order == 1:
            tips.append(line[-1])
            tip_text.append(f"{int(branch)}" + ("" if int(branch) in counted else " (short)"))
    if labels and tips:
        plotter.add_point_labels(
            np.array(tips), tip_text, font_size=11, point_size=1, shape_opacity=0.4, always_visible=True
        )
    slice_points = trunk.centre_m + trunk.slice_xy_m @ trunk.basis
    for chosen, colour, size in (
        (~trunk.inliers, COLOURS["trunk_slice"], 4),
        (trunk.inliers, COLOURS["trunk_slice_inlier"], 5),
    ):
        if chosen.any():
            plotter.add_mesh(pv.PolyData(slice_points[chosen]), color=colour, point_size=max(2.0, size * pixels))
    plotter.add_mesh(
        _polyline_mesh([trunk.circle_points_m()]), color=COLOURS["trunk_circle"], line_width=max(2.0, 4 * pixels)
    )
    if text:
        plotter.add_text(summary_text(result), font_size=9, position="lower_left")
    if axes:
        add_scale_bar(plotter)
    plotter.view_xz()
    plotter.reset_camera()
    return plotter


def summary_text(result: ExtractionResult) -> str:
    """The main traits of a result in one short text block."""
    traits, quality = result.traits, result.traits.quality
    assert quality is not None  # measured traits carry their quality
    bound = " (lower bound)" if quality.height_truncated else ""
    return (
        f"trunk {traits.trunk_diameter_cm:.2f} ± {quality.trunk_uncertainty_cm:.2f} cm at {100 * result.trunk.height_m:.0f} cm "
        f"({quality.trunk_estimator}, arc {result.trunk.arc_coverage_deg:.0f} deg)\nprimary branches {traits.branch_count}{bound}\n"
        f"height {traits.tree_height_m:.2f} m{bound}\n{quality.status}"
    )


class SkeletonChecker:
    """A cloud and an extraction configuration, re-extracted whenever a threshold changes.

    Parameters
    ----------
    points_m : ndarray, shape (N, 3)
        The tree cloud in metres (any frame; see ``config.preprocess.up_axis``).
    config : ExtractionConfig
    view : CameraView, optional
        The camera's view of a single-view capture (silhouette trunk, strays, truncation).
    window_size : (int, int)
        Size of the rendered view.
    """

    def __init__(
        self,
        points_m: np.ndarray,
        *,
        config: ExtractionConfig = ExtractionConfig(),
        view=None,
        window_size: tuple[int, int] = (700, 800),
    ):
        self.points_m = np.asarray(points_m, dtype=np.float64)
        self.config = config
        self.view = view
        self.window_size = window_size
        self.message = ""
        self.result = extract_traits(self.points_m, config=config, view=view)

    def update(self, option: str, value) -> ExtractionResult:
        """Set one threshold (a dotted :class:`ExtractionConfig` field) and extract again.

        A value the extraction cannot work with leaves the previous result in place and puts
        the reason in :attr:`message`.
        """
        config = self.config.with_values({option: value})
        try:
            self.result = extract_traits(self.points_m, config=config, view=self.view)
        except DatrInputError as error:
            self.message = f"{option} = {value}: {error}"
            return self.result
        self.config, self.message = config, ""
        return self.result

    def handle_change(self, option: str, change: dict) -> ExtractionResult:
        """The ipywidgets ``observe`` handler of the slider of ``option`` (``change["new"]`` is the value)."""
        return self.update(option, change["new"])

    def render(self) -> np.ndarray:
        """The current result rendered off screen, RGB uint8 (height, width, 3)."""
        from datr_tools.viz.common import offscreen_plotter, render_and_close

        return render_and_close(skeleton_plotter(self.result, plotter=offscreen_plotter(window_size=self.window_size)))

    def png(self) -> bytes:
        """:meth:`render` as PNG bytes (what the image widget shows)."""
        from datr_tools.viz.controls import png_bytes

        return png_bytes(self.render())

    def summary_html(self) -> str:
        """The traits, the quality notes, the primary branches and any message as HTML."""
        traits = self.result.traits
        rows = "".join(
            f"<tr><td>{b.branch_id}</td><td>{b.height_cm:.0f}</td><td>{b.length_cm:.0f}</td>"
            f"<td>{b.basal_diameter_mm:.0f}</td><td>{b.crotch_angle_deg:.0f}</td></tr>"
            for b in traits.branches
            if b.counted
        )
        message = f"<p style='color:#b00'>not applied: {html.escape(self.message)}</p>" if self.message else ""
        notes = quality_notes(self.result)
        quality = (
            (
                "<p style='color:#a60'><b>check before use:</b></p><ul style='color:#a60'>"
                + "".join(f"<li>{html.escape(n)}</li>" for n in notes)
                + "</ul>"
            )
            if notes
            else "<p style='color:#070'>no quality warnings</p>"
        )
        return (
            f"{message}<p><b>{html.escape(summary_text(self.result)).replace(chr(10), '<br>')}</b></p>{quality}"
            "<table><tr><th>branch</th><th>height (cm)</th><th>length (cm)</th><th>diameter (mm)</th><th>crotch angle (deg)</th></tr>"
            f"{rows}</table>"
        )

    def refresh(self, option: str, change: dict) -> None:
        """What a slider does: say "updating…", extract again, redraw the view and the traits."""
        label = SLIDER_HELP.get(option, (option,))[0]
        with self._status.updating(f"{label} = {change['new']:.3g}", busy=(self._view.box, self._summary)):
            self.handle_change(option, change)
            if self.message:
                self._status.show("not applied", self.message)
            self._view.refresh()
            self._summary.value = self.summary_html()

    def widget(self, options: dict = SLIDERS, *, live: bool | None = None):
        """Sliders for ``options`` (dotted name -> (min, max, step)) grouped by stage, an
        "updating…" status, the 3D view (live where views are live) and the traits."""
        import ipywidgets as widgets

        from datr_tools.viz.controls import Status, View3D, grouped_sliders, labelled_slider

        self._status = Status()
        self._view = View3D(
            lambda plotter: skeleton_plotter(self.result, plotter=plotter, window_size=self.window_size, text=False),
            window_size=self.window_size,
            live=live,
            width="58%",
        )
        self._summary = widgets.HTML(self.summary_html(), layout=widgets.Layout(width="40%"))
        sliders = []
        for option, (low, high, step) in options.items():
            part, _, key = option.partition(".")
            label, tooltip = SLIDER_HELP.get(option, (key, option))
            sliders.append(
                labelled_slider(
                    option,
                    float(getattr(getattr(self.config, part), key)),
                    low,
                    high,
                    step,
                    label=label,
                    tooltip=f"{tooltip} [{option}]",
                    on_change=self.refresh,
                )
            )
        self.sliders = sliders
        box = widgets.VBox(
            [
                self._status.style,
                grouped_sliders(sliders, STAGE_TITLES),
                self._status.widget,
                widgets.HBox([self._view.box, self._summary]),
            ]
        )
        box.add_class("datr-skeleton-checker")
        return box
