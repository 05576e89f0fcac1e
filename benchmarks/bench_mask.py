"""Speed of background removal on a full-resolution (1920x1200) frame, stage by stage.

    python benchmarks/bench_mask.py [--repeats 5] [--synth-tree DIR/<tree_id>] [--method learned|rules]

Without --synth-tree, one synthetic tree is rendered at full resolution (``datr synth --scale 1``)
into a temporary folder. Times are wall clock and process CPU, median over the repeats after
one warm-up run (imports, first allocations); reading the frame and writing the outputs are
timed apart. ``mask_capture`` is timed as its two parts, ``mask_stages`` and
``assemble_masked_capture`` (cloud, tree frame, masked images, colourised depth, the mask's
confidence), with each stage's own wall time. The stages run one after the other on the calling
thread (numpy, OpenCV and torch use their own threads inside). The load average and the time of
a fixed reference workload are printed because the machine is shared and its speed varies.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path


def reference_workload_ms() -> float:
    """Median time of a fixed mix of OpenCV filtering and interpreted Python (one thread)."""
    import cv2
    import numpy as np

    image = np.random.default_rng(0).random((1200, 1920), dtype=np.float32)
    times = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(5):
            cv2.blur(image, (13, 13))
        sum(range(1_000_000))
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--synth-tree", type=Path, help="a datr synth tree folder (full resolution) to reuse")
    parser.add_argument("--seed", type=int, default=4242)
    parser.add_argument(
        "--method", choices=("learned", "rules"), default=None, help="masking method (default: the default)"
    )
    args = parser.parse_args()

    from datr_tools.cli import main as datr
    from datr_tools.io.frames import load_synth_frame
    from datr_tools.mask.pipeline import (
        MaskConfig,
        assemble_masked_capture,
        mask_capture,
        mask_stages,
        save_masked_capture,
    )
    from datr_tools.mask.sky import SkyMaskConfig, make_sky_estimator

    with tempfile.TemporaryDirectory() as scratch:
        tree = args.synth_tree
        if tree is None:
            datr(["synth", "--trees", "1", "--seed", str(args.seed), "--scale", "1.0", "--out", scratch])
            tree = next(p for p in Path(scratch).iterdir() if (p / "frames").is_dir())
        start = time.perf_counter()
        capture = load_synth_frame(tree, 0)
        read_s = time.perf_counter() - start
        print(
            f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; frame {capture.shape[1]}x{capture.shape[0]} ({tree.name})"
        )
        estimator = make_sky_estimator(SkyMaskConfig())
        config = MaskConfig() if args.method is None else MaskConfig(method=args.method)
        print(f"reference workload before: {reference_workload_ms():.0f} ms")
        mask_capture(capture, config, sky_estimator=estimator)  # warm-up
        walls, cpus, stage_walls, output_walls, stage_seconds = [], [], [], [], {}
        for _ in range(args.repeats):
            wall, cpu = time.perf_counter(), time.process_time()
            frame = mask_stages(capture, config, sky_estimator=estimator)
            stages_done = time.perf_counter()
            masked = assemble_masked_capture(frame, config)
            walls.append(time.perf_counter() - wall)
            cpus.append(time.process_time() - cpu)
            stage_walls.append(stages_done - wall)
            output_walls.append(time.perf_counter() - stages_done)
            for stage in masked.stages:
                stage_seconds.setdefault(stage.name, []).append(stage.info["seconds"])
        print(f"reference workload after: {reference_workload_ms():.0f} ms")
        start = time.perf_counter()
        save_masked_capture(masked, Path(scratch) / "out")
        write_s = time.perf_counter() - start
    print(
        f"mask_capture ({config.method}): median {statistics.median(walls) * 1000:.0f} ms wall, "
        f"{statistics.median(cpus) * 1000:.0f} ms CPU (min {min(walls) * 1000:.0f}, max {max(walls) * 1000:.0f} ms wall, "
        f"n={len(walls)})"
    )
    print(f"  stages      median {statistics.median(stage_walls) * 1000:6.0f} ms wall (mask_stages); each stage:")
    for name, seconds in stage_seconds.items():
        print(f"    {name:<11} median {statistics.median(seconds) * 1000:6.0f} ms wall")
    print(f"  outputs     median {statistics.median(output_walls) * 1000:6.0f} ms wall (assemble_masked_capture)")
    print(f"reading the frame {read_s * 1000:.0f} ms; writing the outputs {write_s * 1000:.0f} ms")
    print(f"peak memory (max RSS): {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
