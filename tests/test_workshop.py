"""The notebooks' front door (datr_tools.workshop) and the pre-workshop check (datr_tools.check)."""

import json
import shutil

import numpy as np
import pandas as pd
import pytest

import datr_tools.workshop as dt
from datr_tools.check import run_checks
from datr_tools.errors import DatrInputError
from datr_tools.mask.pipeline import MaskConfig
from datr_tools.pipeline import PipelineConfig


@pytest.fixture
def release_folder(tmp_path, sample_data):
    """Three trees in DATR's release layout (<tree>/color/*.png + point/*.ply), and two things
    that are not trees."""
    folder = tmp_path / "orchard"
    for name in ("tree_a", "tree_b", "tree_c"):
        for part in ("color", "point"):
            shutil.copytree(sample_data / "field_tree" / part, folder / name / part)
    (folder / "notes.txt").write_text("field notes")
    (folder / "empty").mkdir()
    return folder


@pytest.fixture
def outputs(tmp_path, monkeypatch):
    monkeypatch.setenv("DATR_OUTPUTS", str(tmp_path / "outputs"))
    return tmp_path / "outputs"


def test_a_folder_of_release_folders_is_three_trees_and_says_what_it_left(release_folder, capsys):
    frames = dt.open_frames(str(release_folder))
    assert frames.tree_ids == ("tree_a", "tree_b", "tree_c")
    assert [p.name for p in frames.captures] == ["tree_a", "tree_b", "tree_c"]
    assert {p.name for p, _ in frames.skipped} == {"notes.txt", "empty"}
    printed = capsys.readouterr().out
    assert "3 tree(s)" in printed and "not used (2)" in printed and "empty: not a capture" in printed
    assert frames.open("tree_b").tree_id == "tree_b"


def test_a_home_path_is_expanded(release_folder, monkeypatch):
    monkeypatch.setenv("HOME", str(release_folder.parent))
    assert len(dt.open_frames("~/orchard", quiet=True)) == 3
    with pytest.raises(DatrInputError, match="not found"):
        dt.open_frames("~/no_such_orchard", quiet=True)


def test_one_capture_synth_folders_and_the_default(sample_data):
    assert dt.open_frames(quiet=True).tree_ids == ("field_tree",)
    assert dt.open_frames(sample_data / "synth", quiet=True).tree_ids == ("r2s_4_0000", "r2s_4_0001", "r2s_4_0002")
    assert dt.open_frames(sample_data / "synth" / "r2s_4_0000", quiet=True).tree_ids == ("r2s_4_0000",)


def test_a_folder_without_captures_is_refused_with_the_reasons(tmp_path):
    (tmp_path / "a.txt").write_text("")
    with pytest.raises(DatrInputError, match=r"nor a folder of captures \(a.txt: not a frame"):
        dt.open_frames(tmp_path, quiet=True)


def test_three_release_trees_give_three_rows_with_the_saved_settings(release_folder, outputs):
    tuned = MaskConfig().with_values({"ground.min_height_m": 0.05})
    dt.save_settings(tuned)
    trees = dt.spreadsheet(str(release_folder), "three", method="zed-single")
    assert list(trees["tree_id"]) == ["tree_a", "tree_b", "tree_c"]
    assert trees["status"].map(lambda s: not s.startswith("failed")).all()
    saved = json.loads((outputs / "three" / "config.json").read_text())
    assert saved["mask"]["ground"]["min_height_m"] == 0.05 and saved["method"] == "zed-single"


def test_settings_default_and_round_trip(outputs):
    assert dt.settings() == PipelineConfig()
    dt.save_settings(MaskConfig().with_values({"ground.min_height_m": 0.07}))
    assert dt.settings(method="zed-single").mask.ground.min_height_m == 0.07
    with pytest.raises(DatrInputError):
        dt.save_settings(42)


def test_an_answer_that_no_longer_holds_fails(capsys):
    assert dt.answer("branches", 15, 15) == 15
    dt.answer("recall", 0.842, 0.843, within=0.01)
    assert "answer sheet: 0.843" in capsys.readouterr().out
    with pytest.raises(AssertionError, match="answer sheet says"):
        dt.answer("recall", 0.7, 0.843, within=0.01)


def test_the_pre_workshop_check_says_ready_on_one_screen():
    lines = []
    assert run_checks(quick=True, out=lines.append)
    assert lines[-1] == "READY for the workshop" and len(lines) < 25


def test_the_participant_install_is_pinned_as_the_project_and_has_no_test_tools():
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    pins = lambda text: dict(
        line.split("==", 1) for line in text.splitlines() if "==" in line and not line.startswith("#")
    )
    participant, project = (
        pins((repo / "requirements-workshop.txt").read_text()),
        pins((repo / "environment.txt").read_text()),
    )
    assert {name: project[name] for name in participant} == participant
    assert not {"pytest", "nbmake", "selenium", "ruff", "mypy", "mkdocs", "hypothesis"} & set(participant)
    assert {"torch", "jupyterlab", "pyvista[jupyter]", "ipywidgets", "distributed"} <= set(participant)


# --- one tree's story: each notebook starts from what the one before saved ----------------------


def test_the_day_end_is_the_trees_row_and_its_summary(tiny_synth_trees, outputs, capsys):
    day = dt.day_end(tiny_synth_trees[0])
    assert day.row.name == tiny_synth_trees[0].name and list(day.row.index) == dt.DAY_END_COLUMNS
    assert day.row["scale_source"] == "metric sensor" and 1 < day.row["trunk_diameter_cm"] < 10
    assert day.summary == outputs / "00_day_end" / tiny_synth_trees[0].name / "summary.png"
    assert day.summary.stat().st_size > 10_000 and day.spreadsheet.exists()
    config = json.loads((outputs / "00_day_end" / "config.json").read_text())
    assert PipelineConfig.from_dict(config) == PipelineConfig(method="zed-single")  # the shipped settings


def test_02_masks_with_the_defaults_until_01_saved_its_mask_and_then_starts_from_it(tiny_synth_trees, outputs, capsys):
    from datr_tools.mask.pipeline import STAGES, with_final_mask

    tree = dt.open_frames(tiny_synth_trees[0], quiet=True).open(0)
    first = dt.saved_mask(tree)
    assert "not in" in capsys.readouterr().out and [s.name for s in first.stages] == list(STAGES)
    dt.save_mask(first)
    again = dt.saved_mask(tree)
    assert "0 pixels differ" not in capsys.readouterr().out and np.array_equal(again.mask, first.mask)
    lower = first.mask.copy()
    lower[: lower.shape[0] // 2] = False
    dt.save_mask(with_final_mask(first, lower))  # a mask that masking again would not give
    kept = dt.saved_mask(tree)
    assert "differ from masking again, 01's kept" in capsys.readouterr().out
    assert np.array_equal(kept.mask, lower) and kept.stages[-1].name == "01's mask"
    other = dt.saved_mask(tiny_synth_trees[1])
    assert "of another photo" in capsys.readouterr().out and other.mask.shape == lower.shape


def test_03_and_04_rebuild_the_tree_until_02_saved_it_and_then_read_it(tiny_synth_trees, outputs, capsys):
    import dataclasses

    tree = dt.open_frames(tiny_synth_trees[0], quiet=True).open(0)
    made = dt.saved_reconstruction("zed-single", tree=tree)
    assert "is not in" in capsys.readouterr().out and made.folder is None
    result = dt.reconstruct(tree, "zed-single", masked=dt.mask(tree))
    dt.save_reconstructions(dt.Comparison({"zed-single": result}, np.zeros((0, 3)), pd.DataFrame()))
    saved = dt.saved_reconstruction("zed-single", tree=tree)
    assert saved.folder == outputs / "02_reconstruction" / "zed-single" and saved.scale_factor == 1.0
    np.testing.assert_allclose(saved.points_tree_m, result.points_tree_m, atol=1e-6)
    np.testing.assert_allclose(saved.camera_points_tree_m, result.masked.points_tree_m, atol=1e-6)
    assert np.array_equal(saved.view.mask, result.masked.mask)
    np.testing.assert_allclose(saved.view.camera_to_points, result.camera_to_tree)
    assert saved.traits().traits.trunk_diameter_cm > 1
    # a reconstruction twice too large "in its own unit": the scale retrieval finds one half
    check = dt.scale_check(dataclasses.replace(saved, scale_factor=0.5))
    assert check.found.scale == pytest.approx(0.5, rel=0.02) and -25 < check.error_pct < 0  # the camera: short
    np.testing.assert_allclose(check.scaled_points, saved.points_tree_m, rtol=0.02, atol=0.02)
    assert len(check.table()) == 7
