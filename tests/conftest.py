"""Shared test set-up: headless rendering, paths to the bundled sample data."""

import os
from pathlib import Path

import pytest

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parents[1]
SAMPLE_DATA = REPO / "sample_data"

# Whole-pipeline, browser, wheel, docs and lint tests (measured: over 15 s a module under CI's
# load); `make test-fast` (`pytest -m "not slow"`) leaves them out, `make test` runs everything.
SLOW_MODULES = frozenset(
    {
        "tests/browser/test_notebooks_in_browser.py",
        "tests/browser/test_notebooks_static.py",
        "tests/cli/test_concurrent_commands.py",
        "tests/cli/test_mask.py",
        "tests/evaluate/test_harness.py",
        "tests/evaluate/test_release.py",
        "tests/mask/test_checker.py",
        "tests/recon/test_mmrecon.py",
        "tests/recon/test_mmrecon_backend.py",
        "tests/row/test_row_run.py",
        "tests/test_docs.py",
        "tests/test_lint.py",
        "tests/test_run_interrupted.py",
        "tests/test_run_pipeline.py",
        "tests/test_wheel.py",
        "tests/traits/test_one_sided.py",
    }
)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.nodeid.split("::")[0] in SLOW_MODULES:
            item.add_marker(pytest.mark.slow)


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


@pytest.fixture(scope="module")
def cut_tree():
    """The crown tests' tree: (tree, cut, seen skeleton, seen features, true crown) of the first cut tree of run 5."""
    from datr_tools.crown.frame import FrameCut, clip_to_frame
    from datr_tools.crown.tokens import crown_tokens, seen_tree
    from datr_tools.synth.dataset import tree_seeds
    from datr_tools.synth.generator import generate_tree
    from datr_tools.synth.views import CaptureConfig, capture_camera

    for _, seed in tree_seeds(10, 5):
        tree = generate_tree(seed)
        cut = FrameCut(capture_camera(CaptureConfig(), seed=seed))
        if len(tree.skeleton.branch_nodes(0)) and not cut.inside(tree.skeleton.positions_m).all():
            seen = clip_to_frame(tree.skeleton, cut)
            features = seen_tree(seen, cut, trunk_diameter_m=tree.traits.trunk_diameter_cm / 100)
            if len(crown_tokens(tree.skeleton, features, cut).primaries) >= 3:
                return tree, cut, seen, features, crown_tokens(tree.skeleton, features, cut)
    raise AssertionError("no tree of run 5 is cut with 3 primaries above its frame")
