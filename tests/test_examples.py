"""The docstrings' Examples sections run as doctests (what a notebook reader copies must work)."""

import doctest
import importlib

import pytest

# modules whose functions the notebooks call and whose docstrings carry Examples
MODULES = (
    "datr_tools.evaluate.masks",
    "datr_tools.export.qsm",
    "datr_tools.io.camera",
    "datr_tools.io.clouds",
    "datr_tools.mask.pipeline",
    "datr_tools.row.find",
    "datr_tools.row.run",
    "datr_tools.sample_data",
    "datr_tools.scale.retrieval",
    "datr_tools.skeleton.mesh",
    "datr_tools.synth.dataset",
    "datr_tools.synth.generator",
    "datr_tools.traits.extract",
    "datr_tools.viz.common",
    "datr_tools.viz.mask_checker",
    "datr_tools.viz.row",
    "datr_tools.viz.synth",
    "datr_tools.workshop",
)


@pytest.mark.parametrize("name", MODULES)
def test_the_examples_run(name):
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no Examples"
    assert result.failed == 0, f"{result.failed} example(s) of {name} failed (run python -m doctest -v)"
