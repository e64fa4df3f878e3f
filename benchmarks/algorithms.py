"""Every algorithm on Tennis, same seeds, same budget: solve rate, episodes and seconds to solve.

Each algorithm trains --seeds runs of its default config (``Config(algorithm=...)``), one run
per core at a time, as ``benchmarks.time_to_solve`` does, for at most --total-steps env steps
each; a solve after --max-episodes counts as a failure. Prints the table for
docs/results.md, with the published medians beside it (../shared/published_results.md:
MADDPG 1342 episodes over 19 runs, shared DDPG 746 over 8, TD3 441 over 2, independent DDPG
one solve in 3448 and two failures). Writes benchmarks/results/algorithms.json and .png.

    python -m benchmarks.algorithms [--seeds 8] [--total-steps 100000] [--algorithms ddpg td3 ...]
"""
from __future__ import annotations

import argparse

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402

from benchmarks.common import count, RESULTS, table, write  # noqa: E402
from benchmarks.time_to_solve import measure  # noqa: E402
from jaxddpg import AGENTS, Config  # noqa: E402
from jaxddpg.report import plot_solve_distribution  # noqa: E402

PUBLISHED = {"ddpg": "746 (8 runs)", "ddpg-independent": "3448 (1 of 3 solved)", "maddpg": "1342 (19 runs)",
             "td3": "441 (2 runs)", "sac": "~1462 (1 run)"}
"""Median episodes to solve that public Tennis solutions reported, per family."""


def published(algorithm: str) -> str:
    """The published median for ``algorithm``, or "none found" (MASAC, CrossQ: no public Tennis run)."""
    return PUBLISHED.get(algorithm, "none found")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--total-steps", type=count, default=100_000)
    parser.add_argument("--max-episodes", type=count, default=2000)
    parser.add_argument("--algorithms", nargs="+", choices=list(AGENTS), default=list(AGENTS))
    args = parser.parse_args()
    results, rows = {}, []
    for name in args.algorithms:
        records, _, summary = measure(Config(algorithm=name, total_steps=args.total_steps), args.seeds, jax.device_count(),
                                      args.max_episodes)
        results[name] = {"summary": summary, "runs": records}
        fmt = lambda v: "-" if v is None else f"{v:.0f}"
        iqr = summary["iqr_episodes"]
        rows.append([name, f"{summary['solved']}/{summary['seeds']}", fmt(summary["median_episodes"]),
                     f"{fmt(iqr[0])} to {'unsolved' if iqr[1] is None else fmt(iqr[1])}", fmt(summary["median_seconds_to_solve"]),
                     f"{summary['env_steps_per_second']:.0f}", published(name)])
        print(rows[-1], flush=True)
    write("algorithms", {"total_steps": args.total_steps, "max_episodes": args.max_episodes, "algorithms": results})
    plot_solve_distribution(RESULTS / "algorithms.png", list(results),
                            {k: [r["solved_episode"] for r in v["runs"]] for k, v in results.items()})
    print(table(["algorithm", "solved", "median episodes", "IQR", "median s to solve", "env steps/s",
                 "published median episodes"], rows))


if __name__ == "__main__":
    main()
