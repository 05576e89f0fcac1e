"""The wheel works outside the checkout: built here, installed in a fresh virtual environment,
and `datr run` on the field frame with the default settings (shipped weights from the package).

The environment takes the pinned dependencies from whatever Python runs the tests — the system,
a virtual environment or a conda environment (CI is offline): a ``.pth`` file lists that
interpreter's site-packages after the environment's own, which holds ``datr_tools`` from the
wheel. (``--system-site-packages`` would expose the base interpreter's packages, not an active
virtual environment's.)"""

import csv
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHIPPED = (
    "datr_tools/data/mmrecon/mm-recon/model.pt",
    "datr_tools/data/mmrecon/mm-recon/config.json",
    "datr_tools/data/mmrecon/rgb-only/model.pt",
    "datr_tools/data/segmenter/segmenter.pt",
    "datr_tools/data/segmenter/segmenter.json",
    "datr_tools/data/segmenter/MODEL_CARD.md",
    "datr_tools/data/seeds/tree1.json",
    "datr_tools/data/ATTRIBUTION.md",
    "datr_tools/data/mmrecon/MODEL_CARD.md",
    "datr_tools/data/crown/library.npz",
    "datr_tools/data/crown/model.pt",
    "datr_tools/data/crown/config.json",
    "datr_tools/data/crown/train_log.jsonl",
    "datr_tools/data/crown/MODEL_CARD.md",
)


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    root = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(root / "dist"),
            str(REPO),
        ],
        check=True,
        cwd=root,
    )
    wheel = next((root / "dist").glob("datr_tools-*.whl"))
    subprocess.run([sys.executable, "-m", "venv", str(root / "venv")], check=True)
    python = root / "venv" / "bin" / "python"
    venv_site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    ours = [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages") and Path(p).is_dir()]
    (Path(venv_site) / "_test_dependencies.pth").write_text("\n".join(ours) + "\n")
    subprocess.run(
        # --ignore-installed: a datr_tools installed where the dependencies are (an editable
        # checkout) must not stand in for the wheel
        [str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--ignore-installed", str(wheel)],
        check=True,
        cwd=root,
    )
    return root, wheel


def _outside_env() -> dict:
    env = {key: value for key, value in os.environ.items() if key not in ("PYTHONPATH", "DATR_SAMPLE_DATA")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def test_the_wheel_ships_the_weights_and_seeds(installed):
    _, wheel = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    assert [name for name in SHIPPED if name not in names] == []


def test_datr_run_from_the_installed_wheel_on_the_field_frame(installed):
    root, _ = installed
    python = root / "venv" / "bin" / "python"
    where = subprocess.run(
        [str(python), "-c", "import datr_tools; print(datr_tools.__file__)"],
        check=True,
        cwd=root,
        capture_output=True,
        text=True,
        env=_outside_env(),
    ).stdout.strip()
    assert where.startswith(str(root / "venv")), where
    frames = root / "frames" / "field_tree"
    shutil.copytree(REPO / "sample_data" / "field_tree", frames)
    done = subprocess.run(
        [str(root / "venv" / "bin" / "datr"), "run", str(frames), "--out", str(root / "out"), "--no-progress"],
        cwd=root,
        capture_output=True,
        text=True,
        env=_outside_env(),
        timeout=900,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    with (root / "out" / "traits.csv").open() as table:
        rows = list(csv.DictReader(table))
    assert len(rows) == 1 and not rows[0]["status"].startswith("failed")
    assert float(rows[0]["trunk_diameter_cm"]) > 0
