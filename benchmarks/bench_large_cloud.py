"""Time and peak memory of ``datr traits`` on large clouds (5 M points, and 20 M as a TLS scan gives).

    python benchmarks/bench_large_cloud.py [--points 5000000 20000000] [--seed 7000] [--noise-mm 1]
                                           [--keep DIR]

For each size, a synthetic tree (``datr_tools.synth.generate_tree(seed)``) is sampled uniformly on
its mesh with Gaussian noise and written as a binary PLY in metres; then the command
``datr traits TREE.ply --units m --out traits.csv`` runs in a child process whose wall time, CPU
time and peak resident memory (``wait4``'s maximum RSS) are printed with the measured and true
traits. Writing the cloud is not timed. The load average is printed because the machine is shared.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def write_tree_cloud(path: Path, n_points: int, seed: int, noise_mm: float):
    """The tree of ``seed`` sampled with ``n_points`` points, as a binary PLY in metres; its truth."""
    import numpy as np
    import trimesh

    from datr_tools.io.clouds import write_cloud
    from datr_tools.synth.generator import generate_tree

    tree = generate_tree(seed)
    points = np.asarray(trimesh.sample.sample_surface(tree.mesh, n_points, seed=seed)[0])
    points += np.random.default_rng(seed).normal(scale=noise_mm / 1000, size=points.shape)
    write_cloud(path, points, single_precision=True)
    return tree.traits


def run_traits(cloud: Path, out: Path) -> dict:
    """``datr traits`` on ``cloud`` in a child process: wall, CPU (user + system) and peak RSS."""
    log_out, log_err = out.with_suffix(".stdout"), out.with_suffix(".stderr")
    start = time.perf_counter()
    with open(log_out, "w") as stdout, open(log_err, "w") as stderr:
        process = subprocess.Popen(
            [sys.executable, "-m", "datr_tools", "traits", str(cloud), "--units", "m", "--out", str(out)],
            stdout=stdout,
            stderr=stderr,
        )
        _, status, usage = os.wait4(process.pid, 0)  # this child's own rusage, peak RSS included
    wall = time.perf_counter() - start
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode != 0:
        raise SystemExit(f"datr traits failed on {cloud} (exit {process.returncode}):\n{log_err.read_text()}")
    return {
        "wall_s": wall,
        "cpu_s": usage.ru_utime + usage.ru_stime,
        "peak_rss_gb": usage.ru_maxrss / 2**20,
        "steps": log_err.read_text().strip(),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, nargs="+", default=[5_000_000, 20_000_000])
    parser.add_argument("--seed", type=int, default=7000)
    parser.add_argument("--noise-mm", type=float, default=1.0)
    parser.add_argument("--keep", type=Path, help="keep the clouds and tables in this folder")
    args = parser.parse_args()
    import pandas as pd

    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; tree seed {args.seed}", flush=True)
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        for n_points in args.points:
            cloud = folder / f"tree_{n_points}.ply"
            truth = write_tree_cloud(cloud, n_points, args.seed, args.noise_mm)
            out = folder / f"traits_{n_points}.csv"
            measured = run_traits(cloud, out)
            row = pd.read_csv(out).iloc[0]
            print(
                f"{n_points:>11,} points ({cloud.stat().st_size / 2**20:,.0f} MiB PLY): "
                f"wall {measured['wall_s']:.1f} s, CPU {measured['cpu_s']:.1f} s, peak RSS {measured['peak_rss_gb']:.2f} GB; "
                f"trunk {row['trunk_diameter_cm']:.2f} cm (truth {truth.trunk_diameter_cm:.2f}), "
                f"{row['branch_count']} primary branches ({truth.branch_count}), "
                f"height {row['tree_height_m']:.2f} m ({truth.tree_height_m:.2f}), status {row['status']}; "
                f"load {os.getloadavg()[0]:.2f}",
                flush=True,
            )
            print("  steps:\n    " + measured["steps"].replace("\n", "\n    "), flush=True)
            if args.keep is None:
                cloud.unlink()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
