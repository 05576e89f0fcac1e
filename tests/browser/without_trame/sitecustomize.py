"""Python as if ``pyvista[jupyter]`` were not installed: importing trame, its pyvista backend,
anywidget or wslink raises ModuleNotFoundError, as on a machine without them.

Put this folder first on ``PYTHONPATH`` (tests/browser/test_notebooks_static.py does it for the
notebooks' kernels): Python imports ``sitecustomize`` at start-up, before any notebook code.
"""

import sys
from importlib.abc import MetaPathFinder

BLOCKED = ("trame", "anywidget", "wslink")


class _WithoutTrame(MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        if top in BLOCKED or top.startswith("trame_"):
            raise ModuleNotFoundError(f"No module named {name!r} (hidden by tests/browser/without_trame)", name=name)
        return None


sys.meta_path.insert(0, _WithoutTrame())
