"""The docstrings' Examples sections run as doctests (what a notebook reader copies must work), and
every library object the notebooks call has one."""

import ast
import doctest
import importlib
import inspect
import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))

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

EXAMPLES_SECTION = re.compile(r"^Examples\n-{3,}$", re.MULTILINE)


@pytest.mark.parametrize("name", MODULES)
def test_the_examples_run(name, tmp_path, monkeypatch):
    # the notebooks' outputs folder (settings.json, what a function writes by default) a temporary
    # one: an example never reads a participant's saved settings nor writes into the repository
    monkeypatch.setenv("DATR_OUTPUTS", str(tmp_path / "outputs"))
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no Examples"
    assert result.failed == 0, f"{result.failed} example(s) of {name} failed (run python -m doctest -v)"


def _python(source: str) -> str:
    """A code cell without its IPython-only lines (magics, shell escapes)."""
    return "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines())


def library_names(cells: list[str]) -> set[tuple[str, str]]:
    """(module, name) of what a notebook's code cells take from ``datr_tools``: every name of a
    ``from datr_tools... import a, b``, and every ``alias.name(...)`` call on a module imported
    as ``import datr_tools.x as alias`` (``import datr_tools.x``, ``from datr_tools import x``)."""
    trees = [ast.parse(_python(source)) for source in cells]
    names, modules = set(), {}
    for node in (node for tree in trees for node in ast.walk(tree)):
        if isinstance(node, ast.Import):
            modules.update({a.asname or a.name: a.name for a in node.names if a.name.split(".")[0] == "datr_tools"})
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "datr_tools":
            for alias in node.names:
                if inspect.ismodule(getattr(importlib.import_module(node.module), alias.name, None)):
                    modules[alias.asname or alias.name] = f"{node.module}.{alias.name}"
                else:
                    names.add((node.module, alias.name))
    for node in (node for tree in trees for node in ast.walk(tree)):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            module = modules.get(ast.unparse(node.func.value))
            if module is not None:
                names.add((module, node.func.attr))
    return names


def called_objects(cells: list[str]) -> dict[str, object]:
    """The functions and classes among :func:`library_names`, by the name a reader looks them up
    under (``module.name`` of the module that defines them). Constants (a dict of labels) are no
    call and carry no Examples of their own."""
    objects = {}
    for module, name in library_names(cells):
        obj = getattr(importlib.import_module(module), name)  # a notebook calling a missing name fails here
        if inspect.isfunction(obj) or inspect.isclass(obj):
            objects[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return objects


def _notebook_cells(notebook: Path) -> list[str]:
    cells = json.loads(notebook.read_text())["cells"]
    return ["".join(cell["source"]) for cell in cells if cell["cell_type"] == "code"]


def test_every_object_the_notebooks_call_has_examples():
    where: dict[str, list[str]] = {}
    objects = {}
    for notebook in NOTEBOOKS:
        found = called_objects(_notebook_cells(notebook))
        assert found, f"{notebook.name}: no call of a datr_tools function found (is the parsing broken?)"
        for name, obj in found.items():
            objects[name] = obj
            where.setdefault(name, []).append(notebook.stem[:2])
    problems = []
    for name, obj in sorted(objects.items()):
        if not EXAMPLES_SECTION.search(inspect.getdoc(obj) or ""):
            problems.append(f"{name} (notebooks {', '.join(where[name])}): no Examples section in its docstring")
        if obj.__module__ not in MODULES:
            problems.append(f"{name} (notebooks {', '.join(where[name])}): {obj.__module__} is not in MODULES")
    assert not problems, "\n".join(problems)


def test_the_notebook_check_sees_both_kinds_of_call():
    cells = [
        "import datr_tools.workshop as dt\nfrom datr_tools.io.clouds import read_cloud, write_cloud",
        "from datr_tools.synth.scene import LABELS\nfrom datr_tools import sample_data",
        "%matplotlib inline\ncloud = read_cloud(dt.sample('field_tree'), units='mm')\ndt.TRAIT_NAMES",
        "sample_data.sample_path('synth')",
    ]
    assert library_names(cells) == {
        ("datr_tools.io.clouds", "read_cloud"),
        ("datr_tools.io.clouds", "write_cloud"),
        ("datr_tools.synth.scene", "LABELS"),
        ("datr_tools.workshop", "sample"),
        ("datr_tools.sample_data", "sample_path"),
    }
    assert set(called_objects(cells)) == {
        "datr_tools.io.clouds.read_cloud",
        "datr_tools.io.clouds.write_cloud",
        "datr_tools.workshop.sample",
        "datr_tools.sample_data.sample_path",
    }
