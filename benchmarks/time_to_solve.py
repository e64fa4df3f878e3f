"""Episodes (and wall-clock) to solve Tennis over many seeds: median, IQR, solve rate, plot.

Runs --seeds independent trainings of the default config (vmapped --group at a time), each
up to --total-steps env steps or until solved, and reports the distribution of the solve
episode. Wall-clock per seed is the group's wall time (compile included) divided by its size.
Writes benchmarks/results/time_to_solve.json and time_to_solve.png.

    python -m benchmarks.time_to_solve [--seeds 8] [--group 1] [--total-steps 300000]
"""
from __future__ import annotations

import argparse

import jax
import numpy as np

from benchmarks.common import RESULTS, table, write
from jaxddpg import Config
from jaxddpg.episodes import episodes, moving_average, solved_episode
from jaxddpg.runner import run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("--group", type=int, default=1, help="seeds vmapped together")
    parser.add_argument("--total-steps", type=int, default=300_000)
    parser.add_argument("--max-episodes", type=int, default=2000, help="a solve later than this counts as a failure")
    args = parser.parse_args()

    config = Config(total_steps=args.total_steps)
    records, curves = [], []
    for start in range(0, args.seeds, args.group):
        seeds = list(range(start, min(start + args.group, args.seeds)))
        keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
        result = run(config, keys, progress=True)
        for i, seed in enumerate(seeds):
            scores, _ = episodes(result.log.done[i], result.log.score[i], result.log.length[i])
            solved = solved_episode(scores)
            records.append({"seed": seed, "solved_episode": solved if solved and solved <= args.max_episodes else None,
                            "episodes": int(len(scores)), "wall_seconds_per_seed": result.wall_seconds / len(seeds),
                            "compile_seconds": result.compile_seconds})
            curves.append(moving_average(scores))
    solved = np.array([r["solved_episode"] for r in records if r["solved_episode"] is not None], float)
    walls = np.array([r["wall_seconds_per_seed"] for r in records if r["solved_episode"] is not None], float)
    summary = {
        "seeds": args.seeds, "solve_rate": len(solved) / args.seeds,
        "median_episodes": float(np.median(solved)) if len(solved) else None,
        "iqr_episodes": [float(np.percentile(solved, 25)), float(np.percentile(solved, 75))] if len(solved) else None,
        "median_wall_seconds": float(np.median(walls)) if len(walls) else None,
    }
    write("time_to_solve", {"config": {"total_steps": args.total_steps, "group": args.group}, "summary": summary, "runs": records})
    _plot(curves, records)
    print(table(["seed", "solved at episode", "episodes run", "wall s"],
                [[r["seed"], r["solved_episode"], r["episodes"], f"{r['wall_seconds_per_seed']:.0f}"] for r in records]))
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
    ax.set_title("jaxddpg default config: time to solve")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    RESULTS.mkdir(parents=True, exist_ok=True)
    fig.savefig(RESULTS / "time_to_solve.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
