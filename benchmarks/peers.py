"""What a user who picks another library gets on the same JAX Tennis, beside jaxddpg.

Peers: Brax's own PPO and SAC (``brax.training.agents``) through the joint Brax view
(``envs.adapters.brax.TennisJoint``: obs 48, action 4, the summed reward, 1000-step
episodes), near their defaults; and jaxddpg's ``--preset fast`` and default, on the same
seeds. Each learner gets an env-step budget (``--steps name=N``; the defaults are about 120 s
of wall-clock each on 2 CPU cores, so the learners compare on one time budget) and reports
wall-clock seconds, compile included, on this machine.

Each peer is scored as jaxddpg scores itself: a greedy (noise-free) evaluation plays 100
fresh serves of the Tennis env under the Udacity rule (max over the rackets) at each of the
peer's evaluations; "solved" is a greedy 100-episode average >= 0.5. (Brax does not expose its
training episodes, so episodes to solve are jaxddpg's only.) Brax's parameters are copied out
at each of its ``EVALS`` evaluations (PPO through its ``policy_params_fn``, SAC through the
checkpoint hook it offers instead) and scored after training, off the clock; jaxddpg's own
greedy evaluation after each chunk stays on its clock.

``brax_peer`` also trains them on Brax's own MuJoCo envs (``env="brax/reacher"``: the env
``envs.brax`` wraps, with the registry's episode length), scored by the same greedy
evaluation of the env jaxddpg trains on: the rows ``benchmarks.suite`` puts beside its Brax
cells.

No JaxMARL IPPO or MAPPO runs here: JaxMARL ships them as scripts in its repository, not in
the pip package, so none is installable. Writes benchmarks/results/peers.json: the learners
this run trained (``--peers``), and those of the file's earlier run with the same seeds that
it did not (each keeps its budget and the machine and date it ran on), and
benchmarks/results/peers.png: each run of the learners trained, its greedy score against
wall-clock seconds (``--plot-only`` redraws it from peers.json for ``--peers``).

``jaxddpg-pbt`` is a population of the fast preset (``PBT``; ``jaxddpg.pbt``) trained as one
run set: its greedy score at an evaluation is its best member's, and the table's held column
is the seconds to the first ``HELD`` streak of any one member (of Brax's learners, of their
own evaluations).

    python -m benchmarks.peers [--seeds 4] [--peers ppo sac jaxddpg-fast jaxddpg jaxddpg-pbt]
                               [--steps ppo=2250000 sac=75000 jaxddpg-fast=90000 jaxddpg=85000 jaxddpg-pbt=60000]
                               [--plot-only]
"""
from __future__ import annotations

import argparse
import contextlib
import time
import types
from pathlib import Path

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import RESULTS, count, machine, read, table, write  # noqa: E402
from envs.adapters.brax import TennisJoint, device_put_replicated_shim  # noqa: E402
from envs import registry  # noqa: E402
from envs.registry import ENVS  # noqa: E402
from jaxddpg import greedy  # noqa: E402
from jaxddpg.config import FAST, Config  # noqa: E402
from jaxddpg.loop import task_of  # noqa: E402
from jaxddpg.runner import run  # noqa: E402

BUDGETS = {"ppo": 2_250_000, "sac": 75_000, "jaxddpg-fast": 90_000, "jaxddpg": 85_000,  # ~100-120 s each on 2 cores
           "jaxddpg-pbt": 60_000}
PBT = dict(size=4, every=5_000)
"""jaxddpg-pbt: a population of the fast preset over its learning rates and tau (``jaxddpg.pbt``)."""
HELD = (2.5, 3)
"""The held mark: a greedy score >= 2.5 at three evaluations in a row."""
EVALS = 12
EPISODES = 100
PPO = dict(episode_length=1000, num_envs=128, batch_size=256, num_minibatches=8, unroll_length=20, num_updates_per_batch=4,
           learning_rate=3e-4, entropy_cost=1e-3, discounting=0.99, normalize_observations=True, reward_scaling=10.0,
           num_eval_envs=32)
SAC = dict(episode_length=1000, num_envs=32, batch_size=256, learning_rate=6e-4, discounting=0.99, normalize_observations=True,
           reward_scaling=10.0, grad_updates_per_step=8, min_replay_size=4096, max_replay_size=500_000, num_eval_envs=32)
PPO_BRAX = {
    "inverted_double_pendulum": dict(num_envs=2048, batch_size=1024, num_minibatches=32, unroll_length=5, num_updates_per_batch=4,
                                     learning_rate=3e-4, entropy_cost=1e-2, discounting=0.97, reward_scaling=10,
                                     normalize_observations=True, action_repeat=1, num_eval_envs=32),
    "reacher": dict(num_envs=2048, batch_size=256, num_minibatches=32, unroll_length=50, num_updates_per_batch=8,
                    learning_rate=3e-4, entropy_cost=1e-3, discounting=0.95, reward_scaling=5, normalize_observations=True,
                    action_repeat=1, num_eval_envs=32),
    "halfcheetah": dict(num_envs=2048, batch_size=512, num_minibatches=32, unroll_length=20, num_updates_per_batch=8,
                        learning_rate=3e-4, entropy_cost=1e-3, discounting=0.95, reward_scaling=1, normalize_observations=True,
                        action_repeat=1, num_eval_envs=32),
}
"""Brax's own PPO settings for its envs (``notebooks/training.ipynb`` in google/brax, whose
budgets are 20M env steps for inverted_double_pendulum and 50M for the others), but the
budget and evaluations, and reacher's action repeat: the notebook's 4 acts on every fourth
step, where the env scored here (Gymnasium's Reacher, 50 steps) and jaxddpg act on every one.
On a Brax env, ``brax_peer("ppo", ...)`` trains with these (the ``PPO`` above is Tennis's)."""


def ppo_steps(env: str) -> int:
    """The fewest env steps Brax's PPO trains ``env`` for at ``EVALS`` evaluations: one of its
    iterations (batch x minibatches x unroll x action repeat env steps) after each but the first."""
    s = ppo_settings(env)
    return (EVALS - 1) * s["batch_size"] * s["num_minibatches"] * s["unroll_length"] * s.get("action_repeat", 1)


_SCORERS: dict = {}


def greedy_score(make_policy, params, key, env: str = "tennis", episodes: int = EPISODES) -> float:
    """The env's task score of the joint policy (Tennis: the Udacity score), averaged over
    ``episodes`` fresh episodes of the env jaxddpg trains on (one compiled evaluation per
    policy factory and env)."""
    entry = ENVS[env]
    if (id(make_policy), env) not in _SCORERS:
        def score(params, keys):
            inference = make_policy(params, deterministic=True)
            policy = lambda obs: inference(obs.reshape(obs.shape[0], -1), keys[0])[0].reshape(obs.shape[0], entry.num_agents, -1)
            return jnp.mean(greedy.play(registry.make(env), entry.task, policy, keys)[0])

        _SCORERS[(id(make_policy), env)] = jax.jit(score)
    return float(_SCORERS[(id(make_policy), env)](params, jax.random.split(key, episodes)))


def brax_environment(env: str):
    """What Brax's trainers step for jaxddpg's ``env``, and its episode length: the joint
    Tennis view, or Brax's own env (the one ``envs.brax`` wraps) with the registry's limit."""
    if env == "tennis":
        return TennisJoint(), PPO["episode_length"]
    if not env.startswith("brax/"):
        raise ValueError(f"env {env!r}: Brax's trainers run here on tennis or a brax/ env")
    from envs.brax import _load

    return _load(env.removeprefix("brax/"))[0], registry.make(env).max_steps


def ppo_settings(env: str) -> dict:
    """Brax's PPO settings for jaxddpg's ``env``: Tennis's ``PPO``, or Brax's own for its env."""
    if env == "tennis":
        return PPO
    if env.removeprefix("brax/") not in PPO_BRAX:
        raise ValueError(f"env {env!r}: Brax's PPO settings are known here for tennis and brax/{', brax/'.join(PPO_BRAX)}")
    return PPO_BRAX[env.removeprefix("brax/")]


@contextlib.contextmanager
def sac_params_hook(record):
    """brax 0.14's ``sac.train`` has no ``policy_params_fn``; its only look at the parameters at
    each evaluation is the checkpoint it writes when given ``checkpoint_logdir``. Inside this
    block that write hands ``(step, params)`` to ``record`` instead of the disk."""
    from brax.training.agents.sac import train as sac

    saved = sac.checkpoint
    sac.checkpoint = types.SimpleNamespace(network_config=lambda **kw: None,
                                           save=lambda path, step, params, config: record(step, params))
    try:
        yield
    finally:
        sac.checkpoint = saved


def brax_peer(name: str, seed: int, budget: int, env: str = "tennis", episodes: int = EPISODES) -> dict:
    """Trains Brax's PPO or SAC on ``env`` with its parameters copied to the host at each of
    its evaluations (with the time), then scores each copy greedily over ``episodes``
    episodes, so scoring is not on the clock."""
    from brax.training.agents.ppo import train as ppo
    from brax.training.agents.sac import train as sac

    environment, length = brax_environment(env)
    start, timeline, snapshots = time.perf_counter(), [], []
    key = jax.random.PRNGKey(10_000 + seed)

    def progress(steps, metrics):
        timeline.append({"env_steps": int(steps), "seconds": round(time.perf_counter() - start, 2),
                         "eval_episode_reward": float(metrics.get("eval/episode_reward", np.nan))})

    def record(steps, params):
        snapshots.append((int(steps), round(time.perf_counter() - start, 2), jax.device_get(params)))

    with device_put_replicated_shim():
        if name == "ppo":
            make_policy, params, _ = ppo.train(environment=environment, num_timesteps=budget, num_evals=EVALS, seed=seed,
                                               progress_fn=progress, policy_params_fn=lambda s, _, p: record(s, p),
                                               **(ppo_settings(env) | {"episode_length": length}))
        else:
            with sac_params_hook(record):
                make_policy, params, _ = sac.train(environment=environment, num_timesteps=budget, num_evals=EVALS,
                                                   seed=seed, progress_fn=progress, checkpoint_logdir="unused",
                                                   **(SAC | {"episode_length": length}))
    wall = round(time.perf_counter() - start, 2)
    timeline += [{"env_steps": s, "seconds": t, "greedy_score": greedy_score(make_policy, p, key, env, episodes)}
                 for s, t, p in snapshots]
    timeline.sort(key=lambda t: (t["seconds"], "greedy_score" in t))
    run = {"seed": seed, "wall_seconds": wall, "timeline": timeline}
    if _mappings_left() < 0.5:  # each train call's programs are new, and each maps its code
        jax.clear_caches()  # so the next call compiles them again
        run["caches_cleared_after"] = True
    return run


def _mappings_left() -> float:
    """The share of this process's memory mappings still free (Linux ``vm.max_map_count``,
    which the code of every compiled program counts against); 1 where unknown."""
    try:
        limit = int(Path("/proc/sys/vm/max_map_count").read_text())
        with open("/proc/self/maps") as maps:
            return 1 - sum(1 for _ in maps) / limit
    except (OSError, ValueError):
        return 1.0


def jaxddpg_peer(preset: str, seed: int, budget: int) -> dict:
    """budget: env steps of the run (each steps every one of its envs)."""
    c = Config(**(FAST if preset == "fast" else {})).replace(total_steps=budget, eval_episodes=EPISODES)
    start = time.perf_counter()
    r = run(c, jax.random.PRNGKey(seed)[None], progress=False, stop_when_solved=False)
    summary = r.summary_of(0, task_of(c))[0]
    timeline = [{"env_steps": int(s), "seconds": round(float(r.seconds_at(int(s))), 2), "greedy_score": float(g)}
                for g, s in zip(r.greedy_score[0], r.greedy_step[0])]
    return {"seed": seed, "wall_seconds": round(time.perf_counter() - start, 2), "timeline": timeline, "summary": summary}


def jaxddpg_pbt_peer(seed: int, budget: int) -> dict:
    """A population of ``PBT['size']`` members (seeds ``size * seed`` on), each ``budget`` env
    steps; its timeline is the best member's greedy score after each chunk, and ``held`` the
    seconds at which some member had scored >= ``HELD[0]`` for ``HELD[1]`` evaluations in a row."""
    from jaxddpg import pbt, space

    c = Config(**FAST).replace(total_steps=budget, eval_episodes=EPISODES)
    pop = pbt.Population(c, space.parse(["lr_actor", "lr_critic", "tau"], c), **PBT, seed=seed, first_seed=PBT["size"] * seed)
    start = time.perf_counter()
    r = pbt.train(pop, progress=False).result
    scores = r.greedy_score  # (members, evaluations)
    timeline = [{"env_steps": int(s), "seconds": round(float(r.seconds_at(int(s))), 2), "greedy_score": float(np.nanmax(g))}
                for g, s in zip(scores.T, r.greedy_step[0])]
    return {"seed": seed, "wall_seconds": round(time.perf_counter() - start, 2), "timeline": timeline,
            "held_scores": scores.tolist()}


def held(run: dict) -> float | None:
    """Seconds to the end of the first ``HELD[1]`` evaluations in a row at >= ``HELD[0]`` (of
    any member, for a population), or None."""
    rows = run.get("held_scores") or [[t.get("greedy_score", -1) for t in run["timeline"] if "greedy_score" in t]]
    times = [t["seconds"] for t in run["timeline"] if "greedy_score" in t]
    ends = []
    for scores in rows:
        streak = 0
        for i, s in enumerate(scores):
            streak = streak + 1 if s is not None and s >= HELD[0] else 0
            if streak == HELD[1]:
                ends.append(times[i])
                break
    return min(ends) if ends else None


def first(timeline, mark: float):
    hit = [t for t in timeline if t.get("greedy_score", -1) >= mark]
    return hit[0] if hit else None


def plot(results: dict, peers: list[str]) -> None:
    """peers.png: every run of ``peers``, its greedy score against wall-clock seconds."""
    from jaxddpg.report import plot_timelines

    runs = {peer: [[(t["seconds"], t["greedy_score"]) for t in r["timeline"] if "greedy_score" in t] for r in results[peer]]
            for peer in peers}
    plot_timelines(RESULTS / "peers.png", runs, HELD[0], f"greedy {EPISODES}-episode average")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=4)
    parser.add_argument("--steps", nargs="+", default=[], metavar="NAME=N", help="env-step budgets, e.g. ppo=3000000")
    parser.add_argument("--peers", nargs="+", default=list(BUDGETS), choices=list(BUDGETS))
    parser.add_argument("--plot-only", action="store_true", help="redraw peers.png from peers.json for --peers; no training")
    args = parser.parse_args()
    if args.plot_only:
        saved = (read("peers") or {}).get("results", {})
        if missing := [p for p in args.peers if p not in saved]:
            parser.error(f"--plot-only: benchmarks/results/peers.json holds no runs of {', '.join(missing)}")
        return plot(saved, args.peers)
    budgets = dict(BUDGETS)
    for item in args.steps:
        name, _, n = item.partition("=")
        if name not in BUDGETS or not n.isdigit() or int(n) < 1:
            parser.error(f"--steps {item!r}: expected NAME=N with NAME one of {list(BUDGETS)} and N >= 1")
        budgets[name] = int(n)
    results, rows = {}, []
    for peer in args.peers:
        runs = []
        for seed in range(args.seeds):
            if peer == "jaxddpg-pbt":
                runs.append(jaxddpg_pbt_peer(seed, budgets[peer]))
            elif peer.startswith("jaxddpg"):
                runs.append(jaxddpg_peer("fast" if peer.endswith("fast") else "default", seed, budgets[peer]))
            else:
                runs.append(brax_peer(peer, seed, budgets[peer]))
            print(peer, seed, runs[-1]["timeline"][-1], flush=True)
        results[peer] = runs
        fmt = lambda xs: ", ".join("-" if x is None else f"{x:.0f}" for x in xs)
        best = [max((t.get("greedy_score", -1) for t in r["timeline"]), default=None) for r in runs]
        rows.append([peer, f"{sum(first(r['timeline'], 0.5) is not None for r in runs)}/{len(runs)}",
                     fmt([(first(r["timeline"], 0.5) or {}).get("seconds") for r in runs]),
                     fmt([(first(r["timeline"], 2.0) or {}).get("seconds") for r in runs]),
                     fmt([held(r) for r in runs]),
                     ", ".join(f"{b:.2f}" for b in best),
                     fmt([r.get("summary", {}).get("solved_episode") for r in runs]),
                     fmt([r.get("summary", {}).get("seconds_to_solve") for r in runs])])
    budgets = {peer: budgets[peer] for peer in args.peers}
    measured = {peer: machine() for peer in args.peers}
    previous = read("peers") or {}
    if previous.get("seeds") == args.seeds:  # keep the learners this run did not train
        for peer, runs in previous["results"].items():
            if peer not in results:
                results[peer], budgets[peer] = runs, previous["budgets"][peer]
                measured[peer] = previous.get("measured", {}).get(peer, previous["machine"])
    write("peers", {"budgets": budgets, "seeds": args.seeds, "episodes_per_evaluation": EPISODES, "ppo": PPO, "sac": SAC,
                    "results": results, "measured": measured})
    plot(results, args.peers)
    print(table(["learner", "greedy 100-episode avg >= 0.5", "s to greedy 0.5", "s to greedy 2.0",
                 f"s to greedy {HELD[0]} held {HELD[1]} evaluations", "best greedy avg",
                 "episodes to solve (training)", "s to solve (training)"], rows))


if __name__ == "__main__":
    main()
