"""Speed and memory of the data engine: trees/s, scene builds, frames/s and peak memory.

    python benchmarks/bench_synth.py [--trees 10] [--frames 5] [--scale 0.5]

Times are wall clock and process CPU (all threads) per item, median over the runs; the load
average is printed because the machine is shared. Peak memory is the process's maximum RSS.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time


def timed(function, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def report(name: str, walls: list[float], cpus: list[float], unit: str):
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    print(
        f"{name:<34} {1 / wall:7.2f} {unit}/s   median {wall * 1000:7.0f} ms wall, {cpu * 1000:7.0f} ms CPU   "
        f"(max {max(walls) * 1000:.0f} ms wall, n={len(walls)})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trees", type=int, default=10)
    parser.add_argument("--frames", type=int, default=5)
    parser.add_argument("--scale", type=float, default=0.5, help="0.5: 600x960 (the issue's 960x600 frame, portrait)")
    args = parser.parse_args()

    from datr_tools.synth.dataset import SynthConfig, robot_cameras, write_tree
    from datr_tools.synth.generator import TreeConfig, generate_tree
    from datr_tools.synth.render import render
    from datr_tools.synth.scene import build_orchard_scene
    from datr_tools.synth.stereo import simulate_stereo
    from datr_tools.synth.views import CaptureConfig

    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    generate_tree(0)  # warm the seed cache and imports
    for mode in ("real2sim", "procedural"):
        walls, cpus = [], []
        for seed in range(1, args.trees + 1):
            _, wall, cpu = timed(generate_tree, seed, TreeConfig(mode=mode))
            walls.append(wall)
            cpus.append(cpu)
        report(f"tree (mesh + ground truth), {mode}", walls, cpus, "trees")

    config = SynthConfig(capture=CaptureConfig(resolution_scale=args.scale), frames=args.frames)
    tree = generate_tree(1)
    cameras = robot_cameras(tree, config, seed=1)
    scene, wall, cpu = timed(build_orchard_scene, tree, config.scene, seed=1)
    raycaster, _bvh_wall, _bvh_cpu = timed(scene.raycasting_scene)
    render(scene, cameras[0], raycaster=raycaster)  # the first cast builds the BVH
    print(f"orchard scene: {len(scene.faces):,} triangles, build {wall * 1000:.0f} ms wall / {cpu * 1000:.0f} ms CPU")

    render_walls, render_cpus, stereo_walls, stereo_cpus = [], [], [], []
    for index, camera in enumerate(cameras):
        view, wall, cpu = timed(render, scene, camera, raycaster=raycaster, sensor_seed=index)
        render_walls.append(wall)
        render_cpus.append(cpu)
        _, wall, cpu = timed(simulate_stereo, view.depth_m, camera, config.stereo, seed=index)
        stereo_walls.append(wall)
        stereo_cpus.append(cpu)
    size = f"{cameras[0].width}x{cameras[0].height}"
    report(f"frame render {size}", render_walls, render_cpus, "frames")
    report(f"stereo depth model {size}", stereo_walls, stereo_cpus, "frames")
    report(
        f"frame render + stereo {size}",
        [a + b for a, b in zip(render_walls, stereo_walls, strict=True)],
        [a + b for a, b in zip(render_cpus, stereo_cpus, strict=True)],
        "frames",
    )

    with tempfile.TemporaryDirectory() as out:
        _, wall, cpu = timed(write_tree, out, "bench", 7, config)
    print(f"write_tree ({args.frames} frames, clouds, PNGs): {wall:.2f} s wall / {cpu:.2f} s CPU")
    print(f"peak memory (max RSS): {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
