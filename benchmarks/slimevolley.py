"""Slime Volleyball against its built-in policy, beside slimevolleygym's table.

Two ways to train each --algorithm, --seeds seeds each, --total-steps env steps of --num-envs
games each (a game step is one frame of one game, slimevolleygym's timestep): ``direct``,
the learner on the right against the built-in policy (``evojax/slimevolley``), and
``selfplay``, the learner against itself and its past selves only (``evojax/slimevolley-2p
--opponent pool``, a snapshot every budget / SNAPSHOTS env steps), which never meets the
built-in policy while it learns; --updates-per-step gradient updates follow each env step of
all games. After every
chunk each seed plays ``EVAL_EPISODES`` greedy games against the built-in policy; at the end
each seed's final policy plays 1000 more, slimevolleygym's protocol. Per way: the IQM [95%]
over seeds of the 1000-game score, and, for each row of slimevolleygym's table, how many
seeds passed it in a greedy evaluation and the Kaplan-Meier median game steps and seconds to
the first time (seeds that never did censored at the budget). Writes
benchmarks/results/<--name>.json (default slimevolley), a table and <--name>.png (the greedy
curves).

    python -m benchmarks.slimevolley [--seeds 8] [--total-steps 20000] [--num-envs 16] [--updates-per-step 1]
                                     [--algorithms sac] [--ways direct selfplay] [--name slimevolley]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import RESULTS, count, final_greedy_scores, iqm_text, table, write  # noqa: E402
from jaxddpg import Config, report  # noqa: E402
from jaxddpg.agents import SHARED  # noqa: E402
from jaxddpg.runner import run  # noqa: E402
from jaxddpg.stats import iqm_interval, kaplan_meier  # noqa: E402

EVAL_EPISODES = 16
EVALUATIONS = 20
"""Greedy evaluations per run: a chunk is budget / EVALUATIONS env steps."""
SNAPSHOTS = 20
"""Self-play: a snapshot of the learner joins the pool every budget / SNAPSHOTS env steps."""
FINAL_GAMES = 1000
TABLE = {"PPO": 1.377, "GA self-play": 0.353, "PPO self-play": -0.371}
"""slimevolleygym's README: the average score against the built-in policy over 1000 episodes."""
WAYS = {"direct": dict(env="evojax/slimevolley"), "selfplay": dict(env="evojax/slimevolley-2p", opponent="pool")}


def measure(algorithm: str, way: str, seeds: int, total_steps: int, num_envs: int, updates_per_step: int = 1) -> dict:
    pool = dict(pool_save_every=total_steps // SNAPSHOTS) if WAYS[way].get("opponent") == "pool" else {}
    c = Config(algorithm=algorithm, total_steps=total_steps, num_envs=num_envs, chunk_steps=total_steps // EVALUATIONS,
               eval_episodes=EVAL_EPISODES, updates_per_step=updates_per_step, **WAYS[way], **pool)
    r = run(c, np.stack([jax.random.PRNGKey(s) for s in range(seeds)]), progress=True, stop_when_solved=False)
    final = final_greedy_scores(c, r.carry, seeds, FINAL_GAMES)
    rows = {}
    for name, line in TABLE.items():
        first = [np.nonzero(r.greedy_score[i] >= line)[0] for i in range(seeds)]
        reached = [len(f) > 0 for f in first]
        steps = [int(r.greedy_step[i, f[0]]) if len(f) else total_steps for i, f in enumerate(first)]
        seconds = [float(r.seconds_at(s)) if ok else r.wall_seconds for s, ok in zip(steps, reached)]
        rows[name] = {"score": line, "reached": int(sum(reached)), "km_median_steps": kaplan_meier(steps, reached).median,
                      "km_median_seconds": kaplan_meier(seconds, reached).median}
    return {"algorithm": algorithm, "way": way, "total_steps": total_steps, "num_envs": num_envs, "seeds": seeds,
            "updates_per_step": updates_per_step,
            "final_mean": [float(f.mean()) for f in final], "final_sd": [float(f.std()) for f in final],
            "final_iqm": iqm_interval([float(f.mean()) for f in final])._asdict(), "rows": rows,
            "wall_seconds": r.wall_seconds, "compile_seconds": r.compile_seconds,
            "greedy_curve": {"env_steps": r.greedy_step[0].tolist(), "scores": r.greedy_score.tolist()}}


def row(m: dict) -> list:
    games = m["num_envs"]  # game steps per env step
    passed = [f"{m['rows'][n]['reached']}/{m['seeds']}, " + ("-" if m["rows"][n]["km_median_steps"] is None else
                                                             f"{m['rows'][n]['km_median_steps'] * games:,.0f} game steps / "
                                                             f"{m['rows'][n]['km_median_seconds']:.0f} s")
              for n in TABLE]
    return [m["algorithm"], m["way"], str(m["updates_per_step"]), f"{m['total_steps'] * games:,}", str(m["seeds"]),
            iqm_text(m["final_iqm"], 2), *passed]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--total-steps", type=count, default=20_000)
    parser.add_argument("--num-envs", type=count, default=16)
    parser.add_argument("--updates-per-step", type=count, default=1, help="gradient updates after each env step of all games")
    parser.add_argument("--algorithms", nargs="+", choices=SHARED, default=["sac"])
    parser.add_argument("--ways", nargs="+", choices=list(WAYS), default=list(WAYS))
    parser.add_argument("--name", default="slimevolley", help="the results' name under benchmarks/results/")
    args = parser.parse_args()
    if not args.name or Path(args.name).name != args.name or args.name.startswith("."):
        parser.error(f"--name {args.name!r}: give a plain file name (no folder, no leading dot)")
    if args.total_steps < max(EVALUATIONS, SNAPSHOTS):
        parser.error(f"--total-steps {args.total_steps}: must be >= {max(EVALUATIONS, SNAPSHOTS)}, one chunk per evaluation")
    results = {}
    for algorithm in args.algorithms:
        for way in args.ways:
            results[f"{algorithm}-{way}"] = measure(algorithm, way, args.seeds, args.total_steps, args.num_envs,
                                                       args.updates_per_step)
            print(row(results[f"{algorithm}-{way}"]), flush=True)
            write(args.name, {"table": TABLE, "final_games": FINAL_GAMES, "results": results})
    curves = {f"{m['algorithm']} {m['way']}": (m["greedy_curve"]["env_steps"], m["greedy_curve"]["scores"]) for m in results.values()}
    report.plot_curve_panels(RESULTS / f"{args.name}.png", {"Slime Volleyball against the built-in policy": (TABLE["PPO"], curves)},
                             "env steps", f"greedy score, {EVAL_EPISODES} games")
    print(table(["algorithm", "way", "updates per env step", "game steps per seed", "seeds",
                 f"score over {FINAL_GAMES} games, IQM [95%]",
                 *(f"passed {n} ({v}): seeds, KM median" for n, v in TABLE.items())], [row(m) for m in results.values()]))


if __name__ == "__main__":
    main()
