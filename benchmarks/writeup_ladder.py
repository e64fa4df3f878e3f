"""Why the write-up's hyperparameters fail here and the defaults (0.1's) solve: one factor at a time.

Rows, each on the same seeds (0..--seeds-1) and budget:
- the walk: the write-up's full set (``WRITEUP_HYPERPARAMETERS``), then one factor at a time
  changed to the default, in the order weight decay, tau, lr actor, noise (sigma, decay and
  floor together), warm-up, ending at the defaults;
- the defaults with one write-up value put back (which factor alone breaks them), and
  without batch norm (the write-up and the defaults both use it);
- the tau schedule a public Tennis DDPG by the write-up's author applies at run time
  (tau 0.2 while the 100-episode average is below 0.15, then 0.045), on the write-up's set.

Runs are scored by the write-up's rule (``solve_metric="mean"``: the 100-episode average of
the mean over the two agents) and stop once solved by it; the summary gives the solve episode
under both rules (Udacity's max is always reached first). The traced factors share one
compiled program per warm-up and normalisation, so the runs of a group are packed on the
cores and a solved run stops costing time. The buffer is cut to what the budget fills (two
agent transitions per env step), which changes no number and lets 56 runs fit in memory. Writes benchmarks/results/writeup_ladder.json,
writeup_ladder.png (Kaplan-Meier share solved by episode) and prints the README table.

    python -m benchmarks.writeup_ladder [--seeds 8] [--total-steps 100000]
"""
from __future__ import annotations

import argparse
import time

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import count, RESULTS, table, write  # noqa: E402
from jaxddpg.config import DDPG_0_1, WRITEUP_HYPERPARAMETERS as W, Config  # noqa: E402
from jaxddpg.grid import TRACED, Group, runs_of  # noqa: E402
from jaxddpg.loop import task_of  # noqa: E402
from jaxddpg import report  # noqa: E402
from jaxddpg.runner import run  # noqa: E402

D = Config(**DDPG_0_1)
"""The defaults the walk ends at: shared DDPG's up to 0.1, those of the published table."""
NOISE = ("ou_sigma", "noise_decay", "noise_min")
FACTORS = {"weight decay": ("weight_decay",), "tau": ("tau",), "lr actor": ("lr_actor",), "noise": NOISE,
           "warm-up": ("learning_starts",)}
SCHEDULE = {"tau": 0.045, "tau_early": 0.2, "tau_early_below": 0.15}


def rows() -> list[tuple[str, dict]]:
    """(label, config changes from the defaults) of every row."""
    writeup = dict(W)
    out = [("write-up", dict(writeup))]
    walked = dict(writeup)
    for name, fields in FACTORS.items():
        for f in fields:
            walked.pop(f, None)
        label = {"noise": "+ default noise (= defaults, write-up warm-up)", "warm-up": "+ default warm-up (= defaults)"}
        out.append((label.get(name, f"+ default {name}"), dict(walked)))
    for name, fields in list(FACTORS.items())[:-1]:  # the write-up's warm-up alone is the walk's last-but-one row
        out.append((f"defaults, write-up {name}", {f: W[f] for f in fields}))
    out.append(("defaults without batch norm", {"norm": "none"}))
    out.append(("write-up + author's tau schedule", writeup | SCHEDULE))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--total-steps", type=count, default=100_000)
    args = parser.parse_args()
    # A buffer the budget never wraps holds exactly what 1e6 would, in a tenth of the memory.
    base = D.replace(total_steps=args.total_steps, solve_metric="mean", buffer_size=min(D.buffer_size, 2 * args.total_steps))
    ladder = rows()
    # one compiled group per static setting; its rows are traced settings
    groups: dict[tuple, list[int]] = {}
    for i, (_, changes) in enumerate(ladder):
        static = tuple(sorted((k, v) for k, v in changes.items() if k not in TRACED))
        groups.setdefault(static, []).append(i)
    results: dict[int, list[dict]] = {}
    start = time.perf_counter()
    for static, members in groups.items():
        config = base.replace(**dict(static))
        g = Group(0, config, dict(static), tuple({k: v for k, v in ladder[i][1].items() if k in TRACED} for i in members))
        keys, hyper = runs_of(g, args.seeds)
        # seed-major order, so each device gets some seeds of every row (rows that collapse run the whole budget)
        order = np.arange(len(keys)).reshape(len(members), args.seeds).T.reshape(-1)
        print(f"group {dict(static) or 'defaults'}: {len(members)} rows x {args.seeds} seeds", flush=True)
        r = run(config, keys[order], jax.tree.map(lambda x: x[order], hyper), stop_when_solved=True, progress=True)
        task = task_of(config)
        for j, i in enumerate(order):
            summary, diverged = r.summary_of(j, task)[0], int(r.diverged_step[j])
            results.setdefault(members[i // args.seeds], []).append(
                {"seed": int(i % args.seeds), **summary, "diverged_step": diverged if diverged >= 0 else None})
    out, table_rows = [], []
    fmt = lambda v: "-" if v is None else f"{v:.0f}"
    for i, (label, changes) in enumerate(ladder):
        runs = sorted(results[i], key=lambda r: r["seed"])
        (agg,) = report.aggregate([{**r, "row": label} for r in runs], ["row"])
        udacity = report.survival_of([{**r, "solved_episode": r["solved_episode_max"]} for r in runs])
        out.append({"row": label, "changes": changes, "aggregate": agg, "udacity_km_median": udacity.median, "runs": runs})
        table_rows.append([label, f"{agg['solved']}/{agg['runs']}",
                           f"{fmt(agg['km_median_episodes'])} [{fmt(agg['km_median_episodes_low'])}, {fmt(agg['km_median_episodes_high'])}]",
                           f"{sum(r['solved_episode_max'] is not None for r in runs)}/{len(runs)}", fmt(udacity.median),
                           f"{agg['iqm_max_avg100']:.2f} [{agg['iqm_max_avg100_low']:.2f}, {agg['iqm_max_avg100_high']:.2f}]"])
        print(table_rows[-1], flush=True)
    write("writeup_ladder", {"seeds": args.seeds, "total_steps": args.total_steps, "solve_metric": "mean",
                             "seconds": round(time.perf_counter() - start, 1), "rows": out})
    labels = [label for label, _ in ladder]
    report.plot_survival(RESULTS / "writeup_ladder.png", labels, {o["row"]: o["runs"] for o in out},
                         title="the write-up's rule (mean over agents >= 0.5); band: 95% pointwise")
    print(table(["row", "solved (mean rule)", "KM median episodes [95%]", "solved (Udacity max)", "KM median (max)",
                 "IQM best avg (mean rule) [95%]"], table_rows))


if __name__ == "__main__":
    main()
