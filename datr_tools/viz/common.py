"""Helpers shared by the 3D views: off-screen plotters and a display that works without a screen."""

from __future__ import annotations

import os

import numpy as np

# VTK tries X first and warns when there is none; EGL renders off screen everywhere we run.
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista as pv


def has_display() -> bool:
    """True when a live (interactive) 3D view can be shown: a screen, or a Jupyter trame backend."""
    if os.environ.get("PYVISTA_OFF_SCREEN", "").lower() in ("1", "true", "yes"):
        return False
    return bool(os.environ.get("DISPLAY")) or _trame_available()


def _trame_available() -> bool:
    try:
        import trame_vtk  # noqa: F401
    except ImportError:
        return False
    return True


def new_plotter(*, window_size: tuple[int, int] = (900, 700), notebook: bool | None = None) -> pv.Plotter:
    """A plotter that renders off screen when there is no display."""
    off_screen = not has_display()
    return pv.Plotter(off_screen=off_screen, window_size=list(window_size), notebook=bool(notebook) and not off_screen)


def screenshot(plotter: pv.Plotter) -> np.ndarray:
    """The rendered view as an RGB uint8 image, shape (height, width, 3)."""
    return np.asarray(plotter.screenshot(return_img=True))


def render_and_close(plotter: pv.Plotter) -> np.ndarray:
    """:func:`screenshot` of a plotter that is no longer needed; the plotter is closed even on error."""
    try:
        return screenshot(plotter)
    finally:
        plotter.close()


def show_plotter(plotter: pv.Plotter):
    """Show a plotter live where possible; otherwise return a static screenshot for the notebook.

    In Jupyter with trame installed the view is interactive; headless (tests, CI) the rendered
    image is returned as a PIL image, which Jupyter displays inline.
    """
    if has_display():
        return plotter.show(jupyter_backend="trame" if _trame_available() else None)
    from PIL import Image

    return Image.fromarray(render_and_close(plotter))
