"""The notebooks without pyvista's trame backend: they must still run and show every 3D view
as a picture.

Each notebook runs in a Jupyter kernel (nbclient, as nbmake does) whose Python cannot import
trame, anywidget or wslink (tests/browser/without_trame/sitecustomize.py raises the
ModuleNotFoundError a missing package raises). That exercises the real fallback, from the
failed import in :func:`datr_tools.viz.common.trame_available` on, rather than a switch that
pretends; and nothing forces static views (PYVISTA_OFF_SCREEN is removed from the kernel's
environment, and the kernel is given the ``JPY_SESSION_NAME`` a Jupyter server gives its kernels),
so the pictures are there only because trame is missing.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from .lab import CHECKER_WIDGET, REPO, VIEW_CALL, lab_environment

# The notebooks that show 3D views (a notebook without any has nothing to fall back on; it
# runs in the browser test)
NOTEBOOKS = [
    path
    for path in sorted((REPO / "notebooks").glob("*.ipynb"))
    if re.search(f"{VIEW_CALL}|{CHECKER_WIDGET}", path.read_text())
]
WITHOUT_TRAME = Path(__file__).with_name("without_trame")
PROBE = (
    "import importlib\n"
    "try:\n    importlib.import_module('trame_pyvista.jupyter')\n    print('trame importable')\n"
    "except ImportError:\n    print('trame missing')\n"
    "from datr_tools.viz.common import view_mode\nprint(*view_mode(), sep='\\n')"
)


def _run(notebook: Path, folder: Path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(notebook, as_version=4)
    nb.cells.insert(0, nbformat.v4.new_code_cell(PROBE))
    env = lab_environment((str(WITHOUT_TRAME),))
    env["DATR_OUTPUTS"] = str(folder / "outputs")
    # as JupyterLab gives its kernels: a front end is there, so only the missing trame can make the views static
    env["JPY_SESSION_NAME"] = str(notebook)
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(notebook.parent)}}
    )
    client.execute(env=env)  # starts the kernel with this environment, shuts it down after the last cell
    return nb


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_shows_pictures_without_trame(notebook, tmp_path):
    nb = _run(notebook, tmp_path)
    probe = "".join(o.get("text", "") for o in nb.cells[0].outputs)
    lines = probe.splitlines()
    assert lines[:2] == ["trame missing", "static"] and "trame is not installed" in lines[2], probe
    for index, cell in enumerate(nb.cells[1:], 1):
        if cell.cell_type != "code":
            continue
        for output in cell.outputs:
            assert output.output_type != "error", f"cell {index}: {output.get('ename')}: {output.get('evalue')}"
            if output.output_type == "stream" and output.name == "stderr":
                assert not re.search(r"Error|Traceback|Warning", output.text), (
                    f"cell {index} wrote to stderr: {output.text[:300]}"
                )
        source = cell.source
        views = len(re.findall(VIEW_CALL, source)) + len(re.findall(CHECKER_WIDGET, source))
        if not views:
            continue
        pictures = [
            o
            for o in cell.outputs
            if o.output_type in ("display_data", "execute_result") and "image/png" in o.get("data", {})
        ]
        widgets = [o for o in cell.outputs if "application/vnd.jupyter.widget-view+json" in o.get("data", {})]
        if re.search(VIEW_CALL, source):
            assert pictures, (
                f"cell {index} shows a 3D view but no picture: {[list(o.get('data', {})) for o in cell.outputs]}"
            )
        else:  # a checker: an ipywidgets box whose 3D panel is a static image
            assert widgets, f"cell {index}: the checker gave no widget"
    state = nb.metadata.get("widgets", {}).get("application/vnd.jupyter.widget-state+json", {}).get("state", {})
    models = {model["model_name"] for model in state.values()}
    assert "AnyModel" not in models  # no trame view anywhere
    if any(".widget(" in c.source and "hecker" in c.source for c in nb.cells):
        panels = [m for m in state.values() if "datr-view3d" in m["state"].get("_dom_classes", [])]
        assert panels and all("datr-static" in m["state"]["_dom_classes"] for m in panels), (
            "a checker's 3D panel is not a picture"
        )
