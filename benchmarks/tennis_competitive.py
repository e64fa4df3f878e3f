"""Zero-sum Tennis by self-play only: Elo over training, the score against the scripted player, a league.

Each --algorithms (default: the four an opponent pool can seat) trains --seeds seeds on
``tennis-competitive --opponent pool`` for --total-steps env steps of --num-envs points in
parallel: against its latest self
or its past selves only, a snapshot every --total-steps / SNAPSHOTS env steps (ML-Agents'
window 10, swap every 2000 and half the games against the latest stay). After every chunk
each seed plays EVAL_POINTS greedy points against the scripted player, which it never meets
while it learns; at the end each seed's final policy plays FINAL_POINTS more, and every seed
of every algorithm and the scripted player play LEAGUE_POINTS points per pair round-robin,
one Elo per player fitted as ``python -m jaxddpg.league`` fits it (the scripted player at
1200). Per algorithm: the final score's IQM [95%] over seeds, the in-loop Elo at the end
(median [IQR]) and the league's Elo (median over seeds). Writes
benchmarks/results/tennis_competitive.json, a table, tennis_competitive.png (in-loop Elo and
greedy score over training), tennis_competitive_league.png and tennis_competitive.gif (the
best final policy's first point against the scripted player).

    python -m benchmarks.tennis_competitive [--seeds 8] [--total-steps 10000] [--num-envs 16] [--algorithms sac td3]
"""
from __future__ import annotations

import argparse

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import RESULTS, count, final_actors, final_greedy_scores, iqm_text, table, write  # noqa: E402
from envs.render import render_frames, write_gif  # noqa: E402
from jaxddpg import Config, greedy, league, report  # noqa: E402
from jaxddpg.agents import SHARED  # noqa: E402
from jaxddpg.loop import build, greedy_start  # noqa: E402
from jaxddpg.runner import run  # noqa: E402
from jaxddpg.stats import iqm_interval  # noqa: E402

ENV = "tennis-competitive"
EVAL_POINTS = 16
EVALUATIONS = 20
"""Greedy evaluations per run: a chunk is budget / EVALUATIONS env steps."""
SNAPSHOTS = 20
FINAL_POINTS = 1000
LEAGUE_POINTS = 20


def config(algorithm: str, total_steps: int, num_envs: int) -> Config:
    return Config(algorithm=algorithm, env=ENV, opponent="pool", total_steps=total_steps, num_envs=num_envs,
                  chunk_steps=total_steps // EVALUATIONS, eval_episodes=EVAL_POINTS, pool_save_every=total_steps // SNAPSHOTS)


def measure(algorithm: str, seeds: int, total_steps: int, num_envs: int) -> tuple[dict, list]:
    c = config(algorithm, total_steps, num_envs)
    r = run(c, np.stack([jax.random.PRNGKey(s) for s in range(seeds)]), progress=True, stop_when_solved=False)
    final = final_greedy_scores(c, r.carry, seeds, FINAL_POINTS)
    steps = r.greedy_step[0].astype(int)
    elo = np.asarray(r.log.metrics["elo"])[:, steps - 1]  # the rating after each chunk's last step
    means = [float(f.mean()) for f in final]
    out = {"algorithm": algorithm, "seeds": seeds, "total_steps": total_steps, "num_envs": num_envs, "final_mean": means,
           "final_won": [float((f > 0).mean()) for f in final], "final_iqm": iqm_interval(means)._asdict(),
           "elo_final": elo[:, -1].tolist(), "wall_seconds": r.wall_seconds, "compile_seconds": r.compile_seconds,
           "curve": {"env_steps": steps.tolist(), "elo": elo.tolist(), "greedy": r.greedy_score.tolist()}}
    return out, final_actors(c, r.carry, seeds)


def play_league(trained: dict[str, list]) -> list[dict]:
    """Every seed of every algorithm and the scripted player, round-robin: league.table's rows."""
    env, task, _, _ = build(config(next(iter(trained)), EVALUATIONS, 1))
    players = []
    for algorithm, variables in trained.items():
        agent = build(config(algorithm, EVALUATIONS, 1)).agent
        players += [league.agent_player(f"{algorithm}-{i}", agent, v, 2, algorithm) for i, v in enumerate(variables)]
    players.append(league.builtin_player())
    first, second, points = league.play(env, task, players, LEAGUE_POINTS, jax.random.PRNGKey(0))
    names = [p.name for p in players]
    return league.table(names, first, second, points, names.index(league.BUILTIN), 1000, 0)


def match_gif(algorithm: str, actor, total_steps: int):
    c = config(algorithm, total_steps, 1)
    env, task, _, agent = build(c)
    policy, start, key = (lambda obs: agent.policy(actor, obs)), greedy_start(c, env), jax.random.PRNGKey(7)
    length = int(greedy.play(env, task, policy, key[None], start)[1][0])
    traj = jax.jit(lambda k: greedy.trajectory(env, policy, k, start))(key)
    return write_gif(render_frames(jax.tree.map(lambda x: x[:length], traj)), RESULTS / "tennis_competitive.gif")


def row(m: dict, elo: dict) -> list:
    e = np.asarray(m["elo_final"])
    mine = [r["elo"] for r in elo if r["player"].rsplit("-", 1)[0] == m["algorithm"]]
    return [m["algorithm"], f"{m['total_steps']:,} x {m['num_envs']}", str(m["seeds"]), iqm_text(m["final_iqm"], 3), f"{np.mean(m['final_won']):.3f}",
            f"{np.median(e):.0f} [{np.percentile(e, 25):.0f}, {np.percentile(e, 75):.0f}]",
            f"{np.median(mine):.0f}" if mine else "-", f"{m['wall_seconds']:.0f}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--total-steps", type=count, default=10_000)
    parser.add_argument("--num-envs", type=count, default=16)
    parser.add_argument("--algorithms", nargs="+", choices=SHARED, default=list(SHARED))
    args = parser.parse_args()
    if args.total_steps < max(EVALUATIONS, SNAPSHOTS):
        parser.error(f"--total-steps {args.total_steps}: must be >= {max(EVALUATIONS, SNAPSHOTS)}, one chunk per evaluation")
    results, trained = {}, {}
    for algorithm in args.algorithms:
        results[algorithm], trained[algorithm] = measure(algorithm, args.seeds, args.total_steps, args.num_envs)
        write("tennis_competitive", {"final_points": FINAL_POINTS, "results": results})
    rows = play_league(trained)
    league.plot(RESULTS / "tennis_competitive_league.png", rows)
    best = max(results.values(), key=lambda m: np.median(m["final_mean"]))
    seed = int(np.argmax(best["final_mean"]))
    gif = match_gif(best["algorithm"], trained[best["algorithm"]][seed], args.total_steps)
    write("tennis_competitive", {"final_points": FINAL_POINTS, "league_points_per_pair": LEAGUE_POINTS, "results": results,
                                 "league": rows, "gif": {"algorithm": best["algorithm"], "seed": seed, "path": gif.name}})
    x = lambda m: m["curve"]["env_steps"]
    report.plot_curve_panels(RESULTS / "tennis_competitive.png", {
        "Elo against the pool, in the loop": (None, {m["algorithm"]: (x(m), m["curve"]["elo"]) for m in results.values()}),
        "score against the scripted player": (0.0, {m["algorithm"]: (x(m), m["curve"]["greedy"]) for m in results.values()}),
    }, "env steps", f"Elo / mean of {EVAL_POINTS} greedy points")
    print(table(["algorithm", "env steps x envs", "seeds", f"score vs scripted over {FINAL_POINTS} points, IQM [95%]", "points won",
                 "in-loop Elo at the end, median [IQR]", "league Elo, median", "wall s"], [row(m, rows) for m in results.values()]))


if __name__ == "__main__":
    main()
