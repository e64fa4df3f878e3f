"""Searches at equal compute on Tennis: a grid, Optuna random, Optuna TPE with pruning and PBT,
each spending --runs x --budget env steps, --repeats times; then TPE and PBT started from the
write-up's collapsing set (--rescue).

Each method searches --space (default lr_actor, lr_critic and tau at their declared ranges)
of shared DDPG's 0.1 defaults (``config.DDPG_0_1``, the published table's), and all train
--runs runs at once (one compiled program each):

- grid: the full grid of --runs points (each field at evenly spaced values on its scale),
  one seed each, every run its whole budget;
- random: Optuna's random sampler, each trial stopping once solved, a new one in its place,
  until the compute is spent (``optuna_search.Study.compute``); no pruning;
- tpe: Optuna's TPE with its median pruner, the same cap;
- pbt: --runs members, a PBT step every --pbt-every env steps (``jaxddpg.pbt``), each member
  keeping its own replay; pbt-donor: the same, copying the donor's replay too.

Repeat r draws other seeds: grid run i trains on seed 1000 r + i, the Optuna samplers and
PBT's draws are seeded with r (Optuna trial n trains on seed n, PBT member m on seed m).
Per method and repeat: the share of the env steps spent in runs that solved (100-episode
training average >= 0.5), the wall-clock from the method's start to its first solve
(compile included), the best greedy score of any run and the consecutive evaluations that
run then held >= 90% of it, and the best run's settings. With --rescue, TPE (its first trial
the write-up's values) and PBT (``init="config"``) search the neighbourhood of the write-up's
set: does any run solve, and which field moves first.

--compute gives random and TPE more budgets than --runs (TPE samples at random for its
first --runs trials, so it models only past them); grid and PBT always spend --runs.

Writes benchmarks/results/<--name>.json (default search.json), a table, and
<name>_lineage.png (the last PBT repeat's lineage, and with --rescue <name>_rescue_lineage.png).

    python -m benchmarks.search [--budget 30000] [--runs 8] [--compute 8] [--repeats 3]
                                [--methods grid random tpe pbt pbt-donor] [--rescue] [--name search]
"""
from __future__ import annotations

import argparse
import itertools
import math
import shutil
import tempfile
import time
from pathlib import Path

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import numpy as np  # noqa: E402
import optuna  # noqa: E402

from benchmarks.common import RESULTS, count, run_points, table, write  # noqa: E402
from jaxddpg import optuna_search, pbt, space  # noqa: E402
from jaxddpg.config import DDPG_0_1, WRITEUP_HYPERPARAMETERS, Config  # noqa: E402
from jaxddpg.sweep import prepare  # noqa: E402

METHODS = ("grid", "random", "tpe", "pbt", "pbt-donor")
RESCUE_SPACE = ("weight_decay=1e-6:1e-3:log", "tau=3e-4:3e-2:log", "ou_sigma=0.1:0.4:log")
"""The write-up's collapsing values (weight decay 1e-4, tau 1e-3, sigma 0.2) and a decade or so round them."""


def held(scores: np.ndarray) -> int:
    """The longest streak of consecutive evaluations at >= 90% of the best one."""
    scores = np.nan_to_num(np.asarray(scores, float), nan=-np.inf)
    best, streak, longest = scores.max(), 0, 0
    for s in scores:
        streak = streak + 1 if s >= 0.9 * best else 0
        longest = max(longest, streak)
    return longest


def summary(name: str, runs: list[dict], seconds: float, fields) -> dict:
    """One method's row: runs (env_steps, solved, seconds_to_solve, greedy, values)."""
    steps = sum(r["env_steps"] for r in runs)
    best = max(runs, key=lambda r: np.nanmax(np.asarray(r["greedy"], float)) if len(r["greedy"]) else -np.inf)
    solves = [r["seconds_to_solve"] for r in runs if r["solved"]]
    return {"method": name, "runs": len(runs), "env_steps": steps, "seconds": round(seconds, 1),
            "share_solving": round(sum(r["env_steps"] for r in runs if r["solved"]) / max(steps, 1), 3),
            "solved": sum(r["solved"] for r in runs), "seconds_to_first_solve": min(solves) if solves else None,
            "best_greedy": round(float(np.nanmax(best["greedy"])), 3), "held_evaluations": held(best["greedy"]),
            "best_settings": {k: float(f"{best['values'][k]:.3g}") for k in fields}}


def grid_points(dims: dict[str, space.Dimension], runs: int) -> list[dict]:
    """``runs`` points of a full grid: per field ``n`` values evenly spaced on its scale, n^fields >= runs, the first ``runs``."""
    n = math.ceil(runs ** (1 / len(dims)))
    axes = {k: (np.geomspace(d.low, d.high, n + 2)[1:-1] if d.log else np.linspace(d.low, d.high, n + 2)[1:-1]) for k, d in dims.items()}
    return [dict(zip(axes, map(float, values))) for values in itertools.product(*axes.values())][:runs]


def grid(config: Config, dims, runs: int, repeat: int) -> tuple[list[dict], float]:
    points = grid_points(dims, runs)
    summaries, greedy, seconds = run_points(config, [1000 * repeat + i for i in range(len(points))], points, False)
    return [{"env_steps": s["env_steps"], "solved": s["solved_episode"] is not None, "seconds_to_solve": s["seconds_to_solve"],
             "greedy": g, "values": values} for s, g, values in zip(summaries, greedy, points)], seconds


def optuna_method(config: Config, dims, runs: int, repeat: int, sampler: str, pruner: str, first: dict | None = None,
                  budgets: int | None = None, out: Path | None = None):
    """A study of ``runs`` trials at once until ``budgets`` (default ``runs``) budgets are spent,
    kept in ``out`` (resumed when it holds the same study) or in a temporary folder."""
    study = optuna_search.Study(config, dims, trials=10_000, batch=runs, sampler=sampler, pruner=pruner,
                                sampler_seed=repeat, compute=(budgets or runs) * config.total_steps)
    folder = out or Path(tempfile.mkdtemp(prefix=f"search-{sampler}-"))
    try:
        resumed, _held = prepare(folder, study.spec(), force=False)
        if first is not None and not resumed:  # the study's first trial: the given values
            optuna_search.open_study(study, folder).enqueue_trial(first)
        start = time.perf_counter()
        s = optuna_search.search(study, folder, progress=False)
        seconds = time.perf_counter() - start
        out_rows = [{"number": t.number, "state": t.state.name, "solve_step": t.user_attrs.get("solve_step"),
                     "env_steps": t.user_attrs.get("env_steps", 0), "solved": t.user_attrs.get("solve_step") is not None,
                     "seconds_to_solve": t.user_attrs.get("finished_at_seconds") if t.user_attrs.get("solve_step") else None,
                     "greedy": [np.nan if g is None else g for g in t.user_attrs.get("greedy_scores", [])], "values": t.params}
                    for t in s.get_trials() if "env_steps" in t.user_attrs]
    finally:
        if out is None:
            shutil.rmtree(folder)
    return out_rows, seconds


def pbt_method(config: Config, dims, runs: int, repeat: int, every: int, init: str = "prior", lineage: Path | None = None,
               replay: str = "own"):
    pop = pbt.Population(config, dims, size=runs, every=every, seed=repeat, init=init, replay=replay)
    folder = Path(tempfile.mkdtemp(prefix="search-pbt-"))
    try:
        start = time.perf_counter()
        trained = pbt.train(pop, folder, progress=False)
        seconds = time.perf_counter() - start
        if lineage is not None:
            shutil.copy(folder / "lineage.png", lineage)
    finally:
        shutil.rmtree(folder)
    out = [{"env_steps": m["env_steps"], "solved": m["solved_episode"] is not None, "seconds_to_solve": m["seconds_to_solve"],
            "greedy": trained.result.greedy_score[i].tolist(), "values": {k: m[k] for k in dims}}
           for i, m in enumerate(trained.members)]
    return out, seconds, trained.lineage


def first_moves(lineage: list[dict], start: dict, fields) -> list[str]:
    """Per field, the first PBT step at which a member's value moved from the start, and which way."""
    out = []
    for k in fields:
        moved = next((r for r in lineage if r["donor"] != "" and not math.isclose(r[k], start[k], rel_tol=1e-6)), None)
        if moved is not None:
            out.append(f"{k} {'up' if moved[k] > start[k] else 'down'} at {moved['step']:,} (x{moved[k] / start[k]:.2f})")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=count, default=30_000, help="env steps per run (the compute: --runs x this)")
    ap.add_argument("--runs", type=count, default=8, help="runs training at once, and the compute in runs' budgets")
    ap.add_argument("--repeats", type=count, default=3)
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS))
    ap.add_argument("--space", nargs="+", default=["lr_actor", "lr_critic", "tau"], help="searched fields (jaxddpg.space)")
    ap.add_argument("--chunk-steps", type=count, default=2_500, help="env steps between evaluations and reports")
    ap.add_argument("--pbt-every", type=count, default=5_000)
    ap.add_argument("--rescue", action="store_true", help="also TPE and PBT from the write-up's collapsing set")
    ap.add_argument("--compute", type=count, default=None, help="budgets random and tpe spend (default --runs)")
    ap.add_argument("--name", default="search", help="the results' name under benchmarks/results/")
    args = ap.parse_args()
    if args.compute not in (None, args.runs) and (args.rescue or {"grid", "pbt", "pbt-donor"} & set(args.methods)):
        ap.error(f"--compute {args.compute}: grid, pbt and --rescue spend --runs budgets; give --methods random tpe")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = Config(**DDPG_0_1, total_steps=args.budget, chunk_steps=args.chunk_steps)
    dims = space.parse(args.space, config)
    rows = []
    for repeat in range(args.repeats):
        for method in args.methods:
            print(f"repeat {repeat}: {method}", flush=True)
            if method == "grid":
                runs, seconds = grid(config, dims, args.runs, repeat)
            elif method.startswith("pbt"):
                runs, seconds, _ = pbt_method(config, dims, args.runs, repeat, args.pbt_every,
                                              lineage=RESULTS / f"{args.name}_lineage.png" if method == "pbt" else None,
                                              replay="donor" if method == "pbt-donor" else "own")
            else:
                runs, seconds = optuna_method(config, dims, args.runs, repeat, "tpe" if method == "tpe" else "random",
                                              "median" if method == "tpe" else "none", budgets=args.compute)
            rows.append({"repeat": repeat, **summary(method, runs, seconds, dims)})
            print(rows[-1], flush=True)
    rescue = []
    if args.rescue:
        writeup = config.replace(**WRITEUP_HYPERPARAMETERS)
        near = space.parse(list(RESCUE_SPACE), writeup)
        start = {k: float(getattr(writeup, k)) for k in near}
        runs, seconds = optuna_method(writeup, near, args.runs, 0, "tpe", "median", first=start)
        rescue.append({**summary("tpe from the write-up's set", runs, seconds, near), "first_moves": []})
        runs, seconds, lineage = pbt_method(writeup, near, args.runs, 0, args.pbt_every, init="config",
                                            lineage=RESULTS / f"{args.name}_rescue_lineage.png")
        rescue.append({**summary("pbt from the write-up's set", runs, seconds, near), "first_moves": first_moves(lineage, start, near)})
        print(rescue, flush=True)
    path = write(args.name, {"budget": args.budget, "runs": args.runs, "compute": args.compute or args.runs, "repeats": args.repeats,
                             "space": args.space, "chunk_steps": args.chunk_steps, "pbt_every": args.pbt_every, "rows": rows,
                             "rescue": rescue})
    headers = ["method", "repeat", "runs", "solved", "share of env steps in solving runs", "s to first solve",
               "best greedy", "held (evals)", "best settings"]
    print(table(headers, [[r["method"], r.get("repeat", "-"), r["runs"], r["solved"], r["share_solving"],
                           r["seconds_to_first_solve"] or "-", r["best_greedy"], r["held_evaluations"],
                           ", ".join(f"{k}={v:g}" for k, v in r["best_settings"].items())] for r in rows + rescue]))
    for r in rescue:
        if r["first_moves"]:
            print(f"{r['method']}: {'; '.join(r['first_moves'])}")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
