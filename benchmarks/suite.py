"""Published numbers beside ours: env x algorithm, on other people's benchmarks, same env,
same budget, many seeds.

Each cell (``CELLS``) trains --seeds seeds of one algorithm on one env with the
hyperparameters of the published run it stands beside, at the published budget and, with
--long K, at K times it (env steps of one env, as the sources count them: a cell of many
envs per seed spreads them over its envs). After every chunk it plays ``EVAL_EPISODES``
noise-free episodes of each seed's policy (the model cards report a deterministic policy's
mean return over 10). Per cell and budget: the IQM [95% bootstrap] of the final greedy
return over seeds; where the source gives a line, the Kaplan-Meier median env steps and wall
seconds to the first greedy return at or above it (seeds that never reach it censored at the
budget; the seconds are those of the whole run set, its seeds sharing the cores, compile
included); on a competitive env (its task's teams; the greedy return reads the first team),
each team's IQM of its last training-window average; and the anchor's own number and
source, or, where the anchor is a peer trained here (Brax's own trainers on Brax's envs),
the peer's same measures, each seed trained alone (PPO at env steps of its own,
``Cell.peer_steps``). rejax's TD3 and
SAC on the Pendulum cells join the table where ``benchmarks.rejax_pendulum`` (in a venv of
its own) has run. Writes benchmarks/results/suite.json (each cell with the machine it ran
on), a table and suite.png (the greedy curves). The file keeps what a stopped run measured
(jaxddpg's half of a cell, then each peer seed as it finishes); --resume goes on from there
on the same machine, for cells whose peer takes longer than one sitting.

    python -m benchmarks.suite [--seeds 8] [--long 10] [--cells pendulum-td3 reacher-sac ...] [--total-steps N]
                               [--resume]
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

from benchmarks.common import RESULTS, count, machine, read, table, write  # noqa: E402
from benchmarks.peers import SAC, brax_peer, ppo_steps  # noqa: E402
from envs.registry import ENVS  # noqa: E402
from jaxddpg import Config, report  # noqa: E402
from jaxddpg.loop import task_of  # noqa: E402
from jaxddpg.runner import run  # noqa: E402
from jaxddpg.stats import iqm_interval, kaplan_meier  # noqa: E402

EVAL_EPISODES = 10
EVALUATIONS = 20
"""Greedy evaluations per run: a chunk is budget / EVALUATIONS env steps."""


@dataclass(frozen=True)
class Cell:
    """One row: ``config`` is the published run's hyperparameters in jaxddpg's fields (its
    budget as total_steps); ``anchor``: its published number as printed, ``source``: where;
    ``peer``: Brax's trainer ("sac" or "ppo", ``benchmarks.peers``) trained on the same env,
    budget, seeds and machine, whose measured row stands beside ours as the anchor."""

    config: Config
    threshold: float | None
    """The published line a greedy return is timed to; None where the source prints none."""
    anchor: str
    source: str
    peer: str | None = None
    peer_steps: int | None = None
    """The peer's env steps at the cell's budget, where they are not the cell's: on-policy PPO
    needs more env steps for the same work (scaled with the budget by --long and --total-steps)."""
    settings: str = ""
    """What sets the row's hyperparameters apart, where two rows share an env and algorithm."""

    @property
    def budget(self) -> int:
        """The published budget in env steps of one env, as the sources and Brax count them:
        ``config.total_steps`` steps of all its ``num_envs`` envs."""
        return self.config.total_steps * self.config.num_envs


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
# Brax's MuJoCo envs: SB3's SAC defaults (lr 3e-4, batch 256, tau 0.005, 256-256, the
# temperature from 1), after 1,000 random steps and with a 200k buffer, against Brax's own
# sac.train (benchmarks.peers: its settings, the registry's episode length) on the same seeds,
# budget and machine; the thresholds are Gymnasium's v5 registrations.
_SB3_SAC = dict(algorithm="sac", batch_size=256, tau=0.005, norm="none", grad_clip=0.0, lr_actor=3e-4, lr_critic=3e-4,
                hidden=(256, 256), buffer_size=200_000, learning_starts=1000, alpha_init=1.0)
_BRAX = (("reacher", 20_000), ("inverted_double_pendulum", 20_000), ("halfcheetah", 50_000))
"""Brax's envs and their budgets in env steps."""
_BRAX_LAYOUT = dict(num_envs=32, updates_per_step=8, learning_starts=128)
"""sac.train's layout (``benchmarks.peers.SAC``): 32 envs per seed, 8 updates after each step
of them (one per 4 env steps), learning from 4,096 env steps."""


_BRAX_RATES = dict(lr_actor=6e-4, lr_critic=6e-4, alpha_init=0.1)
"""sac.train's learning rate (``benchmarks.peers.SAC``), and its reward scaling of 10 as the
temperature's start: with rewards x10, Q and the soft target scale by 10 but the entropy term
does not, so alpha 1 there weighs as alpha 0.1 here (Adam's steps do not see the scale)."""


def _beside_brax(env: str, settings: str = "", peer: str = "sac", peer_steps: int | None = None, **config) -> Cell:
    return Cell(Config(env=f"brax/{env}", **(_SB3_SAC | config)), ENVS[f"brax/{env}"].task.target,
                f"Brax {peer}.train, timed here", f"brax.training.agents.{peer} (benchmarks/peers.py)", peer=peer,
                peer_steps=peer_steps, settings=settings)


CELLS |= {f"{env}-sac": _beside_brax(env, total_steps=steps) for env, steps in _BRAX}
_CHUNK = _BRAX_LAYOUT["num_envs"] * EVALUATIONS
_IN_LAYOUT = {env: dict(total_steps=-(-steps // _CHUNK) * EVALUATIONS, **_BRAX_LAYOUT) for env, steps in _BRAX}
"""sac.train's layout, each budget rounded up to whole chunks of 32 envs."""
for env in _IN_LAYOUT:
    CELLS[f"{env}-sac-32envs"] = _beside_brax(env, **_IN_LAYOUT[env])
    CELLS[f"{env}-sac-brax"] = _beside_brax(env, "sac.train's rates", **_IN_LAYOUT[env], **_BRAX_RATES)
# Brax's PPO beside the same rows, at its own settings for each env (``peers.PPO_BRAX``) and
# the fewest env steps its evaluations allow (``peers.ppo_steps``): one of its iterations is
# already more than a row's budget.
for env in _IN_LAYOUT:
    CELLS[f"{env}-sac-ppo"] = _beside_brax(env, "sac.train's rates", "ppo", ppo_steps(f"brax/{env}"), **_IN_LAYOUT[env],
                                           **_BRAX_RATES)

# JaxMARL's MPE: its IPPO and MAPPO baselines train simple_spread for 2M env steps (its
# baselines/IPPO/config/ippo_rnn_mpe.yaml and MAPPO/config/mappo_homogenous_rnn_mpe.yaml) and
# publish their returns only as plots, so these rows have no line to time and no printed
# number beside them. The multi-agent learners at their defaults, in a many-env layout.
_MPE = ("simple_spread", "simple_reference", "simple_tag", "simple_adversary")
_MPE_LAYOUT = dict(num_envs=128, total_steps=2_000_000 // 128)
"""128 envs per seed, one update per step of them: JaxMARL's 2M env steps in 15,625 updates,
near MADDPG's own rate (openai/maddpg, maddpg/trainer/maddpg.py: one update per 100 env steps)."""
for env in _MPE:
    for algorithm in ("maddpg", "masac"):
        CELLS[f"{env}-{algorithm}"] = Cell(Config(algorithm=algorithm, env=f"jaxmarl/MPE_{env}_v3", **_MPE_LAYOUT), None,
                                           "JaxMARL IPPO/MAPPO: plots only",
                                           "JaxMARL pull request 77 and arXiv 2311.10090 (figures)")


def _reaching(final: list[float], first: list[tuple[int, float] | None], total_steps: int, wall: list[float]) -> dict:
    """The IQM [95%] of the final greedy returns, and the Kaplan-Meier median env steps and
    seconds to the threshold over seeds (``first``: each seed's (env step, seconds) at its
    first greedy return at or above it, None: censored at the budget and its ``wall``)."""
    reached = [f is not None for f in first]
    steps = kaplan_meier([f[0] if f else total_steps for f in first], reached)
    seconds = kaplan_meier([f[1] if f else w for f, w in zip(first, wall)], reached)
    return {"final_greedy": final, "first_step_at_threshold": [f and f[0] for f in first],
            "final_iqm": iqm_interval(final)._asdict(), "reached": int(sum(reached)), "km_median_steps": steps.median,
            "km_median_seconds": seconds.median}


def measure(cell: Cell, seeds: int, total_steps: int, keep=lambda m: None, earlier: dict | None = None) -> dict:
    """Trains ``seeds`` seeds of the cell's config for ``total_steps`` env steps of one env (a
    multiple of its ``num_envs`` * ``EVALUATIONS``), then the cell's peer on the same seeds and
    budget, one seed at a time, handing what is measured so far to ``keep`` after each, so a
    stopped run keeps it. ``earlier``: such a stopped run's record (``resumable``), whose
    jaxddpg half, machine and finished peer seeds (each with its date) are kept and not
    trained again. Env steps in the result count one env's steps, as the peer's do."""
    n = cell.config.num_envs
    c = cell.config.replace(total_steps=total_steps // n, chunk_steps=total_steps // n // EVALUATIONS, eval_episodes=EVAL_EPISODES)
    out = {k: v for k, v in earlier.items() if k != "cell"} if earlier else _ours(cell, c, seeds, total_steps)
    if cell.peer:
        steps = total_steps if cell.peer_steps is None else -(-cell.peer_steps * total_steps // cell.budget)
        runs = list(out.get("peer", {}).get("runs", []))
        for seed in range(len(runs), seeds):
            keep(out)
            runs.append({**brax_peer(cell.peer, seed, steps, c.env, EVAL_EPISODES), "date": machine()["date"]})
            scored = [[t for t in p["timeline"] if "greedy_score" in t] for p in runs]
            hits = [next(((t["env_steps"], t["seconds"]) for t in ts if t["greedy_score"] >= cell.threshold), None)
                    for ts in scored]
            out["peer"] = {"trainer": cell.peer, "total_steps": steps, "seeds": len(runs),
                           **_reaching([ts[-1]["greedy_score"] for ts in scored], hits, steps, [p["wall_seconds"] for p in runs]),
                           "runs": runs}
    return out


def _ours(cell: Cell, c: Config, seeds: int, total_steps: int) -> dict:
    """jaxddpg's half of a cell: ``c`` (the cell's config in chunks) trained on ``seeds`` seeds
    as one run set, and its measures."""
    n = cell.config.num_envs
    r = run(c, np.stack([jax.random.PRNGKey(s) for s in range(seeds)]), progress=True, stop_when_solved=False)
    first = []
    for i in range(seeds):
        hit = np.nonzero(r.greedy_score[i] >= cell.threshold)[0] if cell.threshold is not None else []
        first.append((int(r.greedy_step[i, hit[0]]) * n, float(r.seconds_at(int(r.greedy_step[i, hit[0]])))) if len(hit) else None)
    reaching = _reaching([float(x) for x in r.greedy_score[:, -1]], first, total_steps, [r.wall_seconds] * seeds)
    if cell.threshold is None:  # nothing to reach
        reaching.update(reached=None, km_median_steps=None, km_median_seconds=None)
    task = task_of(c)
    if task.teams:  # a competitive task's sides, apart: each seed's last training-window average
        summaries = [r.summary_of(i, task)[0] for i in range(seeds)]
        reaching["teams"] = {name: iqm_interval([s[f"final_avg100_{name}"] for s in summaries])._asdict()
                             for name, _ in task.teams}
    return {"total_steps": total_steps, "seeds": seeds, **reaching,
            "wall_seconds": r.wall_seconds, "compile_seconds": r.compile_seconds,
            "env_steps_per_second_per_run": total_steps / max(r.wall_seconds - r.compile_seconds, 1e-9),
            "greedy_curve": {"env_steps": (r.greedy_step[0] * n).tolist(), "returns": r.greedy_score.tolist()}}


def resumable(key: str, kept: dict | None, seeds: int, here: dict) -> dict | None:
    """What ``--resume`` keeps of the record ``kept`` under ``key``: all of it where its run
    has the same seeds and ran on this machine (``here``, ``machine()``), None where there is
    none; a record from another machine or seed count is refused, its seconds would not compare."""
    if kept is None:
        return None
    if kept["seeds"] != seeds:
        raise SystemExit(f"--resume: {key} was measured on {kept['seeds']} seeds, not {seeds}; give --seeds {kept['seeds']}")
    ran = kept.get("machine") or {}
    if (ran.get("cpu"), ran.get("isa"), ran.get("cores")) != (here["cpu"], here["isa"], here["cores"]):
        raise SystemExit(f"--resume: {key} was measured on {ran.get('cpu')} ({ran.get('isa')}, {ran.get('cores')} cores), "
                         f"not this {here['cpu']} ({here['isa']}, {here['cores']} cores); run it again without --resume")
    if ran.get("cholesky", "lapack") != here["cholesky"]:  # records from before the key factored with LAPACK
        raise SystemExit(f"--resume: {key} was measured with {ran.get('cholesky', 'lapack')}'s Cholesky, not "
                         f"{here['cholesky']}'s (jaxddpg.cholesky); run it again without --resume")
    return kept


def _shown(v, fmt: str) -> str:
    return "-" if v is None else fmt.format(v)


def _iqm(m: dict) -> str:
    """IQM [low, high]: whole numbers from 100 up, else 3 significant digits."""
    f = lambda v: "-" if v is None else f"{v:.0f}" if abs(v) >= 100 else f"{v:.3g}"
    iq = m["final_iqm"]
    return f"{f(iq['value'])} [{f(iq['low'])}, {f(iq['high'])}]"


def row(name: str, cell: Cell, m: dict) -> list:
    anchor = cell.anchor if m["total_steps"] == cell.budget else "-"
    if "peer" in m:  # a peer timed here: its own measured numbers
        p = m["peer"]
        at = f" at {p['total_steps']:,} env steps" if p.get("total_steps", m["total_steps"]) != m["total_steps"] else ""
        ran = p.get("seeds", m["seeds"])
        so_far = f" ({ran} of {m['seeds']} seeds so far)" if ran < m["seeds"] else ""
        anchor = (f"Brax {p['trainer']}{at}{so_far}: {_iqm(p)}, {p['reached']}/{ran} reach it, KM median "
                  f"{_shown(p['km_median_seconds'], '{:.0f}')} s")
    elif cell.peer:
        anchor = f"Brax {cell.peer}: its run stopped before it finished"
    notes = [f"{cell.config.num_envs} envs per seed"] * (cell.config.num_envs > 1) + [cell.settings] * bool(cell.settings)
    return _columns(cell.config.env, cell.config.algorithm + (f" ({', '.join(notes)})" if notes else ""), m, anchor, cell.source)


def _columns(env: str, algorithm: str, m: dict, anchor: str, source: str) -> list:
    ran = m.get("machine")
    reached = "-" if m["reached"] is None else f"{m['reached']}/{m['seeds']}"
    teams = ", ".join(f"{name} {_iqm({'final_iqm': iq})}" for name, iq in m.get("teams", {}).items())
    final = _iqm(m) + (f" (greedy, {next(iter(m['teams']))}); the last {ENVS[env].task.window} training episodes: {teams}"
                       if teams else "")
    return [env, algorithm, f"{m['total_steps']:,}", f"{m['seeds']}", final, reached,
            _shown(m["km_median_steps"], "{:,.0f}"), _shown(m["km_median_seconds"], "{:.0f}"), anchor, source,
            f"{ran['cpu']}, {ran['isa']}, {ran['date']}" if ran else "-"]


def rejax_rows() -> list:
    """The rows of rejax's runs on the Pendulum cells (``benchmarks.rejax_pendulum``, in its own
    venv), where it has run: the same measures, the seeds trained as one vmapped program."""
    rows = []
    for name, m in ((read("rejax_pendulum") or {}).get("cells") or {}).items():
        first = [None if f is None else (f, t) for f, t in zip(m["first_step_at_threshold"], m["seconds_at_threshold"])]
        measured = {**m, **_reaching(m["final_greedy"], first, m["total_steps"], [m["wall_seconds"]] * m["seeds"])}
        where = f"{m['machine']['cpu']}, {m['machine']['isa']}, {m['machine']['date']}"
        rows.append(_columns(CELLS[name].config.env, f"rejax {CELLS[name].config.algorithm}", measured, "-",
                             f"rejax {m['versions']['rejax']}, timed here ({where}; benchmarks/rejax_pendulum.py)"))
    return rows


def plot(results: dict) -> None:
    """benchmarks/results/suite.png: per env, each cell's greedy return over env steps (the
    median and IQR band over its seeds) and the threshold; cells measured before the curves
    were kept are left out."""
    panels: dict = {}
    for key, m in results.items():
        if "greedy_curve" in m and m["cell"] in CELLS:
            cell = CELLS[m["cell"]]
            threshold, curves = panels.setdefault(cell.config.env, (cell.threshold, {}))
            curves[f"{cell.config.algorithm}, {m['seeds']} seeds ({key})"] = (m["greedy_curve"]["env_steps"],
                                                                           m["greedy_curve"]["returns"])
    if panels:
        report.plot_curve_panels(RESULTS / "suite.png", panels, "env steps", f"greedy return, {EVAL_EPISODES} episodes")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--long", type=count, default=None, help="also run each cell at this many times its budget")
    parser.add_argument("--cells", nargs="+", choices=list(CELLS), default=list(CELLS))
    parser.add_argument("--total-steps", type=count, default=None,
                        help="run each cell at this many env steps instead of its budget (a look, not a row beside the anchor)")
    parser.add_argument("--resume", action="store_true",
                        help="keep what a stopped run of the same cells, budgets and seeds measured on this machine, "
                             "and train only the rest")
    args = parser.parse_args()
    for name in args.cells if args.total_steps is not None else ():
        unit = CELLS[name].config.num_envs * EVALUATIONS
        if args.total_steps < unit or args.total_steps % unit:
            parser.error(f"--total-steps {args.total_steps}: {name} needs a positive multiple of {unit} "
                         f"({EVALUATIONS} evaluations x num_envs={CELLS[name].config.num_envs})")
    sac_peered = [n for n in args.cells if CELLS[n].peer == "sac"]
    if args.total_steps is not None and sac_peered:
        if args.total_steps <= SAC["min_replay_size"]:
            parser.error(f"--total-steps {args.total_steps}: Brax's sac.train, the peer of {', '.join(sac_peered)}, "
                         f"fills {SAC['min_replay_size']} env steps before it learns; give more")
    results = (read("suite") or {}).get("cells", {})  # the cells and budgets this run does not measure are kept
    here = machine()
    todo = [(name, (args.total_steps or CELLS[name].budget) * k) for name in args.cells
            for k in [1] + ([args.long] if args.long else [])]
    earlier = {f"{n}@{b}": resumable(f"{n}@{b}", results.get(f"{n}@{b}"), args.seeds, here) if args.resume else None
               for n, b in todo}  # every refusal before any training
    for name, budget in todo:
        def keep(m: dict, key: str = f"{name}@{budget}") -> None:  # a stopped run keeps what it measured
            results[key] = {"cell": name, "machine": machine(), **m}
            write("suite", {"eval_episodes": EVAL_EPISODES, "cells": results})

        keep(measure(CELLS[name], args.seeds, budget, keep, earlier[f"{name}@{budget}"]))
        print(row(name, CELLS[name], results[f"{name}@{budget}"]), flush=True)
    plot(results)
    rows = [row(m["cell"], CELLS[m["cell"]], m) for m in results.values() if m["cell"] in CELLS] + rejax_rows()
    print(table(["env", "algorithm", "env steps", "seeds", "final greedy return, IQM [95%]", "seeds reaching the threshold",
                 "KM median env steps to it", "KM median s to it", "published", "source", "ran on"], rows))


if __name__ == "__main__":
    main()
