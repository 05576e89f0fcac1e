"""A 5-tree ``datr run`` killed (SIGKILL) at random points 10 times, then run to the end: its
tables against an uninterrupted run's, finished trees not recomputed, no temp file left.

    python benchmarks/bench_kill_resume.py --work WORK [--method mm-recon] [--kills 10] [--seed 15]

The five trees are ``datr synth --trees 5 --seed 7000`` (made in WORK/trees when missing). Each
killed run starts where the previous one left off, into the same folder, and is killed after a
random time drawn uniformly between 2 s and 2.5 times the uninterrupted run's time per tree
(start-up included): each run gets through none, one or two trees, and the kills fall in the
start-up, inside a tree and in the writing of its outputs and tables.
A tree counts as recomputed when the final run rewrote its completion marker.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def start(trees, out: Path, method: str) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "datr_tools",
            "run",
            *map(str, trees),
            "--out",
            str(out),
            "--method",
            method,
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )


def tables(out: Path):
    from datr_tools.export import read_trait_tables

    read = read_trait_tables(out / "traits.xlsx")
    trees = read["trees"].drop(columns=["date"]).sort_values("tree_id").reset_index(drop=True)
    branches = read["branches"].sort_values(["tree_id", "branch_id"]).reset_index(drop=True)
    return trees, branches


def main() -> int:
    import pandas as pd

    from datr_tools.io.atomic import stale_temp_files

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--work", type=Path, required=True)
    parser.add_argument("--method", default="mm-recon")
    parser.add_argument("--kills", type=int, default=10)
    parser.add_argument("--seed", type=int, default=15)
    args = parser.parse_args()
    tree_dir = args.work / "trees"
    if not (tree_dir / "config.json").exists():
        subprocess.run(
            [sys.executable, "-m", "datr_tools", "synth", "--trees", "5", "--seed", "7000", "--out", str(tree_dir)],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    trees = sorted(p for p in tree_dir.iterdir() if (p / "manifest.json").exists())
    print(f"load average {os.getloadavg()[0]:.2f}; {len(trees)} trees; method {args.method}", flush=True)

    whole = args.work / "uninterrupted"
    clock = time.perf_counter()
    assert start(trees, whole, args.method).wait() == 0
    whole_s = time.perf_counter() - clock
    print(f"uninterrupted: {whole_s:.0f} s ({whole_s / len(trees):.0f} s a tree, start-up included)", flush=True)

    rng = random.Random(args.seed)
    out = args.work / "killed"
    for k in range(args.kills):
        process = start(trees, out, args.method)
        delay = rng.uniform(2.0, 2.5 * whole_s / len(trees))
        time.sleep(delay)
        finished = sum((out / t.name / "complete.json").exists() for t in trees)
        process.send_signal(signal.SIGKILL)
        process.wait()
        print(f"kill {k + 1}: after {delay:.1f} s, {finished} trees finished so far", flush=True)
    markers = {
        t.name: (out / t.name / "complete.json").stat().st_mtime_ns
        for t in trees
        if (out / t.name / "complete.json").exists()
    }
    clock = time.perf_counter()
    assert start(trees, out, args.method).wait() == 0
    print(f"final run: {time.perf_counter() - clock:.0f} s for the {len(trees) - len(markers)} unfinished trees")
    recomputed = [name for name, mtime in markers.items() if (out / name / "complete.json").stat().st_mtime_ns != mtime]
    expected, got = tables(whole), tables(out)
    identical = []
    for name, a, b in zip(("trees", "branches"), expected, got, strict=True):
        try:
            pd.testing.assert_frame_equal(a, b)
            identical.append(f"{name}: identical ({len(a)} rows)")
        except AssertionError as error:
            identical.append(f"{name}: DIFFER ({str(error).splitlines()[0]})")
    temp = [
        str(p)
        for name in ("traits.csv", "traits.xlsx", "traits_branches.csv", "traits_run.json")
        for p in stale_temp_files(out / name)
    ]
    hidden = [str(p.relative_to(out)) for p in out.rglob(".*")]
    print(
        f"{len(markers)} trees were finished before the final run, recomputed by it: {recomputed or 'none'}; "
        f"{'; '.join(identical)} (date aside); temp files left: {temp or 'none'}; "
        f"hidden files left: {hidden or 'none'}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
