"""Notebook 05 on a participant's own row pass: ``MY_FRAMES`` names the pass folder (a ``~``
path), and every tree of the pass gets its row, as for the virtual row."""

import pytest

import datr_tools.workshop as dt


@pytest.mark.slow
def test_a_row_pass_in_my_frames_gives_a_row_per_tree(tiny_row, tmp_path, monkeypatch, capsys):
    folder, row = tiny_row
    monkeypatch.setenv("HOME", str(folder.parent))
    monkeypatch.setenv("DATR_OUTPUTS", str(tmp_path / "outputs"))
    row_pass, truth = dt.open_row(f"~/{folder.name}/pass")
    assert truth is None  # a participant's pass has no truth
    assert "the camera drove" in capsys.readouterr().out
    result = dt.run_row(row_pass, tmp_path / "row_out", method="zed-single", workers=1)
    assert len(result.trees) == len(row["trees"]) == 3
    assert all(str(status).startswith(("ok", "warn")) for status in result.trees["status"])
    assert (tmp_path / "row_out" / "row_traits.xlsx").is_file()
