"""Promises of the repository itself: reviewable notebooks, a working command line."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _git(*args, cwd=REPO, **kwargs) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True, **kwargs).stdout


def _dirty_cells(notebook: dict) -> list[int]:
    return [i for i, cell in enumerate(notebook["cells"]) if cell.get("outputs") or cell.get("execution_count")]


def test_committed_notebooks_are_stored_without_outputs():
    """What git holds (HEAD), not the working copy: a participant's run notebooks may have outputs."""
    paths = [p for p in _git("ls-tree", "-r", "--name-only", "HEAD", "notebooks/").split() if p.endswith(".ipynb")]
    assert len(paths) >= 5, paths
    for path in paths:
        dirty = _dirty_cells(json.loads(_git("show", f"HEAD:{path}")))
        assert not dirty, (
            f"{path}: cells {dirty} were committed with outputs; run `make setup` (nbstripout filter) and commit again"
        )


def test_notebook_outputs_are_stripped_at_commit_time(tmp_path):
    """The set-up's nbstripout filter strips a notebook with outputs when it is committed, and
    leaves the working copy (the participant's outputs) alone."""
    assert "*.ipynb filter=nbstripout" in (REPO / ".gitattributes").read_text()
    clean = subprocess.run(
        ["git", "config", "--get", "filter.nbstripout.clean"], cwd=REPO, capture_output=True, text=True
    ).stdout.strip()
    assert clean, "git's nbstripout filter is not configured: run `make setup` (scripts/setup.sh)"
    _git("init", "-q", str(tmp_path))
    for key, value in (
        ("filter.nbstripout.clean", clean),
        ("filter.nbstripout.smudge", "cat"),
        ("filter.nbstripout.required", "true"),
        ("user.name", "test"),
        ("user.email", "test@example.invalid"),
    ):
        _git("config", key, value, cwd=tmp_path)
    (tmp_path / ".gitattributes").write_text((REPO / ".gitattributes").read_text())
    source = json.loads((REPO / "notebooks" / "03_scale_retrieval.ipynb").read_text())
    code = next(cell for cell in source["cells"] if cell["cell_type"] == "code")
    code["execution_count"] = 3
    code["outputs"] = [{"output_type": "stream", "name": "stdout", "text": ["a participant's output\n"]}]
    (tmp_path / "nb.ipynb").write_text(json.dumps(source))
    _git("add", "nb.ipynb", ".gitattributes", cwd=tmp_path)
    _git("commit", "-q", "-m", "run notebook", cwd=tmp_path)
    committed = json.loads(_git("show", "HEAD:nb.ipynb", cwd=tmp_path))
    assert not _dirty_cells(committed)
    assert [c["source"] for c in committed["cells"]] == [c["source"] for c in source["cells"]]
    assert _dirty_cells(json.loads((tmp_path / "nb.ipynb").read_text())) == [source["cells"].index(code)]
    assert _git("status", "--porcelain", cwd=tmp_path).strip() == ""  # outputs alone are no change to commit


def test_command_line_lists_every_stage():
    result = subprocess.run([sys.executable, "-m", "datr_tools", "--help"], capture_output=True, text=True, check=True)
    from datr_tools.cli import COMMAND_MODULES, build_parser

    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices if parser._subparsers else {}
    assert len(commands) >= len(COMMAND_MODULES)
    for name in commands:
        assert name in result.stdout


def test_every_module_marked_slow_exists():
    from tests.conftest import REPO, SLOW_MODULES

    missing = sorted(module for module in SLOW_MODULES if not (REPO / module).is_file())
    assert not missing, f"tests/conftest.py marks modules that do not exist: {missing}"
