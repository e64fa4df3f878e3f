"""The main command, measured: how often ``sweep --preset quick`` solves, and how long it takes.

Two parts, each as a user meets it:
- the solve rate: the quick preset's config and budget on --seeds seeds (0, 1, ...), run by
  ``jaxddpg.sweep`` itself, with its Kaplan-Meier medians of episodes and seconds;
- the wall-clock: ``python -m jaxddpg.sweep --preset quick`` as a fresh process, cold (an
  empty compile cache, as after the install) and then warm, --repeats times each, from
  process start to exit.

Writes benchmarks/results/quick_preset.json.

    python -m benchmarks.quick_preset [--seeds 16] [--repeats 3] [--wall-only]
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.common import count, read, table, write

COLUMNS = ("runs", "solved", "km_median_episodes", "km_median_seconds", "iqm_final_avg100", "median_final_greedy")


def solve_rate(seeds: int) -> dict:
    """The quick preset's aggregate row over ``seeds`` seeds, from a sweep in a fresh process."""
    with tempfile.TemporaryDirectory() as out:
        subprocess.run([sys.executable, "-m", "jaxddpg.sweep", "--preset", "quick", "--seeds", str(seeds), "--no-progress",
                        "--out", out], check=True, stdout=subprocess.DEVNULL)
        import csv

        summary = list(csv.DictReader((Path(out) / "summary.csv").open()))
        row = next(csv.DictReader((Path(out) / "aggregate.csv").open()))
    return {"aggregate": {k: row.get(k) for k in row}, "solved_episode": [r["solved_episode"] or None for r in summary],
            "seconds_to_solve": [r["seconds_to_solve"] or None for r in summary]}


def wall_clock(cache: str) -> float:
    """Seconds from start to exit of the main command, with the compile cache in ``cache``."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "jaxddpg.sweep", "--preset", "quick", "--no-progress", "--out", out], check=True,
                       stdout=subprocess.DEVNULL, env={**os.environ, "JAXDDPG_CACHE_DIR": cache})
        return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=16)
    parser.add_argument("--repeats", type=count, default=3)
    parser.add_argument("--wall-only", action="store_true", help="time the main command only; keep the solve rate on file")
    args = parser.parse_args()
    earlier = read("quick_preset")
    if args.wall_only and earlier is None:
        parser.error("--wall-only: no benchmarks/results/quick_preset.json to keep the solve rate from")
    rate = earlier["solve_rate"] if args.wall_only else solve_rate(args.seeds)
    seeds = earlier["seeds"] if args.wall_only else args.seeds
    agg = rate["aggregate"]
    print(table(list(COLUMNS), [[agg[k] for k in COLUMNS]]), flush=True)
    cold, warm = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(wall_clock(cache))
            warm.append(wall_clock(cache))
        print(f"main command: cold {cold[-1]:.1f} s, warm {warm[-1]:.1f} s", flush=True)
    path = write("quick_preset", {"seeds": seeds, "solve_rate": rate, "main_command_seconds": {"cold": cold, "warm": warm},
                                  "median_cold_seconds": statistics.median(cold), "median_warm_seconds": statistics.median(warm)})
    print(f"{agg['solved']}/{agg['runs']} solved; the main command {statistics.median(cold):.1f} s cold, "
          f"{statistics.median(warm):.1f} s warm (medians of {args.repeats}); wrote {path}")


if __name__ == "__main__":
    main()
