"""Seconds to solve Tennis against envs per seed, updates per env step and batch size: the
search behind ``--preset fast``.

Each point trains --seeds seeds (one run per core at a time, as ``benchmarks.time_to_solve``)
until solved or --total-steps vector steps, and reports the solve rate, the median and IQR
of training seconds to solve (compile excluded: it is the same for every point and is
measured cold and warm by ``benchmarks.time_to_solve``), episodes and env steps to solve.
Writes benchmarks/results/fast_frontier.json.

    python -m benchmarks.fast_frontier [--seeds 8] [--points 8x1x1x512 16x2x1x512 ...]

A point is ENVSxUPDATES_PER_STEPxUPDATE_EVERYxBATCH.
"""
from __future__ import annotations

import argparse

from jaxddpg import compile_cache
from jaxddpg.devices import use_cpu_cores

use_cpu_cores()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import count, table, write  # noqa: E402
from benchmarks.time_to_solve import measure  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.stats import censored_quantiles  # noqa: E402

POINTS = ("1x1x1x512", "4x1x1x512", "8x1x1x512", "16x1x1x512", "16x2x1x512", "32x2x1x512", "16x1x1x256")


def point(text: str) -> dict:
    try:
        envs, updates, every, batch = (int(v) for v in text.split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ENVSxUPDATES_PER_STEPxUPDATE_EVERYxBATCH, e.g. 16x2x1x512") from None
    return {"num_envs": envs, "updates_per_step": updates, "update_every": every, "batch_size": batch}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--total-steps", type=count, default=40_000, help="vector env steps per run at most")
    parser.add_argument("--points", type=point, nargs="+", default=[point(p) for p in POINTS])
    args = parser.parse_args()
    rows, results = [], []
    for p in args.points:
        config = Config(total_steps=args.total_steps, chunk_steps=1_000, eval_episodes=0, **p)
        records, _, summary = measure(config, args.seeds, jax.device_count(), max_episodes=10**9)
        train_s = [None if r["seconds_to_solve"] is None else r["seconds_to_solve"] - r["compile_seconds"] for r in records]
        secs = censored_quantiles(train_s)
        env_steps = [None if r["solve_step"] is None else r["solve_step"] * p["num_envs"] for r in records]
        results.append({**p, "summary": summary, "train_seconds_to_solve": train_s, "env_steps_to_solve": env_steps,
                        "median_train_seconds": secs["median"], "iqr_train_seconds": [secs["q25"], secs["q75"]]})
        fmt = lambda v: "-" if v is None else f"{v:.1f}"
        rows.append(["x".join(str(p[k]) for k in ("num_envs", "updates_per_step", "update_every", "batch_size")),
                     f"{summary['solved']}/{summary['seeds']}", fmt(secs["median"]), f"{fmt(secs['q25'])}-{fmt(secs['q75'])}",
                     fmt(summary["median_episodes"]),
                     fmt(np.median([s for s in env_steps if s is not None])) if any(s is not None for s in env_steps) else "-"])
        print(rows[-1], flush=True)
    write("fast_frontier", {"total_steps": args.total_steps, "points": results})
    print(table(["envs x updates/step x every x batch", "solved", "median train s to solve", "IQR", "median episodes",
                 "median env steps"], rows))


if __name__ == "__main__":
    main()
