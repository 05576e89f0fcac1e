import json

import pandas as pd
import pytest

from datr_tools.cli import main

TRAIT_COLUMNS = ["tree_id", "status", "trunk_diameter_cm", "branch_count", "tree_height_m"]


@pytest.fixture(scope="module")
def first_run(tiny_synth_trees, tmp_path_factory):
    out = tmp_path_factory.mktemp("first_run")
    code = main(
        [
            "run",
            str(tiny_synth_trees[0]),
            "--out",
            str(out),
            "--no-progress",
            "--method",
            "zed-single",
            "--mask.cleanup.max-gap-m",
            "0.05",
            "--traits.skeleton.level-width-cm",
            "3",
            "--scale.high-percentile",
            "99",
        ]
    )
    return code, out


def test_stage_options_reach_the_saved_configuration(first_run):
    code, out = first_run
    assert code == 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["method"] == "zed-single"
    assert saved["mask"]["cleanup"]["max_gap_m"] == 0.05
    assert saved["traits"]["skeleton"]["level_width_cm"] == 3.0
    assert saved["scale"]["high_percentile"] == 99.0 and saved["scale"]["reference_up_axis"] == "+z"


def test_a_saved_configuration_reproduces_the_run(first_run, tiny_synth_trees, tmp_path):
    _, first = first_run
    again = tmp_path / "again"
    assert (
        main(
            [
                "run",
                str(tiny_synth_trees[0]),
                "--out",
                str(again),
                "--no-progress",
                "--config",
                str(first / "config.json"),
            ]
        )
        == 0
    )
    assert json.loads((again / "config.json").read_text()) == json.loads((first / "config.json").read_text())
    before, after = (pd.read_csv(folder / "traits.csv")[TRAIT_COLUMNS] for folder in (first, again))
    pd.testing.assert_frame_equal(before, after)


def test_options_on_top_of_a_configuration_and_their_errors(first_run, tiny_synth_trees, tmp_path, capsys):
    _, first = first_run
    tree, config = str(tiny_synth_trees[0]), str(first / "config.json")
    assert main(["run", tree, "--out", str(tmp_path / "a"), "--config", config, "--method", "zed-planar"]) == 2
    assert "differs from the configuration's method 'zed-single'" in capsys.readouterr().err
    assert (
        main(["run", tree, "--out", str(tmp_path / "b"), "--method", "zed-single", "--mask.segment.threshold", "high"])
        == 2
    )
    assert "'--mask.segment.threshold' must be a number, got 'high'" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"method": "zed-single", "mask": {"sky": {"colour_tol": 1}}}))
    assert main(["run", tree, "--out", str(tmp_path / "c"), "--config", str(bad)]) == 2
    error = capsys.readouterr().err
    assert "PipelineConfig: unknown key 'mask.sky.colour_tol'" in error
    assert str(bad) in error
