"""The notebooks as a participant reads them: short cells, their own frames in one line, and an
exercise with a folded, checked answer in each.

The answers check themselves: an answer cell calls ``dt.answer(question, computed, expected)``,
which fails when what the notebook computes no longer matches the answer sheet, so every run of
the notebooks (tests/browser, ``pytest --nbmake notebooks/``) checks every answer."""

import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((REPO / "notebooks").glob("*.ipynb"))
MAX_LINES, MAX_CHARACTERS = 5, 100
OWN_FRAMES = ("01_masking", "04_trait_extraction", "05_orchard_row")


def _cells(notebook: Path, kind: str) -> list[dict]:
    cells = json.loads(notebook.read_text())["cells"]
    return [cell for cell in cells if cell["cell_type"] == kind]


def _source(cell: dict) -> str:
    return "".join(cell["source"])


def test_there_are_six_notebooks():
    assert [p.stem[:2] for p in NOTEBOOKS] == ["00", "01", "02", "03", "04", "05"]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_code_cells_are_short(notebook):
    long = []
    for index, cell in enumerate(_cells(notebook, "code")):
        lines = _source(cell).splitlines()
        if len(lines) > MAX_LINES or any(len(line) > MAX_CHARACTERS for line in lines):
            long.append((index, len(lines), max((len(line) for line in lines), default=0)))
    assert not long, f"code cells (index, lines, widest) over {MAX_LINES} lines or {MAX_CHARACTERS} characters: {long}"


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_every_notebook_has_an_exercise_with_a_folded_checked_answer(notebook):
    exercises = [c for c in _cells(notebook, "markdown") if re.match(r"\*\*Exercise \d+\.\*\*", _source(c))]
    answers = [c for c in _cells(notebook, "code") if "answer" in c["metadata"].get("tags", [])]
    assert exercises, "no exercise (a markdown cell starting **Exercise N.**)"
    assert len(answers) >= len(exercises)
    for cell in answers:
        assert cell["metadata"]["jupyter"]["source_hidden"] is True  # folded in JupyterLab
        assert "dt.answer(" in _source(cell), "an answer cell checks its answer with dt.answer"
    cells = json.loads(notebook.read_text())["cells"]
    for exercise in exercises:  # the answer follows its exercise
        assert "answer" in cells[cells.index(exercise) + 1]["metadata"].get("tags", [])


@pytest.mark.parametrize("name", OWN_FRAMES)
def test_own_frames_are_one_line_near_the_top(name):
    code = [_source(c) for c in _cells(REPO / "notebooks" / f"{name}.ipynb", "code")]
    top = [i for i, source in enumerate(code[:3]) if re.search(r"^MY_FRAMES = ", source, re.M)]
    assert top, "MY_FRAMES = ... in one of the first three code cells"
    assert "dt.open_frames(MY_FRAMES)" in code[top[0]] or "dt.open_row(MY_FRAMES" in code[top[0]]


@pytest.mark.parametrize("notebook", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebooks_use_the_front_door(notebook):
    first = _source(_cells(notebook, "code")[0])
    assert "import datr_tools.workshop as dt" in first
    assert len(first.splitlines()) <= MAX_LINES
