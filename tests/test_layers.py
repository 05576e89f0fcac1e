"""The package's layers (docs/architecture.md): every import, at module level or inside a
function, points to the same package or to a layer below. Since the layers are totally ordered,
this also rules out any import cycle between packages."""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "datr_tools"

# Bottom to top. The stages are ordered among themselves by what they use: the skeleton
# package's cloud preparation comes before scale retrieval, which measures heights with it.
LAYERS = (
    ("datr_tools",),
    ("datr_tools.errors", "datr_tools.status"),
    ("datr_tools.config", "datr_tools.data", "datr_tools.sample_data", "datr_tools.colours"),
    ("datr_tools.io",),
    ("datr_tools.geometry",),
    ("datr_tools.mask",),
    ("datr_tools.recon",),
    ("datr_tools.skeleton",),
    ("datr_tools.scale",),
    ("datr_tools.traits",),
    ("datr_tools.crown",),
    ("datr_tools.export",),
    ("datr_tools.pipeline",),
    ("datr_tools.row",),
    ("datr_tools.synth",),
    ("datr_tools.evaluate",),
    ("datr_tools.training",),
    ("datr_tools.viz",),
    ("datr_tools.workshop",),
    ("datr_tools.check",),
    ("datr_tools.cli",),
    ("datr_tools.__main__",),
)


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The project modules ``path`` imports anywhere in its body."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                found.add(".".join(base + ([node.module] if node.module else [])))
            else:
                found.add(node.module or "")
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return {name for name in found if name == "datr_tools" or name.startswith("datr_tools.")}


def _unit(module: str) -> tuple[int, str]:
    """(layer index, the layer entry holding ``module``): the longest entry that is ``module`` or a parent of it."""
    best = None
    for index, entries in enumerate(LAYERS):
        for entry in entries:
            if (module == entry or module.startswith(entry + ".")) and (best is None or len(entry) > len(best[1])):
                best = (index, entry)
    if best is None:
        raise AssertionError(f"{module} is in no layer: add it to LAYERS and to docs/architecture.md")
    return best


MODULES = sorted(PACKAGE.rglob("*.py"))


def test_every_module_is_in_a_layer():
    for path in MODULES:
        _unit(_module_name(path))


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_only_point_down(path):
    module = _module_name(path)
    layer, entry = _unit(module)
    upward = []
    for target in sorted(_imports(path)):
        target_layer, target_entry = _unit(target)
        if target_layer > layer or (target_layer == layer and target_entry != entry):
            upward.append(f"{target} (layer {target_layer}: {target_entry})")
    assert not upward, f"{module} (layer {layer}: {entry}) imports upward: {upward}"


def test_the_walk_sees_imports_inside_functions(tmp_path):
    # the checker itself: an import in a function body is an edge like any other
    source = PACKAGE / "recon" / "mmrecon_backend.py"
    assert "datr_tools.data" in _imports(source)
