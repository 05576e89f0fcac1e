"""Whole-process speed of ``datr run`` on the real field frame, and of ``datr --help``.

    python benchmarks/bench_run.py [--repeats 3] [--before CHECKOUT]

Each command runs as a fresh process (imports included, as a user meets it), ``--repeats``
times; the median, the range and the peak memory (max RSS, by GNU time) are printed per
method. With ``--before`` the same commands run from another checkout of the project (e.g. a
``git worktree`` of an older commit) interleaved with this one, so both see the same machine.
The load average is printed because the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
COMMANDS = {
    "datr --help": ["--help"],
    "datr run field frame, zed-single": ["run", "{frame}", "--method", "zed-single", "--no-progress"],
    "datr run field frame, mm-recon": ["run", "{frame}", "--method", "mm-recon", "--no-progress"],
}


def timed(checkout: Path, argv: list[str]) -> tuple[float, float]:
    """Wall seconds and peak memory (GB; NaN without GNU time) of one ``python -m datr_tools ARGV``
    from ``checkout``."""
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    gnu_time = shutil.which("time") or ("/usr/bin/time" if Path("/usr/bin/time").exists() else None)
    with tempfile.TemporaryDirectory() as out:
        args = [a.replace("{frame}", str(checkout / "sample_data" / "field_tree")) for a in argv]
        if args[0] == "run":
            args += ["--out", str(Path(out) / "run")]
        command = [sys.executable, "-m", "datr_tools", *args]
        if gnu_time:
            command = [gnu_time, "-f", "maxrss_kb %M", *command]
        start = time.perf_counter()
        done = subprocess.run(command, env=env, check=True, capture_output=True, text=True)
        seconds = time.perf_counter() - start
    lines = [line for line in done.stderr.splitlines() if line.startswith("maxrss_kb ")]
    return seconds, float(lines[-1].split()[1]) / 1e6 if lines else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--before", type=Path, help="another checkout to time beside this one")
    args = parser.parse_args()
    checkouts = {"after": REPO} if args.before is None else {"before": args.before.resolve(), "after": REPO}
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    for name, argv in COMMANDS.items():
        times: dict[str, list[float]] = {label: [] for label in checkouts}
        peaks: dict[str, float] = dict.fromkeys(checkouts, 0.0)
        for _ in range(args.repeats):
            for label, checkout in checkouts.items():
                seconds, peak = timed(checkout, argv)
                times[label].append(seconds)
                peaks[label] = max(peaks[label], peak)
        for label, values in times.items():
            print(
                f"{name:36s} {label:6s} median {statistics.median(values):5.2f} s "
                f"(range {min(values):.2f}-{max(values):.2f}, n={len(values)}); peak memory {peaks[label]:.2f} GB"
            )
    print(f"load average {os.getloadavg()[0]:.1f} after")


if __name__ == "__main__":
    main()
