"""Speed and memory of trait extraction on 50k, 100k and 500k-point trees (and any other sizes).

    python benchmarks/bench_traits.py [--points 50000 100000 500000] [--repeats 3] [--seed 7000]

Each size runs in its own process, so that its peak memory (maximum RSS) is its own. A tree comes
from ``datr_tools.synth.generate_tree`` and is sampled uniformly on its mesh; extraction runs
with the default ``ExtractionConfig`` (up axis found, not declared), once to warm up the imports
and then ``--repeats`` times. Printed per size: the median wall and CPU time of the whole
extraction and of its stages, the peak RSS of the process and its growth during extraction
(over the RSS with the cloud loaded). The load average is printed because the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _current_rss_mb() -> float:
    with open("/proc/self/statm") as handle:
        return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def measure(n_points: int, repeats: int, seed: int) -> dict:
    """Run in a child process: time and memory of extract_traits on one n-point tree."""
    import numpy as np
    import trimesh

    from datr_tools.skeleton.levelsets import skeletonize
    from datr_tools.skeleton.preprocess import preprocess_cloud
    from datr_tools.synth.generator import generate_tree
    from datr_tools.traits.definitions import traits_from_skeleton
    from datr_tools.traits.extract import ExtractionConfig, extract_traits
    from datr_tools.traits.trunk import fit_trunk_section

    tree = generate_tree(seed)
    points = np.asarray(trimesh.sample.sample_surface(tree.mesh, n_points, seed=seed)[0])
    config = ExtractionConfig()
    extract_traits(points[: min(len(points), 20000)], config=config)  # imports and caches
    before = _current_rss_mb()
    walls, cpus, stages = [], [], {"preprocess": [], "skeleton": [], "trunk": [], "traits": []}
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        result = extract_traits(points, config=config)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
        clock = time.perf_counter()
        prepared = preprocess_cloud(points, config=config.preprocess)
        stages["preprocess"].append(time.perf_counter() - clock)
        clock = time.perf_counter()
        skeleton = skeletonize(prepared.points_m, config=config.skeleton).skeleton
        stages["skeleton"].append(time.perf_counter() - clock)
        clock = time.perf_counter()
        fit_trunk_section(prepared.to_tree_frame(points), skeleton, height_m=0.3, config=config.trunk)
        stages["trunk"].append(time.perf_counter() - clock)
        clock = time.perf_counter()
        traits_from_skeleton(skeleton, config.traits)
        stages["traits"].append(time.perf_counter() - clock)
    return {
        "points": n_points,
        "points_after_voxel": result.counts["voxel"],
        "skeleton_nodes": result.skeleton.n_nodes,
        "wall_s": statistics.median(walls),
        "max_wall_s": max(walls),
        "cpu_s": statistics.median(cpus),
        "stages_s": {k: statistics.median(v) for k, v in stages.items()},
        "peak_rss_mb": _rss_mb(),
        "rss_before_mb": before,
        "trunk_error_cm": result.traits.trunk_diameter_cm - tree.traits.trunk_diameter_cm,
        "branch_error": result.traits.branch_count - tree.traits.branch_count,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--points", type=int, nargs="+", default=[50_000, 100_000, 500_000])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7000)
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure(args.child, args.repeats, args.seed)))
        return 0
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; tree seed {args.seed}; median of {args.repeats} runs"
    )
    print(
        f"{'points':>8} {'voxel':>7} {'nodes':>6} {'wall s':>7} {'CPU s':>6}  {'prep':>5} {'skel':>5} {'trunk':>5} {'trait':>5}"
        f"  {'peak RSS MB':>11} {'growth MB':>9}  trunk err cm  branch err"
    )
    for n in args.points:
        output = subprocess.run(
            [sys.executable, __file__, "--child", str(n), "--repeats", str(args.repeats), "--seed", str(args.seed)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        row = json.loads(output.strip().splitlines()[-1])
        s = row["stages_s"]
        print(
            f"{row['points']:>8} {row['points_after_voxel']:>7} {row['skeleton_nodes']:>6} {row['wall_s']:>7.2f} {row['cpu_s']:>6.2f}  "
            f"{s['preprocess']:>5.2f} {s['skeleton']:>5.2f} {s['trunk']:>5.2f} {s['traits']:>5.2f}  "
            f"{row['peak_rss_mb']:>11.0f} {row['peak_rss_mb'] - row['rss_before_mb']:>9.0f}  "
            f"{row['trunk_error_cm']:>+12.3f}  {row['branch_error']:>+10d}",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
