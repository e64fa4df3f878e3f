"""Episodes and wall-clock to solve Tennis over many seeds: median, IQR, solve rate, plot.

Trains --seeds independent runs of the default config, --group at a time (default: one per
XLA device, i.e. per core, so each run has a core to itself, as a lone
``python -m jaxddpg.train`` would), each until solved or --total-steps. A run's time to
solve is its group's compile time plus the training time up to the env step at which it
solved. Unsolved runs count as +inf in the median and quartiles. Writes
benchmarks/results/time_to_solve.json and time_to_solve.png.

    python -m benchmarks.time_to_solve [--seeds 8] [--total-steps 100000]
"""
from __future__ import annotations

import argparse

from jaxddpg.devices import use_cpu_cores

use_cpu_cores()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import count, RESULTS, table, write  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.artifacts import config_dict  # noqa: E402
from jaxddpg.episodes import episodes, moving_average, solve_step, solved_episode  # noqa: E402
from jaxddpg.report import censored_quantiles  # noqa: E402
from jaxddpg.runner import run  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--group", type=count, default=None, help="runs trained together (default: the device count)")
    parser.add_argument("--total-steps", type=count, default=100_000)
    parser.add_argument("--max-episodes", type=count, default=2000, help="a solve later than this counts as a failure")
    args = parser.parse_args()
    group = args.group or jax.device_count()

    config = Config(total_steps=args.total_steps)
    records, curves = [], []
    for start in range(0, args.seeds, group):
        seeds = list(range(start, min(start + group, args.seeds)))
        result = run(config, np.stack([jax.random.PRNGKey(s) for s in seeds]), progress=True)
        for i, seed in enumerate(seeds):
            done = result.log.done[i]
            scores, _ = episodes(done, result.log.score[i], result.log.length[i])
            solved = solved_episode(scores)
            if solved is not None and solved > args.max_episodes:
                solved = None
            step = solve_step(done, solved)
            records.append({
                "seed": seed, "solved_episode": solved, "episodes": int(len(scores)), "solve_env_step": step,
                "seconds_to_solve": None if step is None else result.seconds_at(step),
                "compile_seconds": result.compile_seconds, "group_env_steps": result.env_steps,
            })
            curves.append(moving_average(scores))
    eps = censored_quantiles([r["solved_episode"] for r in records])
    secs = censored_quantiles([r["seconds_to_solve"] for r in records])
    summary = {
        "seeds": args.seeds, "solved": sum(r["solved_episode"] is not None for r in records),
        "median_episodes": eps["median"], "iqr_episodes": [eps["q25"], eps["q75"]],
        "median_seconds_to_solve": secs["median"], "iqr_seconds_to_solve": [secs["q25"], secs["q75"]],
        "median_solve_env_step": censored_quantiles([r["solve_env_step"] for r in records])["median"],
    }
    write("time_to_solve", {"config": config_dict(config), "group": group, "max_episodes": args.max_episodes,
                            "summary": summary, "runs": records})
    _plot(curves, records)
    fmt = lambda v: "-" if v is None else f"{v:.0f}"
    print(table(["seed", "solved at episode", "env step", "seconds to solve", "episodes run"],
                [[r["seed"], fmt(r["solved_episode"]), fmt(r["solve_env_step"]), fmt(r["seconds_to_solve"]), r["episodes"]]
                 for r in records]))
    print(summary)


def _plot(curves, records) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for curve, r in zip(curves, records):
        ax.plot(np.arange(1, len(curve) + 1), curve, lw=1, label=f"seed {r['seed']}: {r['solved_episode'] or 'unsolved'}")
    ax.axhline(0.5, color="k", ls="--", lw=1)
    ax.set_xlabel("episode")
    ax.set_ylabel("100-episode average score")
    ax.set_title("jaxddpg default config: episodes to solve, per seed")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "time_to_solve.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
