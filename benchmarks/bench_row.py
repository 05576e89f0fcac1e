"""``datr row`` on a synthetic row pass: trees found, 2 workers against 1, traits against ``datr run``,
a lost worker and an interrupted run resumed.

    python benchmarks/bench_row.py --row DIR --work WORK [--method mm-recon] [--skip-one-worker]

``DIR`` is written by ``datr synth --row-pass --trees 20 --seed 17 --out DIR`` (made first when
missing). Printed, with the commands run:

1. tree finding against ``DIR/row.json``: trees found, missed and duplicated, position errors;
2. wall time of ``datr row DIR/pass --workers 2`` and ``--workers 1`` on this machine, and their ratio;
3. the traits of every tree in the row table against ``datr run`` on its capture folder (two
   ``datr run`` commands on halves of the trees, into one output);
4. a run into a third folder in which one worker process is killed once three trees are done,
   and the command itself interrupted (SIGINT) once eight are; then resumed: its table against
   the uninterrupted one, and every tree computed once (``row_log.jsonl``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

COMPARED = [
    "status",
    "trunk_diameter_cm",
    "branch_count",
    "tree_height_m",
    "mean_branch_length_cm",
    "mean_branch_diameter_mm",
    "mean_crotch_angle_deg",
    "height_truncated",
    "trunk_diameter_uncertainty_cm",
    "trunk_estimator",
]


def datr(*args, check=True) -> tuple[float, str]:
    command = [sys.executable, "-m", "datr_tools", *map(str, args)]
    print("$ datr " + " ".join(map(str, args)), flush=True)
    start = time.perf_counter()
    process = subprocess.run(command, capture_output=True, text=True)
    if check and process.returncode != 0:
        raise SystemExit(f"failed (exit {process.returncode}):\n{process.stdout}\n{process.stderr}")
    return time.perf_counter() - start, process.stdout


def log_lines(out: Path) -> list[str]:
    log = out / "row_log.jsonl"
    return [json.loads(line)["tree_id"] for line in log.read_text().splitlines()] if log.exists() else []


def pipeline_status(status: str) -> str:
    """A row table's status without the row's own cross-check (``trunk_mismatch``), which
    ``datr run`` does not make."""
    parts = [p for p in str(status).removeprefix("warn: ").split("; ") if not p.startswith("trunk_mismatch")]
    if str(status).startswith("warn: "):
        return "warn: " + "; ".join(parts) if parts else "ok"
    return str(status)


def compare(a: pd.DataFrame, b: pd.DataFrame, columns) -> list[str]:
    """The columns in which two tables (indexed by tree_id) differ (statuses without the row's
    cross-check)."""
    a, b = a.sort_index().copy(), b.sort_index().copy()
    for table in (a, b):
        table["status"] = table["status"].map(pipeline_status)
    if list(a.index) != list(b.index):
        return ["tree ids"]
    return [c for c in columns if not a[c].astype(str).equals(b[c].astype(str))]


def find_check(row_dir: Path) -> None:
    from datr_tools.row.find import find_trees
    from datr_tools.row.passes import open_row_pass

    truth = json.loads((row_dir / "row.json").read_text())["trees"]
    start = time.perf_counter()
    row_pass = open_row_pass(row_dir / "pass")
    trees = find_trees(row_pass)
    seconds = time.perf_counter() - start
    found = np.array([t.position_m for t in trees if t.status == "found"])
    true = np.array([t["position_m"] for t in truth])
    nearest = [int(np.argmin(np.abs(true - p))) for p in found]
    errors = np.abs(found - true[nearest])
    matched = [k for k, e in zip(nearest, errors, strict=True) if e < 0.3]
    print(
        f"1. tree finding: {len(row_pass.frames)} frames in {seconds:.1f} s; {len(true)} trees in the row, "
        f"{len(found)} found ({len(set(matched))} matched, {len(matched) - len(set(matched))} duplicates, "
        f"{len(true) - len(set(matched))} missed, {len(found) - len(matched)} extra), "
        f"{sum(t.status != 'found' for t in trees)} reported cut; position error mean {100 * errors.mean():.1f} cm, "
        f"max {100 * errors.max():.1f} cm",
        flush=True,
    )


def interrupted_run(pass_dir: Path, out: Path, method: str) -> dict:
    """``datr row`` with a worker killed after 3 trees and SIGINT after 8; then resumed."""
    import psutil

    command = [
        sys.executable,
        "-m",
        "datr_tools",
        "row",
        str(pass_dir),
        "--out",
        str(out),
        "--workers",
        "2",
        "--method",
        method,
        "--no-progress",
    ]
    print("$ " + " ".join(command[2:]) + "   (a worker killed after 3 trees, SIGINT after 8)", flush=True)
    # SIGINT as at a terminal even when this script runs in the background (where the shell
    # starts it with SIGINT ignored, and its children would inherit that)
    process = subprocess.Popen(
        command,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    killed_worker = None
    while process.poll() is None:
        done = len(log_lines(out))
        if killed_worker is None and done >= 3:
            leaves = [p for p in psutil.Process(process.pid).children(recursive=True) if not p.children()]
            busy = max(leaves, key=lambda p: p.cpu_percent(interval=0.2))
            busy.kill()
            killed_worker = busy.pid
            print(f"   killed worker process {busy.pid} with {done} trees done", flush=True)
        if done >= 8:
            process.send_signal(signal.SIGINT)
            print(f"   SIGINT sent with {done} trees done", flush=True)
            break
        time.sleep(0.5)
    _, stderr = process.communicate(timeout=300)
    interrupted_at = len(log_lines(out))
    print(f"   interrupted: exit {process.returncode}, {interrupted_at} trees done; stderr: {stderr.strip()[-200:]}")
    seconds, _ = datr("row", pass_dir, "--out", out, "--workers", 2, "--method", method, "--no-progress")
    return {"exit": process.returncode, "done_before": interrupted_at, "resume_s": seconds, "killed": killed_worker}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--row", type=Path, required=True, help="folder of `datr synth --row-pass`")
    parser.add_argument("--work", type=Path, required=True, help="scratch folder for the runs")
    parser.add_argument("--method", default="mm-recon")
    parser.add_argument("--trees", type=int, default=20, help="trees of the pass made when --row is missing")
    parser.add_argument("--seed", type=int, default=17)
    parser.add_argument(
        "--parts", default="find,timing,traits,interrupted", help="comma-separated parts to run (default: all)"
    )
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; method {args.method}", flush=True)
    if not (args.row / "row.json").exists():
        datr("synth", "--row-pass", "--trees", args.trees, "--seed", args.seed, "--out", args.row)
    pass_dir = args.row / "pass"
    if "find" in parts:
        find_check(args.row)
    if "timing" in parts:
        timing(args, pass_dir)
    if "traits" in parts:
        traits_check(args)
    if "interrupted" in parts:
        interrupted_check(args, pass_dir)
    return 0


def timing(args, pass_dir: Path) -> None:
    times = {}
    for workers in (2, 1):
        out = args.work / f"workers_{workers}"
        times[workers], printed = datr(
            "row", pass_dir, "--out", out, "--workers", workers, "--method", args.method, "--no-progress", "--force"
        )
        print("   " + printed.strip().splitlines()[-1], flush=True)
    print(
        f"2. wall time: 2 workers {times[2]:.0f} s, 1 worker {times[1]:.0f} s, ratio {times[2] / times[1]:.3f} "
        f"(load {os.getloadavg()[0]:.2f})",
        flush=True,
    )


def traits_check(args) -> None:
    two = pd.read_csv(args.work / "workers_2" / "row_traits.csv").set_index("tree_id")
    one = pd.read_csv(args.work / "workers_1" / "row_traits.csv").set_index("tree_id")
    captures = sorted((args.work / "workers_2" / "captures").iterdir())
    run_out = args.work / "datr_run"
    halves = [captures[::2], captures[1::2]]
    start = time.perf_counter()
    processes = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "datr_tools",
                "run",
                *map(str, half),
                "--out",
                str(run_out),
                "--method",
                args.method,
                "--no-progress",
                "--force",
            ],
            stdout=subprocess.DEVNULL,
        )
        for half in halves
    ]
    print(f"$ datr run <{len(captures)} captures, two commands> --out {run_out} --method {args.method}", flush=True)
    codes = [p.wait() for p in processes]
    alone = pd.read_csv(run_out / "traits.csv").set_index("tree_id")
    measured = two[two["status"].str.startswith(("ok", "warn"))]
    print(
        f"3. traits against datr run ({time.perf_counter() - start:.0f} s, exits {codes}): {len(alone)} trees; "
        f"columns differing from the 2-worker row table: {compare(alone, measured, COMPARED) or 'none'}; "
        f"1-worker against 2-worker: {compare(one, two, COMPARED + ['position_m']) or 'none'}",
        flush=True,
    )


def interrupted_check(args, pass_dir: Path) -> None:
    two = pd.read_csv(args.work / "workers_2" / "row_traits.csv").set_index("tree_id")
    interrupted = args.work / "interrupted"
    record = interrupted_run(pass_dir, interrupted, args.method)
    resumed = pd.read_csv(interrupted / "row_traits.csv").set_index("tree_id")
    log = log_lines(interrupted)
    print(
        f"4. interrupted run (exit {record['exit']} after {record['done_before']} trees, worker {record['killed']} "
        f"killed), resumed in {record['resume_s']:.0f} s: {len(resumed)} trees; columns differing from the "
        f"uninterrupted table: {compare(resumed, two, COMPARED + ['position_m']) or 'none'}; trees computed "
        f"{len(log)} times for {len(set(log))} trees (twice: {sorted({t for t in log if log.count(t) > 1}) or 'none'})",
        flush=True,
    )


if __name__ == "__main__":
    raise SystemExit(main())
