"""Code quality: the package, the tests and the benchmarks pass ruff (format and lint) and mypy,
as configured in pyproject.toml (the same checks as ``scripts/lint.sh``)."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PATHS = ["datr_tools", "tests", "benchmarks"]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=REPO, capture_output=True, text=True)


def test_ruff_check():
    result = _run("ruff", "check", *PATHS)
    assert result.returncode == 0, f"ruff check found problems:\n{result.stdout}{result.stderr}"


def test_ruff_format_check():
    result = _run("ruff", "format", "--check", *PATHS)
    assert result.returncode == 0, f"ruff format would reformat files:\n{result.stdout}{result.stderr}"


def test_mypy():
    result = _run("mypy")
    assert result.returncode == 0, f"mypy found problems:\n{result.stdout}{result.stderr}"
