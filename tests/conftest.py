"""Shared test set-up: headless rendering, paths to the bundled sample data."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
SAMPLE_DATA = REPO / "sample_data"


@pytest.fixture(scope="session")
def sample_data() -> Path:
    return SAMPLE_DATA


@pytest.fixture(scope="session")
def tiny_synth_trees(tmp_path_factory) -> list[Path]:
    """Two tiny ``datr synth`` trees (capture view + 3 trajectory frames, 240x384 px) for the
    reconstruction, pipeline and evaluation tests."""
    from dataclasses import replace

    from datr_tools.synth.dataset import SynthConfig, synthesize

    config = SynthConfig(frames=4, shadows=False)
    config = replace(config, capture=replace(config.capture, resolution_scale=0.2))
    return synthesize(tmp_path_factory.mktemp("tiny_synth"), 2, 11, config)
