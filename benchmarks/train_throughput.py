"""Training env steps/s with one batch-512 update per env step: 1 seed and vmapped seeds.

Each setting runs the default config (warm-up 0, so every step updates) for --steps env
steps per seed in one compiled call; the median of --repeats timed calls is reported,
compile excluded. Writes benchmarks/results/train_throughput.json.

    python -m benchmarks.train_throughput [--steps 2000] [--repeats 3]
"""
from __future__ import annotations

import argparse

import jax

from benchmarks.common import median_time, table, write
from jaxddpg import Config, make_train

SEEDS = (1, 4, 8, 16, 32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, nargs="+", default=list(SEEDS))
    args = parser.parse_args()

    config = Config(total_steps=args.steps, learning_starts=0, buffer_size=100_000)
    train = jax.jit(jax.vmap(make_train(config)))
    rows, results = [], []
    for n in args.seeds:
        keys = jax.random.split(jax.random.PRNGKey(0), n)
        jax.block_until_ready(train(keys))  # compile for this many seeds
        seconds, times = median_time(lambda: jax.block_until_ready(train(keys)), args.repeats)
        total = n * args.steps / seconds
        results.append({"seeds": n, "steps_per_seed": args.steps, "seconds": times,
                        "aggregate_steps_per_s": total, "per_seed_steps_per_s": total / n})
        rows.append([n, total, total / n])
    path = write("train_throughput", {"config": {"batch_size": config.batch_size, "hidden": list(config.hidden),
                                                 "updates_per_step": config.updates_per_step}, "repeats": args.repeats,
                                      "settings": results})
    print(table(["seeds (vmapped)", "env steps/s, all seeds", "env steps/s per seed"], rows))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
