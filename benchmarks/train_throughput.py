"""Training env steps/s with one batch-512 update per env step: 1 seed and N seeds together.

Each setting trains N seeds of the default config (warm-up 0, so every step updates) for
--steps env steps as one sharded program, the layout ``jaxddpg.runner`` uses: one XLA device
per core, the seeds split across them. The median of --repeats is reported, compile excluded.
Writes benchmarks/results/train_throughput.json.

    python -m benchmarks.train_throughput [--steps 1000] [--repeats 3]
"""
from __future__ import annotations

import argparse
import statistics

from jaxddpg import compile_cache
from jaxddpg.devices import use_cpu_cores

use_cpu_cores()
compile_cache.enable()

import jax  # noqa: E402

from benchmarks.common import count, table, write  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.runner import run  # noqa: E402

SEEDS = (1, 2, 4, 8, 16, 32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=count, default=1000)
    parser.add_argument("--repeats", type=count, default=3)
    parser.add_argument("--seeds", type=count, nargs="+", default=list(SEEDS))
    args = parser.parse_args()

    config = Config(total_steps=args.steps, chunk_steps=args.steps, learning_starts=0, buffer_size=100_000)
    rows, results = [], []
    for n in args.seeds:
        keys = jax.random.split(jax.random.PRNGKey(0), n)
        times = []
        for _ in range(args.repeats):
            r = run(config, keys, progress=False, stop_when_solved=False)
            times.append(r.wall_seconds - r.compile_seconds)
        seconds = statistics.median(times)
        total = n * args.steps / seconds
        results.append({"seeds": n, "steps_per_seed": args.steps, "seconds": times,
                        "aggregate_steps_per_s": total, "per_seed_steps_per_s": total / n})
        rows.append([n, total, total / n])
        print(rows[-1], flush=True)
    path = write("train_throughput", {"config": {"batch_size": config.batch_size, "hidden": list(config.hidden),
                                                 "norm": config.norm, "updates_per_step": config.updates_per_step,
                                                 "devices": jax.device_count()},
                                      "repeats": args.repeats, "settings": results})
    print(table(["seeds", "env steps/s, all seeds", "env steps/s per seed"], rows))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
