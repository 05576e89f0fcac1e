"""The interactive skeleton checker: the cloud, its skeleton and the trunk fit, with live thresholds.

:func:`skeleton_plotter` draws one :class:`~datr_tools.traits.extract.ExtractionResult` with
pyvista: the cleaned cloud (grey), the trunk (thick, red), each primary branch in its own
colour and labelled with its branch id, higher orders thin and grey, and the trunk slice (its
points, inliers in yellow) with the fitted circle. :class:`SkeletonChecker` keeps a cloud and an
:class:`~datr_tools.traits.extract.ExtractionConfig`; :meth:`SkeletonChecker.update` re-runs the
extraction with one threshold changed (a plain function a test calls without a screen) and
:meth:`SkeletonChecker.widget` wires it to ipywidgets sliders over a rendered view.
"""

from __future__ import annotations

import html

import numpy as np

from datr_tools.errors import DatrInputError
from datr_tools.skeleton.graph import TRUNK_BRANCH_ID
from datr_tools.traits.extract import ExtractionConfig, ExtractionResult, extract_traits

# The thresholds the checker offers: dotted ExtractionConfig field -> (minimum, maximum, step).
SLIDERS = {
    "skeleton.level_width_cm": (1.0, 5.0, 0.5),
    "skeleton.min_twig_length_cm": (0.5, 10.0, 0.5),
    "skeleton.max_gap_cm": (5.0, 60.0, 5.0),
    "skeleton.junction_margin_cm": (0.0, 10.0, 0.5),
    "traits.min_branch_length_cm": (2.0, 30.0, 1.0),
    "trunk.slice_thickness_cm": (0.5, 5.0, 0.5),
    "preprocess.voxel_size_mm": (2.0, 15.0, 1.0),
}
TRUNK_COLOUR = (220, 30, 30)
HIGHER_ORDER_COLOUR = (120, 120, 120)


def branch_colours(branch_ids) -> dict[int, tuple[int, int, int]]:
    """A distinct RGB colour per branch id (tab20 cycle), the trunk red."""
    import matplotlib

    cmap = matplotlib.colormaps["tab20"]
    colours = {}
    for k, branch in enumerate(sorted(int(b) for b in branch_ids if b != TRUNK_BRANCH_ID)):
        red, green, blue = cmap(k % 20)[:3]
        colours[branch] = (int(255 * red), int(255 * green), int(255 * blue))
    colours[TRUNK_BRANCH_ID] = TRUNK_COLOUR
    return colours


def _polyline_mesh(polylines: list[np.ndarray]):
    import pyvista as pv

    points = np.concatenate(polylines)
    cells, start = [], 0
    for line in polylines:
        cells.append(np.concatenate([[len(line)], start + np.arange(len(line))]))
        start += len(line)
    return pv.PolyData(points, lines=np.concatenate(cells))


def skeleton_plotter(result: ExtractionResult, *, plotter=None, point_size: float = 1.5, labels: bool = True,
                     window_size: tuple[int, int] = (800, 900)):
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
    """
    import pyvista as pv

    from datr_tools.viz.common import new_plotter

    if plotter is None:
        plotter = new_plotter(window_size=window_size)
    else:
        plotter.clear()
    skeleton, trunk = result.skeleton, result.trunk
    plotter.add_mesh(pv.PolyData(np.asarray(result.points_m)), color=(150, 150, 150), point_size=point_size,
                     render_points_as_spheres=False, opacity=0.15)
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
        plotter.add_point_labels(np.array(tips), tip_text, font_size=11, point_size=1, shape_opacity=0.4, always_visible=True)
    slice_points = trunk.centre_m + trunk.slice_xy_m @ trunk.basis
    for chosen, colour, size in ((~trunk.inliers, (60, 60, 255), 4), (trunk.inliers, (255, 210, 0), 5)):
        if chosen.any():
            plotter.add_mesh(pv.PolyData(slice_points[chosen]), color=colour, point_size=max(2.0, size * pixels))
    plotter.add_mesh(_polyline_mesh([trunk.circle_points_m()]), color=(255, 120, 0), line_width=max(2.0, 4 * pixels))
    plotter.add_text(summary_text(result), font_size=9, position="upper_left")
    plotter.view_xz()
    plotter.reset_camera()
    return plotter


def summary_text(result: ExtractionResult) -> str:
    """The main traits of a result in one short text block."""
    traits, quality = result.traits, result.traits.quality
    assert quality is not None  # measured traits carry their quality
    bound = " (lower bound)" if quality.height_truncated else ""
    return (f"trunk {traits.trunk_diameter_cm:.2f} ± {quality.trunk_uncertainty_cm:.2f} cm at {100 * result.trunk.height_m:.0f} cm "
            f"({quality.trunk_estimator}, arc {result.trunk.arc_coverage_deg:.0f} deg)\nprimary branches {traits.branch_count}{bound}\n"
            f"height {traits.tree_height_m:.2f} m{bound}\n{quality.status}")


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

    def __init__(self, points_m: np.ndarray, *, config: ExtractionConfig = ExtractionConfig(), view=None,
                 window_size: tuple[int, int] = (700, 800)):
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
        config = self.config.with_values(**{option: value})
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
        from datr_tools.viz.common import render_and_close

        return render_and_close(skeleton_plotter(self.result, window_size=self.window_size))

    def png(self) -> bytes:
        """:meth:`render` as PNG bytes (what the image widget shows)."""
        import cv2

        ok, data = cv2.imencode(".png", cv2.cvtColor(self.render(), cv2.COLOR_RGB2BGR))
        if not ok:
            raise RuntimeError("PNG encoding of the skeleton view failed")
        return data.tobytes()

    def summary_html(self) -> str:
        """The traits, the primary branches and any message as HTML."""
        traits = self.result.traits
        rows = "".join(f"<tr><td>{b.branch_id}</td><td>{b.height_cm:.0f}</td><td>{b.length_cm:.0f}</td>"
                       f"<td>{b.basal_diameter_mm:.0f}</td><td>{b.crotch_angle_deg:.0f}</td></tr>"
                       for b in traits.branches if b.counted)
        message = f"<p style='color:#b00'>{html.escape(self.message)}</p>" if self.message else ""
        return (f"{message}<p><b>{html.escape(summary_text(self.result)).replace(chr(10), '<br>')}</b></p>"
                "<table><tr><th>branch</th><th>height cm</th><th>length cm</th><th>diameter mm</th><th>crotch deg</th></tr>"
                f"{rows}</table>")

    def widget(self, options: dict = SLIDERS):
        """Sliders for ``options`` (dotted name -> (min, max, step)) over the rendered view and the traits."""
        import ipywidgets as widgets

        image = widgets.Image(value=self.png(), format="png", layout=widgets.Layout(width="60%"))
        summary = widgets.HTML(self.summary_html(), layout=widgets.Layout(width="40%"))
        sliders = []
        for option, (low, high, step) in options.items():
            part, _, key = option.partition(".")
            slider = widgets.FloatSlider(value=float(getattr(getattr(self.config, part), key)), min=low, max=high, step=step,
                                         description=key, continuous_update=False, style={"description_width": "initial"})

            def refresh(change, option=option):
                self.handle_change(option, change)
                image.value = self.png()
                summary.value = self.summary_html()

            slider.observe(refresh, names="value")
            sliders.append(slider)
        return widgets.VBox([widgets.HBox(sliders[:4]), widgets.HBox(sliders[4:]), widgets.HBox([image, summary])])
