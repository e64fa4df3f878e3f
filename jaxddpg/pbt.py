"""``python -m jaxddpg.sweep --search pbt``: population-based training (Jaderberg et al. 2017)
in the compiled loop.

The population is one run set (``runner.run``): member ``m`` trains from ``PRNGKey(first_seed
+ m)`` with its own traced values. Every ``every`` env steps (at a chunk's end) the members that are
ready, those with a full window of episodes since they last changed, are ranked by fitness
(their 100-episode average, or their greedy score). Each of the bottom ``fraction`` copies the
whole agent state of a member drawn uniformly from the top ``fraction`` (networks, targets,
optimiser and noise states: ``runner.Exploit``, one program over the stacked state, across
the devices), and its replay buffer too with ``replay="donor"``; then each of its searched
fields is resampled from its range with probability ``resample``, or else multiplied by 0.8
or 1.2, within its range (``jaxddpg.space``). Its env, key and episode record stay its own.

Each step's draws come from ``(seed, env step)``, and the steps so far are in lineage.csv, so
a killed population, run again, resumes from its checkpoint to the same numbers.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

from jaxddpg import report, space
from jaxddpg.config import Config
from jaxddpg.episodes import moving_average
from jaxddpg.loop import task_of
from jaxddpg.runner import ChunkReport, Exploit, check_memory, run
from jaxddpg.space import Dimension

FITNESS = ("avg100", "greedy")
REPLAYS = ("own", "donor")
LINEAGE = "lineage.csv"
CHECKPOINT = "pbt.ckpt.npz"


@dataclass(frozen=True)
class Population:
    """size members of ``config`` over ``space``, a PBT step every ``every`` env steps.

    init: prior (each member's values drawn from the ranges) or config (member 0 keeps the
    config's values, the others start from them explored once); seed: the PBT draws';
    member m trains on seed ``first_seed + m``."""

    config: Config
    space: dict[str, Dimension]
    size: int = 8
    every: int = 10_000
    fitness: str = "avg100"
    replay: str = "own"
    fraction: float = 0.2
    resample: float = 0.25
    init: str = "prior"
    seed: int = 0
    first_seed: int = 0

    def __post_init__(self):
        for name, value, allowed in (("pbt-fitness", self.fitness, FITNESS), ("pbt-replay", self.replay, REPLAYS),
                                     ("pbt-init", self.init, ("prior", "config"))):
            if value not in allowed:
                raise ValueError(f"--{name} {value}: expected one of {allowed}")
        if self.size < 2:
            raise ValueError(f"--population {self.size}: needs at least 2 members")
        if self.every < 1 or self.every % self.config.chunk_steps:
            raise ValueError(f"--pbt-every {self.every}: must be a positive multiple of chunk_steps={self.config.chunk_steps}")
        if not 0 < self.fraction <= 0.5:
            raise ValueError(f"--pbt-fraction {self.fraction}: must be in (0, 0.5]")
        if not 0 <= self.resample <= 1:
            raise ValueError(f"--pbt-resample {self.resample}: must be in [0, 1]")
        if self.fitness == "greedy" and self.config.eval_episodes == 0:
            raise ValueError("--pbt-fitness greedy needs eval_episodes > 0 (the greedy score after each chunk)")
        if not self.space:
            raise ValueError("--space: nothing to search (the config reads no field with a declared range)")

    def spec(self) -> dict:
        return space.spec("pbt", self)

    def rng(self, step: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, step])

    def draw(self, rng: np.random.Generator, name: str) -> float:
        d = self.space[name]
        x = math.exp(rng.uniform(math.log(d.low), math.log(d.high))) if d.log else rng.uniform(d.low, d.high)
        return d.clip(x)

    def explore(self, rng: np.random.Generator, values: dict[str, float]) -> dict[str, float]:
        """Each field resampled (probability ``resample``) or scaled by 0.8 or 1.2, within its range."""
        return {k: self.draw(rng, k) if rng.uniform() < self.resample else self.space[k].clip(v * rng.choice([0.8, 1.2]))
                for k, v in values.items()}

    def initial(self) -> list[dict[str, float]]:
        """Each member's starting values."""
        rng = self.rng(0)
        if self.init == "prior":
            return [{k: self.draw(rng, k) for k in self.space} for _ in range(self.size)]
        start = {k: float(getattr(self.config, k)) for k in self.space}
        return [start] + [self.explore(rng, start) for _ in range(self.size - 1)]


class _Steps:
    """The ``on_chunk`` of a population: a PBT step every ``every`` env steps. ``rows``: the
    lineage so far; resumed, those of lineage.csv up to the checkpoint."""

    def __init__(self, pop: Population, out: Path | None):
        self.pop, self.out, self.task = pop, out, task_of(pop.config)
        self.values, self.rows, self.since = pop.initial(), [], {}  # since: each member's episodes at its last change
        self._saved = _read_rows(out) if out is not None else []

    def _resume(self, before: int) -> None:
        """Takes up lineage.csv's rows of the steps before env step ``before``."""
        for text in self._saved:
            r = {"member": int(text["member"]), "step": int(text["step"]), "donor": int(text["donor"]) if text["donor"] else "",
                 "ready": text["ready"] == "True", "fitness": float(text["fitness"]) if text["fitness"] else None,
                 "episodes": int(text["episodes"]), **{k: float(text[k]) for k in self.pop.space}}
            if r["step"] < before:
                self.values[r["member"]] = {k: r[k] for k in self.pop.space}
                if r["donor"] != "":
                    self.since[r["member"]] = r["episodes"]
                self.rows.append(r)
        self._saved = []

    def __call__(self, chunk: ChunkReport):
        step = chunk.steps_done
        if self._saved:
            self._resume(step)
        if step % self.pop.every or step >= self.pop.config.total_steps:  # none after the last chunk
            return None
        episodes = chunk.carry.episodes.astype(np.int64)
        full = episodes >= self.task.window  # the ring holds a whole window of this member's scores
        fitness = (np.asarray(chunk.greedy[0], np.float64) if self.pop.fitness == "greedy"
                   else np.where(full, np.asarray(chunk.carry.recent, np.float64).mean(1), np.nan))
        ready = np.array([episodes[m] - self.since.get(m, 0) >= self.task.window for m in range(self.pop.size)]) & np.isfinite(fitness)
        rng = self.pop.rng(step)
        members = np.flatnonzero(ready)
        k = min(max(1, int(len(members) * self.pop.fraction)), len(members) // 2)
        order = members[np.argsort(fitness[members], kind="stable")]  # worst first
        donors = {int(m): int(rng.choice(order[-k:])) for m in order[:k]} if k else {}
        for m, d in donors.items():
            self.values[m] = self.pop.explore(rng, self.values[d])
            self.since[m] = int(episodes[m])
        for m in range(self.pop.size):
            self.rows.append({"member": m, "step": step, "donor": donors.get(m, ""), "ready": bool(ready[m]),
                              "fitness": round(float(fitness[m]), 4) if np.isfinite(fitness[m]) else None,
                              "episodes": int(episodes[m]), **self.values[m]})
        if self.out is not None:
            report.write_csv(self.out / LINEAGE, self.rows)
        if not donors:
            return None
        dst = np.asarray(list(donors), np.int64)
        return Exploit(dst, np.asarray([donors[m] for m in dst], np.int64), space.hyper_of(self.pop.config, self.values),
                       replay=self.pop.replay == "donor")


def _read_rows(out: Path) -> list[dict]:
    path = Path(out) / LINEAGE
    if not path.exists():
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


class Trained(NamedTuple):
    """A population's run set (``runner.RunResult``), one summary row per member (its final
    searched values and ``episodes.summarise``'s summary), and the lineage rows."""

    result: object
    members: list[dict]
    lineage: list[dict]


def train(pop: Population, out: Path | None = None, progress: bool = True, checkpoint_seconds: float = 60.0) -> Trained:
    """Trains (or, from ``out``'s checkpoint, resumes) the population. With ``out``:
    lineage.csv after every PBT step, pbt.ckpt.npz, and at the end summary.csv, lineage.png
    and fitness.png."""
    check_memory(pop.config, pop.size)
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    steps = _Steps(pop, None if out is None else Path(out))
    keys = np.stack([np.asarray(jax.random.PRNGKey(pop.first_seed + m)) for m in range(pop.size)])
    result = run(pop.config, keys, space.hyper_of(pop.config, pop.initial()), stop_when_solved=False, progress=progress,
                 checkpoint=None if out is None else Path(out) / CHECKPOINT, checkpoint_seconds=checkpoint_seconds,
                 resume=True, on_chunk=steps)
    if steps._saved:  # resumed at the end: no chunk left to run
        steps._resume(result.env_steps + 1)
    task = task_of(pop.config)
    members = [{"member": m, **steps.values[m], **result.summary_of(m, task)[0]} for m in range(pop.size)]
    if out is not None:
        report.write_csv(Path(out) / "summary.csv", members)
        report.plot_lineage(Path(out) / "lineage.png", {k: d.log for k, d in pop.space.items()}, steps.rows, pop.size)
        curves = [moving_average(result.summary_of(m, task)[1], task.window) for m in range(pop.size)]
        report.plot_run_averages(Path(out) / "fitness.png", curves, [f"member {m}" for m in range(pop.size)],
                                 "PBT members' 100-episode averages", task.target)
    return Trained(result, members, steps.rows)
