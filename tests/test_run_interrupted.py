"""A run killed at random points and run again ends with the tables of an uninterrupted run,
without recomputing finished trees and without temp files (the stages are stand-ins: this
tests the bookkeeping of ``run_trees``, not the pipeline)."""

import random
import shutil
import subprocess
import sys
import time

import pandas as pd

from datr_tools.export import read_trait_tables
from datr_tools.io.atomic import stale_temp_files

SCRIPT = r"""
import json, sys, time
from types import SimpleNamespace
import datr_tools.pipeline as pipeline
from datr_tools.export import TreeRecord
from datr_tools.traits.definitions import TreeTraits

def run_tree(tree, config):
    time.sleep(0.3)
    with open(sys.argv[2], "a") as log:
        log.write(tree.tree_id + "\n")
    return SimpleNamespace(status=Status.ok(), tree_id=tree.tree_id)

def write_tree_outputs(result, folder):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "traits.json").write_text(json.dumps({"tree": result.tree_id}))
    return {}

def trait_record(outcome):
    k = int(outcome.tree_id[-1])
    return TreeRecord(outcome.tree_id, TreeTraits(3.0 + k, k, 1.5 + k / 10, (), method="stand-in"), status=outcome.status, date="2026-12-18")

pipeline.run_tree, pipeline.write_tree_outputs, pipeline._trait_record = run_tree, write_tree_outputs, trait_record
pipeline.run_trees(sys.argv[3:], sys.argv[1], pipeline.PipelineConfig(method="zed-single"), progress=False)
"""


def _start(out, log, trees):
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(out), str(log), *map(str, trees)])


def _tables(out):
    trees = read_trait_tables(out / "traits.csv")["trees"].drop(columns=["date"], errors="ignore")
    return trees.sort_values("tree_id").reset_index(drop=True)


def test_killed_runs_then_a_rerun_give_the_uninterrupted_tables(sample_data, tmp_path):
    source = sample_data / "synth" / "r2s_4_0001"
    trees = []
    for k in range(5):
        tree = tmp_path / "trees" / f"tree_{k}"
        shutil.copytree(source, tree, ignore=shutil.ignore_patterns("*_0001.*", "tree.ply"))
        trees.append(tree)
    whole = _start(tmp_path / "whole", tmp_path / "whole.log", trees)
    assert whole.wait(timeout=300) == 0
    rng = random.Random(15)
    out, log = tmp_path / "killed", tmp_path / "killed.log"
    for _ in range(10):
        process = _start(out, log, trees)
        time.sleep(rng.uniform(0.5, 4.0))
        process.kill()
        process.wait()
    computed_before = log.read_text().split() if log.exists() else []
    finished_before = {tree.name for tree in trees if (out / tree.name / "complete.json").exists()}
    assert _start(out, log, trees).wait(timeout=300) == 0
    computed_after = log.read_text().split()[len(computed_before) :]
    assert not set(computed_after) & finished_before, "finished trees were recomputed"
    assert set(computed_after) | finished_before == {tree.name for tree in trees}
    pd.testing.assert_frame_equal(_tables(out), _tables(tmp_path / "whole"))
    for name in ("traits.csv", "traits.xlsx", "traits_branches.csv", "traits_run.json"):
        assert stale_temp_files(out / name) == []
    assert not list(out.glob(".*.lock"))
