"""Two ``datr run`` and two ``datr traits`` commands writing into one output at the same time keep
every tree's row (the commands themselves, as a user starts them in two terminals)."""

import shutil
import subprocess
import sys

from datr_tools.export import read_trait_tables
from datr_tools.io.atomic import stale_temp_files


def _start(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "datr_tools", *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )


def _finish(processes):
    for process in processes:
        output, _ = process.communicate(timeout=600)
        assert process.returncode == 0, output.decode()


def test_two_traits_commands_into_one_spreadsheet_keep_every_row(sample_data, tmp_path):
    clouds = {}
    for writer in ("a", "b"):
        clouds[writer] = []
        for k, source in enumerate(("r2s_4_0000", "r2s_4_0001", "r2s_4_0002")):
            clouds[writer].append(tmp_path / f"{writer}{k}.ply")
            shutil.copy(sample_data / "synth" / source / "tree.ply", clouds[writer][-1])
    out = tmp_path / "traits.xlsx"
    _finish([_start("traits", *clouds[writer], "--units", "m", "--out", out) for writer in ("a", "b")])
    trees = read_trait_tables(out)["trees"]
    assert sorted(trees["tree_id"]) == ["a0", "a1", "a2", "b0", "b1", "b2"]
    assert (trees["status"] != "").all() and trees["trunk_diameter_cm"].notna().all()
    assert stale_temp_files(out) == []


def test_two_run_commands_into_one_folder_keep_every_tree(tiny_synth_trees, tmp_path):
    out = tmp_path / "out"
    _finish([_start("run", tree, "--method", "zed-single", "--out", out, "--no-progress") for tree in tiny_synth_trees])
    for table in ("traits.xlsx", "traits.csv"):
        assert sorted(read_trait_tables(out / table)["trees"]["tree_id"]) == sorted(t.name for t in tiny_synth_trees)
        assert stale_temp_files(out / table) == []
    assert all((out / tree.name / "complete.json").is_file() for tree in tiny_synth_trees)
