"""Helpers shared by every view: one colour convention, live or static 3D views, output files.

**Colours.** :data:`COLOURS` is the one colour convention of the notebooks, the checkers and the
figures: the trunk red, each primary branch its own colour (:func:`branch_palette`), higher
orders grey; pixels or points a mask keeps green and those it drops magenta (distinguishable
for the common red-green colour blindness); measured points blue and generated ones orange;
the ground truth dark grey. Depth is drawn with :data:`DEPTH_CMAP`, uncertainty with
:data:`UNCERTAINTY_CMAP`, always with a colour bar in metres.

**Live or static 3D.** :func:`view_mode` decides once per call: ``"live"`` — an interactive
trame view in JupyterLab or VS Code (pyvista's own notebook mode, which renders in the kernel
and streams the picture to the browser) — when the code runs in a Jupyter kernel that a
notebook front end shows (:func:`notebook_front_end`) and pyvista's trame backend imports;
``"static"`` — a rendered picture — in plain Python, in a kernel nobody watches (nbmake,
nbclient), with ``PYVISTA_OFF_SCREEN=true`` (what ``make test`` sets), with
``DATR_STATIC_VIEWS=1``, or when trame is not installed. :func:`new_plotter` and
:func:`show_plotter` follow it; :func:`offscreen_plotter` always renders off screen (the
checkers' pictures).
"""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from pathlib import Path

import numpy as np

# VTK tries X first and warns when there is none; EGL renders off screen everywhere we run.
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista as pv

from datr_tools.colours import COLOUR_MEANINGS, COLOURS, hex_colour  # noqa: F401  (the convention, re-exported)

DEPTH_CMAP = "turbo"  # near blue, far red
UNCERTAINTY_CMAP = "viridis"  # low dark, high yellow
# Primary branches: a qualitative palette without red (the trunk), green/magenta (the mask) or grey.
_BRANCH_PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (148, 103, 189),
    (23, 190, 207),
    (188, 189, 34),
    (140, 86, 75),
    (0, 70, 140),
    (230, 170, 60),
    (90, 50, 170),
    (0, 150, 140),
    (120, 170, 240),
    (180, 120, 40),
    (60, 200, 200),
    (150, 150, 60),
)


def colour(name: str, *, unit: bool = False) -> tuple:
    """The RGB colour of ``name`` in :data:`COLOURS`; ``unit=True`` gives floats in 0-1 (matplotlib)."""
    rgb = COLOURS[name]
    return tuple(c / 255 for c in rgb) if unit else rgb


def branch_palette(branch_ids, *, trunk_id: int = 0) -> dict[int, tuple[int, int, int]]:
    """A distinct RGB colour per primary branch id (in id order), the trunk :data:`COLOURS` red."""
    colours = {}
    for k, branch in enumerate(sorted(int(b) for b in branch_ids if int(b) != trunk_id)):
        colours[branch] = _BRANCH_PALETTE[k % len(_BRANCH_PALETTE)]
    colours[trunk_id] = COLOURS["trunk"]
    return colours


# --- live or static 3D views -----------------------------------------------------------------
def _truthy(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() in ("1", "true", "yes", "on")


def in_jupyter_kernel() -> bool:
    """True inside a running Jupyter (IPython) kernel, which is what JupyterLab, VS Code and nbmake start."""
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


def notebook_front_end() -> str | None:
    """The notebook front end this kernel serves, or None when nothing shows its outputs live.

    A kernel started by a Jupyter server (JupyterLab, Notebook, JupyterHub) has the notebook's
    path in ``JPY_SESSION_NAME``; VS Code puts ``__vsc_ipynb_file__`` into the kernel's namespace.
    A kernel that nbmake, nbclient or papermill run has neither: its outputs are only saved.
    ``DATR_LIVE_VIEWS=1`` declares a front end these checks do not know.
    """
    if _truthy("DATR_LIVE_VIEWS"):
        return "declared by DATR_LIVE_VIEWS"
    if os.environ.get("JPY_SESSION_NAME"):
        return "Jupyter server"
    try:
        from IPython import get_ipython

        shell = get_ipython()
    except ImportError:
        shell = None
    if shell is not None and "__vsc_ipynb_file__" in getattr(shell, "user_ns", {}):
        return "VS Code"
    return None


def trame_available() -> bool:
    """True when pyvista's trame notebook backend (``pip install "pyvista[jupyter]"``) imports."""
    try:
        import anywidget  # noqa: F401
        import trame_pyvista.jupyter  # noqa: F401
    except ImportError:
        return False
    return True


def view_mode() -> tuple[str, str]:
    """``("live", why)`` or ``("static", why)``: how 3D views are shown here (see the module docstring)."""
    if _truthy("PYVISTA_OFF_SCREEN"):
        return "static", "PYVISTA_OFF_SCREEN is set (no front end, e.g. make test)"
    if _truthy("DATR_STATIC_VIEWS"):
        return "static", "DATR_STATIC_VIEWS is set"
    if not in_jupyter_kernel():
        return "static", "not running in a Jupyter kernel"
    front_end = notebook_front_end()
    if front_end is None:
        return "static", "no notebook front end (a kernel run by nbmake or nbclient; DATR_LIVE_VIEWS=1 declares one)"
    if not trame_available():
        return "static", 'trame is not installed (pip install "pyvista[jupyter]" for live views)'
    return "live", f"trame view in {front_end}: drag to turn, scroll to zoom"


def live_views() -> bool:
    """True when :func:`view_mode` is ``"live"``."""
    return view_mode()[0] == "live"


def describe_views() -> str:
    """One line for a notebook's first cell: how its 3D views will be shown, and why.

    Examples
    --------
    Outside a Jupyter kernel (plain Python, ``make test``) views are pictures:

    >>> describe_views()
    '3D views: static pictures (...)'
    """
    mode, why = view_mode()
    return f"3D views: {'live' if mode == 'live' else 'static pictures'} ({why})"


def new_plotter(*, window_size: tuple[int, int] = (900, 700), notebook: bool | None = None) -> pv.Plotter:
    """A plotter for :func:`show_plotter`: a notebook (trame) plotter when views are live, else off screen.

    ``notebook=False`` forces an off-screen plotter; ``True`` asks for a live one, which is
    only given where :func:`view_mode` allows it.
    """
    live = live_views() if notebook is None else bool(notebook) and live_views()
    if not live:
        return offscreen_plotter(window_size=window_size)
    return pv.Plotter(notebook=True, window_size=list(window_size))


def offscreen_plotter(*, window_size: tuple[int, int] = (900, 700)) -> pv.Plotter:
    """A plotter that always renders off screen (for pictures: :func:`render_and_close`)."""
    return pv.Plotter(off_screen=True, notebook=False, window_size=list(window_size))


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
    """The plotter's view for a notebook cell: a live trame widget where views are live, else a picture.

    The live widget comes from pyvista's trame backend in its ``server`` mode (rendered in the
    kernel, streamed to the browser as pictures; drag to turn, scroll to zoom). The picture is a PIL image, which Jupyter shows inline and plain
    Python can save. A plotter made for pictures (off screen) always gives a picture.

    Examples
    --------
    A sphere in the trunk's red, drawn by an off-screen plotter (closed once drawn):

    >>> import numpy as np
    >>> import pyvista as pv
    >>> plotter = offscreen_plotter(window_size=(120, 90))
    >>> _ = plotter.add_mesh(pv.Sphere(), color=COLOURS["trunk"])
    >>> picture = show_plotter(plotter)
    >>> type(picture).__name__, picture.size
    ('Image', (120, 90))
    >>> red = np.asarray(picture)[..., 0].astype(int) - np.asarray(picture)[..., 1]
    >>> bool((red > 100).sum() > 100)
    True
    """
    if getattr(plotter, "notebook", False) and live_views():
        _skip_vtk_wasm_download()
        with contextlib.redirect_stdout(io.StringIO()):  # trame-vtklocal announces the folder
            # "server": rendered in the kernel, pictures streamed to the browser (no geometry is
            # shipped: big clouds stay light, and no WebGL is needed in the browser)
            return plotter.show(jupyter_backend="server", return_viewer=True)
    from PIL import Image

    return Image.fromarray(render_and_close(plotter))


def _skip_vtk_wasm_download() -> None:
    """Point trame-vtklocal (installed with pyvista's trame backend, unused by these views) at an
    empty WebAssembly folder, so that the first live view does not try to download VTK.wasm
    (tens of MB; an offline machine logs a failed download into the notebook). A user's own
    ``VTK_WASM_DIR_OVERRIDE`` is kept."""
    if "VTK_WASM_DIR_OVERRIDE" not in os.environ:
        folder = Path(tempfile.gettempdir()) / "datr-tools-no-vtk-wasm"
        folder.mkdir(exist_ok=True)
        os.environ["VTK_WASM_DIR_OVERRIDE"] = str(folder)


def add_scale_bar(plotter: pv.Plotter, *, label: str = "m") -> None:
    """Labelled x/y/z axes in metres around what the plotter shows (a scale for 3D views)."""
    plotter.show_grid(  # type: ignore[call-arg]  # pyvista wraps the method
        xtitle=f"x ({label})", ytitle=f"y ({label})", ztitle=f"z, up ({label})", font_size=8, color="grey"
    )


# --- files the notebooks write ---------------------------------------------------------------
def outputs_dir(name: str = "", *, root: str | Path | None = None) -> Path:
    """``notebooks/outputs/<name>`` (created): where the notebooks write what a participant keeps.

    ``root`` defaults to the ``outputs`` folder beside the running notebook (a notebook's working
    directory is its own folder in JupyterLab, VS Code and nbmake); ``DATR_OUTPUTS`` overrides it.

    Examples
    --------
    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as root:
    ...     folder = outputs_dir("03_scale", root=root)
    ...     print(folder.name, folder.is_dir(), folder.parent == Path(root).resolve())
    03_scale True True
    """
    base = Path(root) if root is not None else Path(os.environ.get("DATR_OUTPUTS", "outputs"))
    folder = (base / name) if name else base
    folder.mkdir(parents=True, exist_ok=True)
    return folder.resolve()


def file_link(path: str | Path, text: str | None = None):
    """A link to ``path`` for a notebook (opens the file in JupyterLab); plain text outside Jupyter.

    Examples
    --------
    Outside a Jupyter kernel, the text and the file's absolute path:

    >>> print(file_link("outputs/04_traits/traits.xlsx", "the trait tables"))
    the trait tables: ...outputs/04_traits/traits.xlsx
    """
    path = Path(path)
    if not in_jupyter_kernel():
        return f"{text or path.name}: {path.resolve()}"
    from IPython.display import HTML

    try:
        relative = os.path.relpath(path.resolve(), Path.cwd())
    except ValueError:
        relative = str(path.resolve())
    label = text or path.name
    return HTML(
        f'<p>{label}: <a href="{relative}" target="_blank">{relative}</a> '
        f'<span style="color:#666">({path.resolve()})</span></p>'
    )
