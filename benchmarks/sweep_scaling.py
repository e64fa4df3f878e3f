"""Sweep scaling: N runs as one sharded, compiled program against the same N runs one by one.

For each N in --runs, the batched side trains N seeds together (sharded over one XLA device
per core, as ``python -m jaxddpg.sweep`` does); the sequential side trains the same N seeds
one after another, each alone (a loop of single runs, as a plain script would). Every step
updates (warm-up 0). Compile time is excluded from both sides and reported apart; the median
of --repeats is used. Writes benchmarks/results/sweep_scaling.json and sweep_scaling.png.

    python -m benchmarks.sweep_scaling [--runs 1 4 16 64] [--steps 500] [--repeats 3]
"""
from __future__ import annotations

import argparse
import statistics

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402

from benchmarks.common import count, RESULTS, table, write  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.report import plot_scaling  # noqa: E402
from jaxddpg.runner import run  # noqa: E402


def _seconds(config: Config, keys) -> tuple[float, float]:
    r = run(config, keys, progress=False, stop_when_solved=False)
    return r.wall_seconds - r.compile_seconds, r.compile_seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=count, nargs="+", default=[1, 4, 16, 64])
    parser.add_argument("--steps", type=count, default=500, help="env steps per run")
    parser.add_argument("--repeats", type=count, default=3)
    args = parser.parse_args()

    config = Config(total_steps=args.steps, chunk_steps=args.steps, learning_starts=0, buffer_size=50_000)
    results, rows = [], []
    for n in args.runs:
        keys = jax.random.split(jax.random.PRNGKey(0), n)
        batched = [_seconds(config, keys) for _ in range(args.repeats)]
        sequential = [[_seconds(config, keys[i : i + 1]) for i in range(n)] for _ in range(args.repeats)]
        b = statistics.median(s for s, _ in batched)
        s = statistics.median(sum(x for x, _ in rep) for rep in sequential)
        results.append({
            "runs": n, "steps_per_run": args.steps,
            "batched_seconds": b, "sequential_seconds": s,
            "batched_steps_per_s": n * args.steps / b, "sequential_steps_per_s": n * args.steps / s,
            "speedup": s / b, "batched_ms_per_run_step": 1e3 * b / (n * args.steps),
            "batched_compile_seconds": statistics.median(c for _, c in batched),
        })
        r = results[-1]
        rows.append([n, r["batched_steps_per_s"], r["sequential_steps_per_s"], f"{r['speedup']:.2f}x",
                     f"{r['batched_ms_per_run_step']:.3f}"])
        print(rows[-1], flush=True)
    path = write("sweep_scaling", {"config": {"batch_size": config.batch_size, "hidden": list(config.hidden),
                                              "devices": jax.device_count()},
                                   "repeats": args.repeats, "settings": results})
    n = [r["runs"] for r in results]
    plot_scaling(RESULTS / "sweep_scaling.png", n, {"one sharded program": [r["batched_steps_per_s"] for r in results],
                                                   "runs one after another": [r["sequential_steps_per_s"] for r in results]},
                 "runs", "env steps/s, all runs (1 update each)", f"jaxddpg sweep scaling, {jax.device_count()} CPU devices")
    print(table(["runs", "batched env steps/s", "sequential env steps/s", "batched / sequential",
                 "batched ms per run-step"], rows))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
