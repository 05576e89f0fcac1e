"""The pieces the checkers are built of: labelled sliders grouped by stage, an "updating…" status
and a 3D panel that is a live trame view where views are live and a picture elsewhere.

Everything here is plain ipywidgets; handlers stay plain methods of the checkers, so that tests
drive them without a screen.
"""

from __future__ import annotations

import html
import time
from collections.abc import Callable
from contextlib import contextmanager

# Shown while a checker recomputes: the dimmed views and the status line say it is busy.
BUSY_CLASS = "datr-busy"
_BUSY_STYLE = f"<style>.{BUSY_CLASS} {{ opacity: 0.45; transition: opacity 0.2s; }}</style>"
UPDATING = "updating\u2026"
READY = "up to date"


class Status:
    """A one-line status of a checker: ``up to date``, ``updating…`` or what went wrong.

    :meth:`updating` wraps a recomputation: the line says ``updating… <what>`` and the busy
    widgets are dimmed until it is done. ``history`` keeps every state shown (tests read it).
    """

    def __init__(self):
        import ipywidgets as widgets

        self.widget = widgets.HTML(self._html(READY, ""), layout=widgets.Layout(width="100%"))
        self.widget.add_class("datr-status")
        self.style = widgets.HTML(_BUSY_STYLE)
        self.state = READY
        self.history: list[str] = [READY]

    @staticmethod
    def _html(state: str, detail: str) -> str:
        colour = {"updating": "#a60", "up to date": "#070"}.get(state.split("\u2026")[0], "#b00")
        icon = "\u23f3" if state == UPDATING else ("\u2714" if state == READY else "\u26a0")
        return (
            f"<div style='font-weight:bold;color:{colour}' data-state='{html.escape(state)}'>{icon} {html.escape(state)}"
            f"<span style='font-weight:normal;color:#444'> {html.escape(detail)}</span></div>"
        )

    def show(self, state: str, detail: str = "") -> None:
        self.state = state
        self.history.append(state)
        self.widget.value = self._html(state, detail)

    @contextmanager
    def updating(self, what: str, busy: tuple = ()):
        """Show ``updating… what`` and dim ``busy`` while the body runs; then ``up to date (N s)``."""
        self.show(UPDATING, what)
        for widget in busy:
            widget.add_class(BUSY_CLASS)
        start = time.perf_counter()
        try:
            yield self
        finally:
            for widget in busy:
                widget.remove_class(BUSY_CLASS)
        if self.state == UPDATING:
            self.show(READY, f"({what}; {time.perf_counter() - start:.1f} s)")


def labelled_slider(
    option: str,
    value: float,
    low: float,
    high: float,
    step: float,
    *,
    label: str,
    tooltip: str,
    on_change: Callable[[str, dict], None],
):
    """A float slider with a human label and a tooltip that calls ``on_change(option, change)``.

    The slider carries the CSS classes ``datr-slider`` and ``datr-option-<option>`` (dots as
    dashes), so that a browser test can find it.
    """
    import ipywidgets as widgets

    slider = widgets.FloatSlider(
        value=float(value),
        min=low,
        max=high,
        step=step,
        description=label,
        tooltip=tooltip,
        continuous_update=False,
        readout_format=".3g",
        style={"description_width": "19em"},
        layout=widgets.Layout(width="98%"),
    )
    slider.option = option
    slider.add_class("datr-slider")
    slider.add_class("datr-option-" + option.replace(".", "-").replace("_", "-"))
    slider.observe(lambda change: on_change(option, change), names="value")
    return slider


def grouped_sliders(sliders: list, titles: dict[str, str], *, columns: int = 2):
    """Sliders under a heading per stage (the option's first dotted part), ``columns`` per row."""
    import ipywidgets as widgets

    groups: dict[str, list] = {}
    for slider in sliders:
        groups.setdefault(slider.option.partition(".")[0], []).append(slider)
    rows = []
    for group, members in groups.items():
        rows.append(widgets.HTML(f"<b>{html.escape(titles.get(group, group))}</b>"))
        for i in range(0, len(members), columns):
            row = members[i : i + columns]
            rows.append(widgets.HBox(row, layout=widgets.Layout(width="100%")))
            for slider in row:
                slider.layout.width = f"{98 // columns}%"
    return widgets.VBox(rows, layout=widgets.Layout(width="100%"))


class View3D:
    """The 3D panel of a checker: a live trame view of one plotter where views are live, else a
    picture re-rendered off screen. ``draw(plotter)`` fills a plotter; :meth:`refresh` redraws.

    Parameters
    ----------
    draw : callable
        ``draw(plotter_or_None) -> plotter``: draws the current state into the given plotter
        (cleared first), or into a new one when given None.
    window_size : (int, int)
    live : bool, optional
        Default: :func:`datr_tools.viz.common.live_views`.
    """

    def __init__(self, draw: Callable, *, window_size: tuple[int, int], live: bool | None = None, width: str = "50%"):
        import ipywidgets as widgets

        from datr_tools.viz.common import live_views, new_plotter, show_plotter

        self.draw = draw
        self.window_size = window_size
        self.live = live_views() if live is None else live
        if self.live:
            self.plotter = draw(new_plotter(window_size=window_size, notebook=True))
            self.widget = show_plotter(self.plotter)
            self.widget.layout.width = "100%"  # fill the panel (the view keeps its aspect ratio)
            self._box = widgets.Box([self.widget], layout=widgets.Layout(width=width))
        else:
            self.plotter = None
            self.widget = widgets.Image(value=self.png(), format="png", layout=widgets.Layout(width="100%"))
            self._box = widgets.Box([self.widget], layout=widgets.Layout(width=width))
        self._box.add_class("datr-view3d")
        self._box.add_class("datr-live" if self.live else "datr-static")

    @property
    def box(self):
        return self._box

    def png(self) -> bytes:
        """The current state rendered off screen, as PNG bytes."""
        from datr_tools.viz.common import offscreen_plotter, render_and_close

        return png_bytes(render_and_close(self.draw(offscreen_plotter(window_size=self.window_size))))

    def refresh(self) -> None:
        """Redraw the current state (keeping a live view's camera where the user turned it)."""
        if not self.live:
            self.widget.value = self.png()
            return
        camera = self.plotter.camera_position
        self.draw(self.plotter)
        self.plotter.camera_position = camera
        self.widget.viewer.update()


def png_bytes(image) -> bytes:
    """An RGB uint8 image as PNG bytes (what an image widget shows)."""
    import cv2
    import numpy as np

    ok, data = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return data.tobytes()


# A browser-side image that reports where it was clicked, in the image's own pixels (anywidget).
_CLICK_IMAGE_ESM = """
function render({ model, el }) {
  const img = document.createElement("img");
  img.style.width = "100%";
  img.style.cursor = "crosshair";
  img.className = "datr-click-image";
  const show = () => { img.src = "data:image/png;base64," + model.get("png"); };
  show();
  model.on("change:png", show);
  img.addEventListener("click", (event) => {
    const box = img.getBoundingClientRect();
    const x = Math.floor((event.clientX - box.left) * img.naturalWidth / box.width);
    const y = Math.floor((event.clientY - box.top) * img.naturalHeight / box.height);
    const count = (model.get("click").count || 0) + 1;
    model.set("click", { x: x, y: y, shift: event.shiftKey, count: count });
    model.save_changes();
  });
  el.appendChild(img);
}
export default { render };
"""


def click_image(png: bytes, on_click: Callable[[int, int, bool], None]):
    """An image widget that calls ``on_click(x, y, shift)`` with the clicked pixel of the image
    ((x, y) = (column, row) of the PNG's own pixels; ``shift`` when Shift was held). Needs
    anywidget (installed with ``pyvista[jupyter]``); None without it, for the caller's fallback.

    The widget's ``png`` trait (base64 text) sets the picture: :func:`set_click_image`.
    """
    try:
        import anywidget
        import traitlets
    except ImportError:
        return None

    class ClickImage(anywidget.AnyWidget):
        _esm = _CLICK_IMAGE_ESM
        png = traitlets.Unicode("").tag(sync=True)
        click = traitlets.Dict({}).tag(sync=True)

    widget = ClickImage()
    set_click_image(widget, png)
    widget.observe(
        lambda change: on_click(int(change["new"]["x"]), int(change["new"]["y"]), bool(change["new"].get("shift"))),
        names="click",
    )
    widget.add_class("datr-click")
    return widget


def set_click_image(widget, png: bytes) -> None:
    """Show PNG bytes in a :func:`click_image` widget."""
    import base64

    widget.png = base64.b64encode(png).decode("ascii")
