"""Speed and memory of MM-Recon inference and of one training step.

    python benchmarks/bench_mmrecon.py [--samples 1] [--repeats 2] [--checkpoint-dir datr_tools/data/mmrecon]

Per method (mm-recon, rgb-only) on the bundled synthetic tree and the real field frame: wall
and process-CPU seconds of one reconstruction (K samples, scale retrieval and mesh included;
masking excluded), the number of points, and one ``small`` training step on views made on the
spot. The load average is printed because the machine is shared. Peak memory is the process's
maximum RSS.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import time


def timed(function, *args, **kwargs):
    wall, cpu = time.perf_counter(), time.process_time()
    result = function(*args, **kwargs)
    return result, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--train-steps", type=int, default=3)
    args = parser.parse_args()

    import numpy as np
    import torch

    from datr_tools.mask.pipeline import mask_capture
    from datr_tools.recon import open_tree_captures, reconstruct
    from datr_tools.recon.mmrecon.config import preset
    from datr_tools.recon.mmrecon.diffusion import cosine_alpha_bar
    from datr_tools.recon.mmrecon.model import MMRecon
    from datr_tools.recon.mmrecon_backend import MMReconMethodConfig
    from datr_tools.sample_data import sample_path
    from datr_tools.training.mmrecon import make_cached_view, training_loss

    print(f"load average {os.getloadavg()[0]:.1f}, torch threads {torch.get_num_threads()}")
    captures = {
        "synthetic r2s_4_0000": open_tree_captures(sample_path("synth", "r2s_4_0000"))[0],
        "field frame": open_tree_captures(sample_path("field_tree"))[0],
    }
    for name, tree in captures.items():
        masked = mask_capture(tree.view)
        for method in ("mm-recon", "rgb-only"):
            walls, cpus = [], []
            for _ in range(args.repeats):
                recon, wall, cpu = timed(
                    reconstruct, tree, masked, method=method, config=MMReconMethodConfig(samples=args.samples)
                )
                walls.append(wall)
                cpus.append(cpu)
            print(
                f"{name:<22} {method:<9} K={args.samples}: median {statistics.median(walls):6.1f} s wall, "
                f"{statistics.median(cpus):6.1f} s CPU, {len(recon.points_m)} points (max {max(walls):.1f} s, n={len(walls)})"
            )

    config = preset("small")
    views = [make_cached_view(1000 + i, config) for i in range(config.batch_trees)]
    model = MMRecon(config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-4)
    alpha_bar = cosine_alpha_bar(config.diffusion_steps)
    rng = np.random.default_rng(0)
    walls = []
    for _ in range(args.train_steps):
        start = time.perf_counter()
        losses = training_loss(model, views, rng, alpha_bar)
        optimizer.zero_grad()
        losses["total"].backward()
        optimizer.step()
        walls.append(time.perf_counter() - start)
    print(
        f"small training step (batch {config.batch_trees} views): median {statistics.median(walls):.2f} s wall "
        f"(n={len(walls)}), {sum(p.numel() for p in model.parameters()):,} parameters"
    )
    print(f"peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
