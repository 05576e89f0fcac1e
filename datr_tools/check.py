"""The pre-workshop check: ``python -m datr_tools.check`` says on one screen whether this laptop
is ready for the workshop's notebooks.

It checks the Python version, the packages the notebooks import, the shipped model weights,
the sample data, a folder the notebooks can write to, JupyterLab and the live 3D views, and
then masks and measures the real field frame once (the workshop's slowest kind of step), timed.
Exit status 0 when ready, 1 when something must be fixed first (each line says what to do).
``--quick`` leaves out the timed run.
"""

from __future__ import annotations

import argparse
import importlib
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

# (import name, what it is for, pip name)
PACKAGES = (
    ("numpy", "arrays", "numpy"),
    ("torch", "the models (MM-Recon, the mask segmenter)", "torch"),
    ("open3d", "point clouds", "open3d"),
    ("pyvista", "3D views", "pyvista"),
    ("trimesh", "meshes", "trimesh"),
    ("cv2", "images", "opencv-python-headless"),
    ("pandas", "tables", "pandas"),
    ("openpyxl", "spreadsheets", "openpyxl"),
    ("ipywidgets", "the checkers' sliders", "ipywidgets"),
    ("jupyterlab", "the notebooks", "jupyterlab"),
    ("distributed", "notebook 05's parallel run", "distributed"),
)
SLOW_STEP_LIMIT_S = 180.0  # one field tree masked and measured; the notebooks' slowest cells are of this kind


def _package(name: str, purpose: str, pip_name: str) -> tuple[bool, str]:
    try:
        module = importlib.import_module(name)
    except Exception as error:  # a broken install raises more than ImportError
        return False, f"{purpose}: missing ({type(error).__name__}); pip install {pip_name}"
    return True, f"{purpose}: {getattr(module, '__version__', 'installed')}"


def _python() -> tuple[bool, str]:
    ok = sys.version_info >= (3, 10)
    return ok, f"Python {platform.python_version()}" + ("" if ok else " (3.10 or newer needed)")


def _weights() -> tuple[bool, str]:
    from datr_tools.data import packaged_path

    needed = [packaged_path("segmenter", "segmenter.pt"), packaged_path("mmrecon", "mm-recon")]
    missing = [str(path) for path in needed if not path.exists()]
    return not missing, "model weights shipped" if not missing else f"missing: {', '.join(missing)}"


def _sample_data() -> tuple[bool, str]:
    from datr_tools.sample_data import sample_path

    try:
        needed = [sample_path("field_tree", "point", "frame_00001.ply"), sample_path("synth", "r2s_4_0000")]
    except Exception as error:
        return False, f"sample data not found ({error}); run from a checkout of DATR Tools"
    missing = [str(path) for path in needed if not path.exists()]
    if missing:
        return False, f"missing: {', '.join(missing)}"
    return True, f"sample data in {needed[1].parent.parent}"


def _writable() -> tuple[bool, str]:
    free_gb = shutil.disk_usage(tempfile.gettempdir()).free / 1e9
    try:
        with tempfile.NamedTemporaryFile(dir=Path.cwd()):
            pass
    except OSError as error:
        return False, f"cannot write here ({error}); start JupyterLab in a folder of your own"
    return free_gb >= 1.0, f"this folder is writable; {free_gb:.1f} GB free" + (
        "" if free_gb >= 1 else " (1 GB needed)"
    )


def _views() -> tuple[bool, str]:
    from datr_tools.viz.common import describe_views, trame_available

    # pictures instead of live views are a warning, not a failure: the notebooks still run
    text = describe_views()
    return True, text + ("" if trame_available() else " — pip install 'pyvista[jupyter]' for live views")


def _field_run() -> tuple[bool, str]:
    import datr_tools.workshop as dt
    from datr_tools.pipeline import PipelineConfig

    start = time.perf_counter()
    result = dt.measure(dt.open_frames(quiet=True).open(0), config=PipelineConfig(method="zed-single"))
    seconds = time.perf_counter() - start
    if result.extraction is None:
        return False, f"the field frame could not be measured: {result.status}"
    trunk = result.extraction.traits.trunk_diameter_cm
    ok = seconds <= SLOW_STEP_LIMIT_S
    note = "" if ok else f" (over {SLOW_STEP_LIMIT_S:.0f} s: close other programs; the workshop will be slow)"
    return ok, f"field frame masked and measured in {seconds:.0f} s (trunk {trunk:.2f} cm){note}"


def checks(*, quick: bool = False) -> list[tuple[str, Callable[[], tuple[bool, str]]]]:
    """The checks in order, as (name, function returning (passed, one line))."""
    found: list[tuple[str, Callable[[], tuple[bool, str]]]] = [("python", _python)]
    found += [(name, partial(_package, name, purpose, pip)) for name, purpose, pip in PACKAGES]
    found += [("weights", _weights), ("sample data", _sample_data), ("disk", _writable), ("3D views", _views)]
    if not quick:
        found.append(("a tree", _field_run))
    return found


def run_checks(*, quick: bool = False, out=print) -> bool:
    """Run every check, print one line each and the verdict; True when the laptop is ready."""
    out(f"DATR Tools pre-workshop check ({platform.system()} {platform.machine()}, {sys.executable})")
    failed = []
    for name, check in checks(quick=quick):
        try:
            ok, line = check()
        except Exception as error:
            ok, line = False, f"{type(error).__name__}: {error}"
        out(f"  [{'ok' if ok else 'FAIL'}] {name:12s} {line}")
        if not ok:
            failed.append(name)
    out("READY for the workshop" if not failed else f"NOT READY: fix {', '.join(failed)} (see the lines above)")
    return not failed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m datr_tools.check", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="leave out the timed run of the field frame")
    args = parser.parse_args(argv)
    return 0 if run_checks(quick=args.quick) else 1


if __name__ == "__main__":
    sys.exit(main())
