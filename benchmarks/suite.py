"""Published numbers beside ours: env x algorithm, on other people's benchmarks, same env,
same budget, many seeds.

Each cell (``CELLS``) trains --seeds seeds of one algorithm on one env with the
hyperparameters of the published run it stands beside, at the published budget and, with
--long K, at K times it. After every chunk it plays ``EVAL_EPISODES`` noise-free episodes
of each seed's policy (the model cards report a deterministic policy's mean return over
10). Per cell and budget: the IQM [95% bootstrap] of the final greedy return over seeds; the
Kaplan-Meier median env steps and wall seconds to the first greedy return at or above the
threshold (seeds that never reach it censored at the budget; the seconds are those of the
whole run set, its seeds sharing the cores, compile included); and the anchor's own number
and source. Writes benchmarks/results/suite.json and a table.

    python -m benchmarks.suite [--seeds 8] [--long 10] [--cells pendulum-td3 pendulum-sac ...]
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import count, read, table, write  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.runner import run  # noqa: E402
from jaxddpg.stats import iqm_interval, kaplan_meier  # noqa: E402

EVAL_EPISODES = 10
EVALUATIONS = 20
"""Greedy evaluations per run: a chunk is budget / EVALUATIONS env steps."""


@dataclass(frozen=True)
class Cell:
    """One row: ``config`` is the published run's hyperparameters in jaxddpg's fields (its
    budget as total_steps); ``anchor``: its published number as printed, ``source``: where."""

    config: Config
    threshold: float
    anchor: str
    source: str


# SB3's defaults (TD3 and SAC: batch 256, tau 0.005, one update per env step) under the RL
# Zoo's per-env hyperparameters, as the model cards list them; no normalisation, no clipping.
_SB3 = dict(env="gymnax/Pendulum-v1", total_steps=20_000, batch_size=256, tau=0.005, norm="none", grad_clip=0.0, lr_actor=1e-3,
            lr_critic=1e-3)
CELLS = {
    "pendulum-td3": Cell(Config(algorithm="td3", gamma=0.98, buffer_size=200_000, learning_starts=10_000, noise="gaussian",
                                ou_sigma=0.1, noise_decay=1.0, hidden=(400, 300), **_SB3), -200.0, "-196 ± 119",
                         "huggingface.co/sb3/td3-Pendulum-v1 (RL Zoo, 20k steps, 10 episodes)"),
    "pendulum-sac": Cell(Config(algorithm="sac", learning_starts=100, hidden=(256, 256), alpha_init=1.0, **_SB3), -200.0,
                         "-176 ± 102",
                         "huggingface.co/sb3/sac-Pendulum-v1 (RL Zoo, 20k steps, 10 episodes)"),
    "pendulum-crossq": Cell(Config(algorithm="crossq", learning_starts=100, hidden=(256, 256), alpha_init=1.0, policy_delay=2,
                                   **{k: v for k, v in _SB3.items() if k not in ("tau", "norm")}), -200.0,
                            "none published", "budget and settings: RL Zoo hyperparams/crossq.yml, Pendulum-v1"),
}


def measure(cell: Cell, seeds: int, total_steps: int) -> dict:
    """Trains ``seeds`` seeds of the cell's config for ``total_steps`` env steps."""
    c = cell.config.replace(total_steps=total_steps, chunk_steps=total_steps // EVALUATIONS, eval_episodes=EVAL_EPISODES)
    r = run(c, np.stack([jax.random.PRNGKey(s) for s in range(seeds)]), progress=True, stop_when_solved=False)
    final = [float(x) for x in r.greedy_score[:, -1]]
    first = []
    for i in range(seeds):
        hit = np.nonzero(r.greedy_score[i] >= cell.threshold)[0]
        first.append(int(r.greedy_step[i, hit[0]]) if len(hit) else None)
    reached = [s is not None for s in first]
    steps = kaplan_meier([s if s is not None else total_steps for s in first], reached)
    seconds = kaplan_meier([r.seconds_at(s) if s is not None else r.wall_seconds for s in first], reached)
    final_iqm = iqm_interval(final)
    return {"total_steps": total_steps, "seeds": seeds, "final_greedy": final, "first_step_at_threshold": first,
            "final_iqm": final_iqm._asdict(), "reached": int(sum(reached)), "km_median_steps": steps.median,
            "km_median_seconds": seconds.median, "wall_seconds": r.wall_seconds, "compile_seconds": r.compile_seconds,
            "env_steps_per_second_per_run": total_steps / max(r.wall_seconds - r.compile_seconds, 1e-9)}


def row(name: str, cell: Cell, m: dict) -> list:
    iq = m["final_iqm"]
    shown = lambda v, fmt: "-" if v is None else fmt.format(v)
    return [cell.config.env, cell.config.algorithm, f"{m['total_steps']:,}", f"{m['seeds']}",
            f"{shown(iq['value'], '{:.0f}')} [{shown(iq['low'], '{:.0f}')}, {shown(iq['high'], '{:.0f}')}]",
            f"{m['reached']}/{m['seeds']}", shown(m["km_median_steps"], "{:,.0f}"), shown(m["km_median_seconds"], "{:.0f}"),
            cell.anchor if m["total_steps"] == cell.config.total_steps else "-", cell.source]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--long", type=count, default=None, help="also run each cell at this many times its budget")
    parser.add_argument("--cells", nargs="+", choices=list(CELLS), default=list(CELLS))
    args = parser.parse_args()
    results = (read("suite") or {}).get("cells", {})  # the cells and budgets this run does not measure are kept
    for name in args.cells:
        cell = CELLS[name]
        for budget in [cell.config.total_steps] + ([cell.config.total_steps * args.long] if args.long else []):
            results[f"{name}@{budget}"] = {"cell": name, **measure(cell, args.seeds, budget)}
            print(row(name, cell, results[f"{name}@{budget}"]), flush=True)
            write("suite", {"eval_episodes": EVAL_EPISODES, "cells": results})  # after each cell: a stopped run keeps them
    rows = [row(m["cell"], CELLS[m["cell"]], m) for m in results.values() if m["cell"] in CELLS]
    print(table(["env", "algorithm", "env steps", "seeds", "final greedy return, IQM [95%]", "seeds reaching the threshold",
                 "KM median env steps to it", "KM median s to it", "published", "source"], rows))


if __name__ == "__main__":
    main()
