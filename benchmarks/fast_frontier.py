"""Seconds to solve Tennis against envs per seed, updates per env step and batch size: the
search behind ``--preset fast``, at shared DDPG's 0.1 rates, tau and noise (``config.DDPG_0_1``),
as the preset keeps.

Each point trains --seeds seeds from --first-seed (one run per core at a time, as ``benchmarks.time_to_solve``)
until solved or --total-steps vector steps, and reports the solve rate, the median and IQR
of training seconds to solve (compile excluded: it is the same for every point and is
measured cold and warm by ``benchmarks.time_to_solve``), episodes and env steps to solve.
Writes benchmarks/results/fast_frontier.json: this run's points, and those of the file's
earlier runs that it did not measure (each point keeps its seeds and machine).

    python -m benchmarks.fast_frontier [--seeds 16] [--points 8x1x1x512 16x2x1x512 ...]

A point is ENVSxUPDATES_PER_STEPxUPDATE_EVERYxBATCH.
"""
from __future__ import annotations

import argparse

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import count, machine, read, seed_number, table, write  # noqa: E402
from benchmarks.time_to_solve import measure  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.config import DDPG_0_1  # noqa: E402
from jaxddpg.stats import censored_quantiles  # noqa: E402

POINTS = ("1x1x1x512", "4x1x1x512", "8x1x1x512", "16x1x1x512", "16x2x1x512", "32x2x1x512", "16x1x1x256", "8x1x1x256",
          "32x1x1x256", "16x1x1x384")
KEYS = ("num_envs", "updates_per_step", "update_every", "batch_size")


def point(text: str) -> dict:
    try:
        envs, updates, every, batch = (int(v) for v in text.split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected ENVSxUPDATES_PER_STEPxUPDATE_EVERYxBATCH, e.g. 16x2x1x512") from None
    return {"num_envs": envs, "updates_per_step": updates, "update_every": every, "batch_size": batch}


def merged(points: list[dict], previous: dict | None) -> list[dict]:
    """``points`` (this run's), then those of ``previous`` (the results file as it was) with
    another setting or other seeds, each given the file's machine where it has none of its own."""
    setting = lambda p: (*(p[k] for k in KEYS), p.get("first_seed", 0), p["summary"]["seeds"])
    done = {setting(p) for p in points}
    kept = [{"machine": previous.get("machine"), **p} for p in (previous or {}).get("points", []) if setting(p) not in done]
    return points + kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=16)
    parser.add_argument("--first-seed", type=seed_number, default=0, help="seeds first-seed .. first-seed + seeds - 1")
    parser.add_argument("--total-steps", type=count, default=40_000, help="vector env steps per run at most")
    parser.add_argument("--points", type=point, nargs="+", default=[point(p) for p in POINTS])
    args = parser.parse_args()
    rows, results = [], []
    for p in args.points:
        config = Config(**DDPG_0_1, total_steps=args.total_steps, chunk_steps=1_000, eval_episodes=0, **p)
        records, _, summary = measure(config, args.seeds, jax.device_count(), 10**9, args.first_seed)
        train_s = [None if r["seconds_to_solve"] is None else r["seconds_to_solve"] - r["compile_seconds"] for r in records]
        secs = censored_quantiles(train_s)
        env_steps = [None if r["solve_step"] is None else r["solve_step"] * p["num_envs"] for r in records]
        results.append({**p, "first_seed": args.first_seed, "seeds": args.seeds, "machine": machine(), "summary": summary,
                        "train_seconds_to_solve": train_s, "env_steps_to_solve": env_steps,
                        "median_train_seconds": secs["median"], "iqr_train_seconds": [secs["q25"], secs["q75"]]})
        fmt = lambda v: "-" if v is None else f"{v:.1f}"
        rows.append(["x".join(str(p[k]) for k in KEYS),
                     f"{summary['solved']}/{summary['seeds']}", fmt(secs["median"]), f"{fmt(secs['q25'])}-{fmt(secs['q75'])}",
                     fmt(summary["median_episodes"]),
                     fmt(np.median([s for s in env_steps if s is not None])) if any(s is not None for s in env_steps) else "-"])
        print(rows[-1], flush=True)
    write("fast_frontier", {"total_steps": args.total_steps, "points": merged(results, read("fast_frontier"))})
    print(table(["envs x updates/step x every x batch", "solved", "median train s to solve", "IQR", "median episodes",
                 "median env steps"], rows))


if __name__ == "__main__":
    main()
