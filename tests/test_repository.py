"""Promises of the repository itself: reviewable notebooks, a working command line."""

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_notebooks_are_stored_without_outputs():
    notebooks = sorted((REPO / "notebooks").glob("*.ipynb"))
    for path in notebooks:
        cells = json.loads(path.read_text())["cells"]
        dirty = [i for i, cell in enumerate(cells) if cell.get("outputs") or cell.get("execution_count")]
        assert not dirty, f"{path.name}: cells {dirty} hold outputs; strip them before committing"


def test_command_line_lists_every_stage():
    result = subprocess.run([sys.executable, "-m", "datr_tools", "--help"], capture_output=True, text=True, check=True)
    from datr_tools.cli import COMMAND_MODULES, build_parser

    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices if parser._subparsers else {}
    assert len(commands) >= len(COMMAND_MODULES)
    for name in commands:
        assert name in result.stdout
