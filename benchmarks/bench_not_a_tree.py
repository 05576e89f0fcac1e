"""How fast ``datr traits`` and ``datr scale`` refuse clouds that hold no tree.

    python benchmarks/bench_not_a_tree.py [--points 5000000] [--keep DIR]

Writes, as binary PLY in metres (not timed): ``--points`` random points in a 2 m cube, a flat
and a vertical plane (1 M points each, 2 m square) and an empty scene (the ground, 4 m square,
with 5 mm of noise, and a few hundred random points above it). Each is given, in a child
process, to ``datr traits FILE --out traits.csv``, to ``datr scale FILE --reference GOOD`` (as
the reconstruction) and to ``datr scale GOOD --reference FILE`` (as the reference), where GOOD
is the synthetic sample tree's ZED frame cloud (``sample_data/synth/r2s_4_0001``). Printed: wall
time, exit status and the error line. Every case must end with exit status 2 and an error
naming the file.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
GOOD = REPO / "sample_data" / "synth" / "r2s_4_0001" / "frames" / "cloud_0000.ply"


def write_clouds(folder: Path, n_random: int) -> dict[str, Path]:
    """The clouds that hold no tree, as binary PLY files in metres: name -> path."""
    import numpy as np

    from datr_tools.io.clouds import write_cloud

    rng = np.random.default_rng(0)
    square = rng.uniform(-1.0, 1.0, (1_000_000, 2))
    ground = np.column_stack([2 * square[:200_000], rng.normal(0.0, 0.005, 200_000)])
    clouds = {
        f"random_{n_random}": rng.uniform(0.0, 2.0, (n_random, 3)),
        "flat_plane": np.column_stack([square, np.zeros(len(square))]),
        "vertical_plane": np.column_stack([square[:, 0], np.zeros(len(square)), square[:, 1] + 1.0]),
        "empty_scene": np.vstack([ground, rng.uniform(-2.0, 2.0, (500, 3)) + [0.0, 0.0, 2.0]]),
    }
    return {name: write_cloud(folder / f"{name}.ply", points, single_precision=True) for name, points in clouds.items()}


def run(argv: list[str]) -> tuple[float, int, str]:
    """One ``datr`` command in a child process: wall seconds, exit status, last line of stderr."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "datr_tools", *argv], capture_output=True, text=True, check=False)
    lines = done.stderr.strip().splitlines()
    return time.perf_counter() - start, done.returncode, lines[-1] if lines else ""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=5_000_000, help="points of the random cloud")
    parser.add_argument("--keep", type=Path, help="write the clouds here and keep them (default: a temporary folder)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        clouds = write_clouds(folder, args.points)
        failures = 0
        for name, cloud in clouds.items():
            for label, command in (
                ("traits", ["traits", str(cloud), "--out", str(folder / f"{name}.csv")]),
                (
                    "scale, as reconstruction",
                    ["scale", str(cloud), "--reference", str(GOOD), "--out", str(folder / "s.ply")],
                ),
                (
                    "scale, as reference",
                    ["scale", str(GOOD), "--reference", str(cloud), "--out", str(folder / "s.ply")],
                ),
            ):
                seconds, status, line = run(command)
                clean = status == 2 and str(cloud) in line
                failures += not clean
                print(f"{name:16s} {label:25s} {seconds:6.2f} s  exit {status}  {line[:200]}", flush=True)
    print("every case refused cleanly" if not failures else f"{failures} case(s) not refused cleanly")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
