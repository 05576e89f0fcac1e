"""``datr row`` on a small pass with a local cluster of two worker processes: every tree found and
measured as ``datr run`` measures its capture; a rerun computes nothing; a lost worker's tree is
redone elsewhere and no finished tree twice."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest

from datr_tools.export import read_trait_tables
from datr_tools.pipeline import PipelineConfig
from datr_tools.row.config import RowRunConfig
from datr_tools.row.run import ROW_LOG, run_row

TRAIT_COLUMNS = ["trunk_diameter_cm", "branch_count", "tree_height_m", "trunk_diameter_uncertainty_cm", "status"]


def _datr(*args):
    process = subprocess.run([sys.executable, "-m", "datr_tools", *map(str, args)], capture_output=True, text=True)
    assert process.returncode == 0, process.stdout + process.stderr
    return process.stdout


def _log(out):
    return [json.loads(line)["tree_id"] for line in (out / ROW_LOG).read_text().splitlines()]


@pytest.fixture(scope="module")
def row_run(tiny_row, tmp_path_factory):
    folder, row = tiny_row
    out = tmp_path_factory.mktemp("row_out") / "out"
    stdout = _datr("row", folder / "pass", "--out", out, "--workers", 2, "--method", "zed-single", "--no-progress")
    return out, row, stdout


def test_every_tree_of_the_pass_has_its_row_with_position_status_and_traits(row_run):
    out, row, stdout = row_run
    assert "Dask dashboard http" in stdout
    for name in ("row_traits.csv", "row_traits.xlsx"):
        trees = pd.read_csv(out / name) if name.endswith(".csv") else pd.read_excel(out / name, sheet_name="trees")
        assert list(trees.columns[:3]) == ["tree_id", "position_m", "status"]
        assert len(trees) == len(row["trees"])
        errors = np.abs(trees["position_m"].to_numpy() - [tree["position_m"] for tree in row["trees"]])
        assert errors.max() < 0.10
        assert trees["status"].str.startswith(("ok", "warn")).all()
        assert trees["trunk_diameter_cm"].between(0.5, 15).all() and (trees["branch_count"] >= 0).all()
    summary = pd.read_excel(out / "row_traits.xlsx", sheet_name="summary").set_index("quantity")["value"]
    assert summary["trees found"] == len(row["trees"]) and summary["cut by the pass (not measured)"] == 0
    assert (out / "row_plot.png").stat().st_size > 10_000
    assert sorted(_log(out)) == [f"row_a_t{k:03d}" for k in range(len(row["trees"]))]  # one computation each


def test_the_traits_are_those_of_datr_run_on_the_same_capture(row_run, tmp_path):
    out, _, _ = row_run
    capture = out / "captures" / "row_a_t001"
    _datr("run", capture, "--out", tmp_path, "--method", "zed-single", "--no-progress")
    alone = read_trait_tables(tmp_path / "traits.csv")["trees"].set_index("tree_id")
    in_row = pd.read_csv(out / "row_traits.csv").set_index("tree_id")
    pd.testing.assert_series_equal(alone.loc["row_a_t001", TRAIT_COLUMNS], in_row.loc["row_a_t001", TRAIT_COLUMNS])


def test_a_rerun_keeps_every_finished_tree_and_writes_the_same_table(row_run, tiny_row):
    out, _, _ = row_run
    before = (out / "row_traits.csv").read_text()
    computed = len(_log(out))
    stdout = _datr("row", tiny_row[0] / "pass", "--out", out, "--workers", 2, "--method", "zed-single", "--no-progress")
    assert "0 computed" in stdout
    assert len(_log(out)) == computed
    assert (out / "row_traits.csv").read_text() == before


def test_a_worker_lost_mid_run_is_replaced_and_its_tree_redone_once(tiny_row, tmp_path):
    from dask.distributed import Client, LocalCluster

    folder, row = tiny_row
    out = tmp_path / "out"
    with (
        LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
        Client(cluster) as client,
    ):
        killed = []

        def kill_a_busy_worker():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                busy = [worker for worker, keys in client.processing().items() if keys]
                if busy:
                    time.sleep(3.0)  # well into the tree's computation
                    pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                time.sleep(0.2)

        killer = threading.Thread(target=kill_a_busy_worker)
        killer.start()
        result = run_row(
            [folder / "pass"],
            out,
            PipelineConfig(method="zed-single"),
            RowRunConfig(),
            scheduler=cluster.scheduler_address,
            progress=False,
        )
        killer.join()
    assert killed, "no worker was killed"
    assert len(result.trees) == len(row["trees"])
    assert result.trees["status"].str.startswith(("ok", "warn")).all()
    log = _log(out)
    assert sorted(log) == sorted(set(log)) == [f"row_a_t{k:03d}" for k in range(len(row["trees"]))]
