"""Defaults chosen by search: an Optuna TPE study over an algorithm's traced fields, its best
settings confirmed on held-out seeds beside the current defaults.

1. Search: TPE with the median pruner (``jaxddpg.optuna_search``), the solve objective,
   trials of --budget env steps, --batch at once, until --compute budgets are spent; trial n
   trains on seed n.
2. Confirm: the --candidates settings whose trials solved soonest, their consensus (per field
   the median, on the field's scale, of the top 2 x --candidates trials' values) and the
   current defaults, each on --confirm seeds from HELD_OUT (no trial's seed) to --horizon env
   steps, each run stopping once solved, all as one run set. Per setting: seeds solved, the
   Kaplan-Meier median episodes to solve with its 95% interval, env steps to solve.

A single trial's time to solve is mostly its seed's luck, which is why the study only
proposes and the held-out seeds decide: the choice is the setting with the most seeds solved,
then the lowest KM median. Eight seeds rank medians but cannot see a one-in-eight failure
rate, so its 32-seed table decides whether it becomes a default: ``python -m jaxddpg.sweep
--seeds 32 --total-steps 150000 --stop-when-solved`` with its values. Writes
benchmarks/results/<--name>.json (default defaults_search-<algorithm>-<isa>) and a table. With
--out the study stays in that folder (study.db, trials.csv), and a killed run started again
with the same arguments resumes it; its search seconds are then the resumed part's.

    python -m benchmarks.defaults [--algorithm ddpg] [--space lr_actor lr_critic ...] [--budget 60000]
                                  [--batch 16] [--compute 64] [--candidates 3] [--confirm 8] [--horizon 150000]
                                  [--out FOLDER]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import numpy as np  # noqa: E402
import optuna  # noqa: E402

from benchmarks.common import count, run_points, table, write  # noqa: E402
from benchmarks.host import compiled_for  # noqa: E402
from benchmarks.search import optuna_method  # noqa: E402
from jaxddpg import space  # noqa: E402
from jaxddpg.agents import AGENTS  # noqa: E402
from jaxddpg.config import Config, unread  # noqa: E402
from jaxddpg.stats import kaplan_meier  # noqa: E402

HELD_OUT = 10_000
"""The first confirming seed: far above any trial's."""
SPACE = ("lr_actor=1e-4:1e-2:log", "lr_critic=1e-4:1e-2:log", "tau=3e-3:0.1:log", "ou_sigma=0.1:0.6:log",
         "noise_decay=0.9995:0.99998", "alpha_init=1e-3:0.3:log")
"""The default search, of these the fields the algorithm reads: the rates, tau, the added noise's
scale and decay (ddpg's family) or the temperature's start (sac's), a decade or so round the defaults."""


def default_space(config: Config) -> list[str]:
    """The items of ``SPACE`` whose field a run of ``config`` reads."""
    return [item for item in SPACE if unread(config, item.partition("=")[0]) is None]


def candidates(trials: list[dict], dims, k: int) -> dict[str, dict]:
    """The ``k`` trials that solved soonest, by name, and their consensus over the top ``2k``."""
    solved = sorted((t for t in trials if t["solve_step"] is not None), key=lambda t: t["solve_step"])
    out = {f"trial {t['number']}": dict(t["values"]) for t in solved[:k]}
    top = solved[:2 * k]
    if len(top) >= 2:
        middle = lambda k_, d: (float(np.exp(np.median(np.log([t["values"][k_] for t in top])))) if d.log
                                else float(np.median([t["values"][k_] for t in top])))
        out[f"consensus of {len(top)}"] = {k_: middle(k_, d) for k_, d in dims.items()}
    return out


def confirm(config: Config, settings: dict[str, dict], seeds: int) -> tuple[list[dict], float]:
    """Each setting on ``seeds`` held-out seeds to the config's budget, stopping once solved, as one run set."""
    names = list(settings)
    summaries, _, seconds = run_points(config, [HELD_OUT + j for _ in names for j in range(seeds)],
                                       [settings[n] for n in names for _ in range(seeds)], True)
    rows = []
    for n, name in enumerate(names):
        runs = summaries[n * seeds:(n + 1) * seeds]
        episodes = [r["solved_episode"] if r["solved_episode"] is not None else r["episodes"] for r in runs]
        solved = [r["solved_episode"] is not None for r in runs]
        km = kaplan_meier(episodes, solved)
        steps = [r["solve_step"] for r in runs if r["solve_step"] is not None]
        rows.append({"setting": name, "values": {k: float(f"{v:.4g}") for k, v in settings[name].items()},
                     "solved": int(sum(solved)), "seeds": seeds, "km_median_episodes": km.median,
                     "km_interval": [km.median_low, km.median_high], "episodes": episodes, "solved_runs": solved,
                     "median_solve_step": float(np.median(steps)) if steps else None, "max_solve_step": max(steps) if steps else None})
    return rows, seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algorithm", choices=AGENTS, default="ddpg")
    ap.add_argument("--space", nargs="+", default=None, help="searched fields (jaxddpg.space; default: SPACE's that the algorithm reads)")
    ap.add_argument("--budget", type=count, default=60_000, help="env steps per trial")
    ap.add_argument("--batch", type=count, default=16, help="trials training at once")
    ap.add_argument("--compute", type=count, default=64, help="trial budgets the study spends")
    ap.add_argument("--chunk-steps", type=count, default=2_500, help="env steps between the pruner's looks")
    ap.add_argument("--sampler-seed", type=int, default=0)
    ap.add_argument("--candidates", type=count, default=3, help="fastest trials confirmed (and their consensus)")
    ap.add_argument("--confirm", type=count, default=8, help="held-out seeds per confirmed setting")
    ap.add_argument("--horizon", type=count, default=150_000, help="env steps a confirming run may take")
    ap.add_argument("--name", default=None, help="the results' name under benchmarks/results/")
    ap.add_argument("--out", type=Path, default=None, help="keep the study here; run again to resume it (default: a temporary folder)")
    args = ap.parse_args()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = Config(algorithm=args.algorithm)
    args.space = args.space or default_space(base)
    try:
        dims = space.parse(args.space, base)
    except ValueError as e:
        ap.error(str(e))
    trials, search_s = optuna_method(base.replace(total_steps=args.budget, chunk_steps=args.chunk_steps), dims, args.batch,
                                     args.sampler_seed, "tpe", "median", budgets=args.compute, out=args.out)
    print(f"search: {len(trials)} trials, {sum(t['solved'] for t in trials)} solved, {search_s:.0f} s", flush=True)
    settings = candidates(trials, dims, args.candidates)
    if not settings:
        ap.exit(1, "no trial solved within --budget: nothing to confirm\n")
    settings["defaults"] = {k: float(getattr(base, k)) for k in dims}
    rows, confirm_s = confirm(base.replace(total_steps=args.horizon), settings, args.confirm)
    best = min(rows, key=lambda r: (-r["solved"], r["km_median_episodes"] or np.inf))
    name = args.name or f"defaults_search-{args.algorithm}-{compiled_for()}"
    path = write(name, {**{k: v for k, v in vars(args).items() if k not in ("name", "out")}, "search_seconds": round(search_s, 1),
                        "confirm_seconds": round(confirm_s, 1), "held_out": HELD_OUT, "choice": best["setting"],
                        "confirm": rows, "trials": trials})
    print(table(["setting", "solved", "KM median episodes [95%]", "median (max) env steps to solve", "values"],
                [[r["setting"] + (" (chosen)" if r is best else ""), f"{r['solved']}/{r['seeds']}",
                  f"{r['km_median_episodes']} {r['km_interval']}", f"{r['median_solve_step']} ({r['max_solve_step']})",
                  ", ".join(f"{k}={v:g}" for k, v in r["values"].items())] for r in rows]))
    print(f"search {search_s:.0f} s, confirm {confirm_s:.0f} s; wrote {path}")


if __name__ == "__main__":
    main()
