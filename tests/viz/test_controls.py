"""The checkers' controls: labelled sliders, the "updating…" status and the 3D panel, without a screen."""

import numpy as np
import pytest

from datr_tools.viz.controls import BUSY_CLASS, READY, UPDATING, Status, View3D, grouped_sliders, labelled_slider


def test_status_says_updating_while_the_body_runs():
    import ipywidgets as widgets

    status, view = Status(), widgets.Image()
    seen = []
    with status.updating("margin = 0.2", busy=(view,)):
        seen.append((status.state, BUSY_CLASS in view._dom_classes, "margin = 0.2" in status.widget.value))
    assert seen == [(UPDATING, True, True)]
    assert status.state == READY and BUSY_CLASS not in view._dom_classes
    assert status.history == [READY, UPDATING, READY]
    with pytest.raises(RuntimeError), status.updating("bad", busy=(view,)):
        raise RuntimeError("the update failed")
    assert BUSY_CLASS not in view._dom_classes  # never left dimmed


def test_a_message_set_while_updating_stays():
    status = Status()
    with status.updating("x"):
        status.show("not applied", "no tree left")
    assert status.state == "not applied" and "no tree left" in status.widget.value


def test_sliders_call_back_with_their_option_and_are_grouped():
    calls = []
    a = labelled_slider(
        "sky.a", 1.0, 0.0, 2.0, 0.5, label="sky A", tooltip="tip A", on_change=lambda o, c: calls.append((o, c["new"]))
    )
    b = labelled_slider(
        "ground.b",
        0.1,
        0.0,
        1.0,
        0.1,
        label="ground B",
        tooltip="tip B",
        on_change=lambda o, c: calls.append((o, c["new"])),
    )
    a.value = 1.5
    assert calls == [("sky.a", 1.5)]
    assert a.description == "sky A" and a.tooltip == "tip A" and not a.continuous_update
    assert "datr-option-sky-a" in a._dom_classes
    box = grouped_sliders([a, b], {"sky": "The sky", "ground": "The ground"})
    headings = [w.value for w in box.children if hasattr(w, "value") and isinstance(w.value, str)]
    assert headings == ["<b>The sky</b>", "<b>The ground</b>"]


def test_static_view_re_renders_its_picture():
    import pyvista as pv

    state = {"colour": (255, 0, 0)}

    def draw(plotter):
        plotter.clear()
        plotter.add_mesh(pv.Sphere(), color=state["colour"])
        return plotter

    view = View3D(draw, window_size=(80, 60), live=False)
    assert "datr-static" in view.box._dom_classes
    before = view.widget.value
    state["colour"] = (0, 0, 255)
    view.refresh()
    assert view.widget.value != before and view.widget.value[:4] == b"\x89PNG"
    import cv2

    image = cv2.imdecode(np.frombuffer(view.widget.value, np.uint8), cv2.IMREAD_COLOR)  # BGR
    assert (image[..., 0].astype(int) - image[..., 2] > 100).sum() > 50  # now blue
