"""Episodes and wall-clock to solve Tennis over many seeds: median, IQR, solve rate, plot.

Trains --seeds independent runs of the default config (or --algorithm's), --group at a time
(default: one per XLA device, i.e. per core, so each run has a core to itself, as a lone
``python -m jaxddpg.train`` would), each until solved or --total-steps. A run's time to
solve is its group's compile time plus the training time up to the env step at which it
solved. Unsolved runs count as +inf in the median and quartiles. Writes
benchmarks/results/time_to_solve.json and time_to_solve.png.

    python -m benchmarks.time_to_solve [--seeds 8] [--total-steps 100000] [--algorithm ddpg]
"""
from __future__ import annotations

import argparse

from jaxddpg import compile_cache
from jaxddpg.devices import use_cpu_cores

use_cpu_cores()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import count, RESULTS, table, write  # noqa: E402
from envs.registry import ENVS  # noqa: E402
from jaxddpg import AGENTS, Config  # noqa: E402
from jaxddpg.artifacts import config_dict  # noqa: E402
from jaxddpg.episodes import moving_average  # noqa: E402
from jaxddpg.report import censored_quantiles, plot_run_averages  # noqa: E402
from jaxddpg.runner import run  # noqa: E402


def measure(config: Config, seeds: int, group: int, max_episodes: int) -> tuple[list[dict], list[np.ndarray], dict]:
    """Per-run records (seeds 0..seeds-1), their moving averages, and the summary."""
    task = ENVS[config.env].task
    records, curves = [], []
    for start in range(0, seeds, group):
        ids = list(range(start, min(start + group, seeds)))
        result = run(config, np.stack([jax.random.PRNGKey(s) for s in ids]), progress=True)
        for i, seed in enumerate(ids):
            s, scores, _ = result.summary_of(i, task)
            if s["solved_episode"] is not None and s["solved_episode"] > max_episodes:
                s["solved_episode"] = s["seconds_to_solve"] = None
            records.append({"seed": seed, **s, "group_env_steps": result.env_steps})
            curves.append(moving_average(scores))
    eps = censored_quantiles([r["solved_episode"] for r in records])
    secs = censored_quantiles([r["seconds_to_solve"] for r in records])
    summary = {
        "algorithm": config.algorithm, "seeds": seeds, "solved": sum(r["solved_episode"] is not None for r in records),
        "median_episodes": eps["median"], "iqr_episodes": [eps["q25"], eps["q75"]],
        "median_seconds_to_solve": secs["median"], "iqr_seconds_to_solve": [secs["q25"], secs["q75"]],
        "env_steps_per_second": float(np.median([r["env_steps_per_second"] for r in records])),
        "max_avg100": [r["max_avg100"] for r in records],
    }
    return records, curves, summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--group", type=count, default=None, help="runs trained together (default: the device count)")
    parser.add_argument("--total-steps", type=count, default=100_000)
    parser.add_argument("--max-episodes", type=count, default=2000, help="a solve later than this counts as a failure")
    parser.add_argument("--algorithm", choices=list(AGENTS), default="ddpg")
    args = parser.parse_args()
    config = Config(algorithm=args.algorithm, total_steps=args.total_steps)
    records, curves, summary = measure(config, args.seeds, args.group or jax.device_count(), args.max_episodes)
    name = "time_to_solve" if args.algorithm == "ddpg" else f"time_to_solve_{args.algorithm}"
    write(name, {"config": config_dict(config), "max_episodes": args.max_episodes, "summary": summary, "runs": records})
    plot_run_averages(RESULTS / f"{name}.png", curves, [f"seed {r['seed']}: {r['solved_episode'] or 'unsolved'}" for r in records],
                      f"jaxddpg {args.algorithm}, default config: episodes to solve, per seed")
    fmt = lambda v: "-" if v is None else f"{v:.0f}"
    print(table(["seed", "solved at episode", "seconds to solve", "episodes run"],
                [[r["seed"], fmt(r["solved_episode"]), fmt(r["seconds_to_solve"]), r["episodes"]] for r in records]))
    print(summary)


if __name__ == "__main__":
    main()
