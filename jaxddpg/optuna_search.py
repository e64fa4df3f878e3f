"""``python -m jaxddpg.sweep --search optuna``: an Optuna study whose trials train as one
compiled batch.

``batch`` trials train at once, as the runs of one compiled program (``runner.run``); the
static fields are the study's, the searched ones (``jaxddpg.space``) are traced. After every
chunk each running trial's intermediate value goes to Optuna, and a trial that finished
(solved, out of budget, or pruned) hands its place to the study's next trial through a
``runner.Restart``: the new trial's state is initialised in place, nothing recompiles.

Trial ``n`` trains from ``PRNGKey(n)``. The study is SQLite under ``--out`` (study.db, open it
with ``optuna-dashboard sqlite:///OUT/study.db``): run again, a killed search resumes with
the trials it finished, and those it was running start again with their settings and keys.

Objectives:

- ``solve`` (minimised): the env step in which the trial solved. An unsolved trial is
  censored at the budget: it scores the budget plus the shortfall of its best 100-episode
  average below the target, so it ranks after every solved trial and ahead of the unsolved
  ones that got less far. Its value after each chunk is that score so far.
- ``greedy`` (maximised): the greedy score after the trial's last chunk; after each chunk,
  the greedy score then.
"""
from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import optuna
from optuna.trial import TrialState

from jaxddpg import artifacts, report, space
from jaxddpg.config import Config
from jaxddpg.episodes import episodes, moving_average, solve_step, solved_episode, summarise
from jaxddpg.loop import StepLog, task_of
from jaxddpg.runner import ChunkReport, Restart, check_memory, run
from jaxddpg.space import Dimension

STORAGE = "study.db"
OBJECTIVES = ("solve", "greedy")
SAMPLERS = ("tpe", "random")
PRUNERS = ("median", "none")


@dataclass(frozen=True)
class Study:
    """A search: ``trials`` trials of ``config`` over ``space``, ``batch`` at a time.

    sampler: tpe (random for the first batch, then Optuna's TPE) or random, seeded with
    ``sampler_seed``; pruner: median (Optuna's
    MedianPruner after 5 finished trials and a quarter of the budget) or none; compute: the
    env steps all trials may spend together (None: no cap), after which the running trials
    stop, told as pruned with ``stopped="compute"``, and no new one starts."""

    config: Config
    space: dict[str, Dimension]
    trials: int
    batch: int
    objective: str = "solve"
    sampler: str = "tpe"
    pruner: str = "median"
    sampler_seed: int = 0
    compute: int | None = None

    def __post_init__(self):
        for name, value, allowed in (("objective", self.objective, OBJECTIVES), ("sampler", self.sampler, SAMPLERS),
                                     ("pruner", self.pruner, PRUNERS)):
            if value not in allowed:
                raise ValueError(f"--{name} {value}: expected one of {allowed}")
        if self.objective == "solve" and task_of(self.config).target is None:
            raise ValueError(f"--objective solve: env {self.config.env} has no solve target; use --objective greedy")
        if self.objective == "greedy" and self.config.eval_episodes == 0:
            raise ValueError("--objective greedy needs eval_episodes > 0 (the greedy score after each chunk)")
        if not self.space:
            raise ValueError("--space: nothing to search (the config reads no field with a declared range)")

    def spec(self) -> dict:
        return space.spec("optuna", self)

    def distributions(self) -> dict:
        return {k: optuna.distributions.IntDistribution(int(d.low), int(d.high), log=d.log) if d.integer
                else optuna.distributions.FloatDistribution(d.low, d.high, log=d.log) for k, d in self.space.items()}


def open_study(study: Study, out: Path) -> optuna.Study:
    """The study in ``out``/study.db, created or loaded; trials left running by a killed search
    are failed and queued again with their settings and keys."""
    budget = study.config.total_steps
    sampler = (optuna.samplers.TPESampler(n_startup_trials=study.batch, seed=study.sampler_seed) if study.sampler == "tpe"
               else optuna.samplers.RandomSampler(seed=study.sampler_seed))
    pruner = (optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=budget // 4) if study.pruner == "median"
              else optuna.pruners.NopPruner())
    s = optuna.create_study(storage=f"sqlite:///{out / STORAGE}", study_name="jaxddpg", sampler=sampler, pruner=pruner,
                            direction="minimize" if study.objective == "solve" else "maximize", load_if_exists=True)
    for t in s.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        s.tell(t.number, state=TrialState.FAIL)
        s.enqueue_trial(t.params, user_attrs={"seed": t.user_attrs.get("seed", t.number)})
    return s


def _told(s: optuna.Study) -> list:
    """The trials a search trained and told (complete, pruned, or failed with no episode
    ended; not those a killed search left running)."""
    return [t for t in s.get_trials(deepcopy=False) if t.state.is_finished() and "env_steps" in t.user_attrs]


def finished(s: optuna.Study) -> int:
    return len(_told(s))


def spent(s: optuna.Study) -> int:
    """Env steps the study's trials trained for."""
    return sum(int(t.user_attrs["env_steps"]) for t in _told(s))


@dataclass
class _Trial:
    """One running trial: its Optuna handle, seed, chunk logs so far (each (steps, ...)), the
    (env steps, seconds since it started) after each chunk, and its greedy scores."""

    handle: optuna.Trial
    seed: int
    started: float
    logs: list = dataclasses.field(default_factory=list)
    clock: list = dataclasses.field(default_factory=list)
    greedy: list = dataclasses.field(default_factory=list)


class _Batch:
    """The ``on_chunk`` of a search's run set: reports, prunes, tells and refills."""

    def __init__(self, study: Study, s: optuna.Study, start: float):
        self.study, self.s, self.start, self.running = study, s, start, 0  # running: the running trials' env steps
        self.task, self.budget = task_of(study.config), study.config.total_steps
        self.dists, self.places = study.distributions(), []

    def ask(self) -> tuple[_Trial, np.ndarray, dict]:
        handle = self.s.ask(self.dists)
        seed = int(handle.user_attrs.get("seed", handle.number))
        handle.set_user_attr("seed", seed)
        values = {k: float(int(v) if self.study.space[k].integer else v) for k, v in handle.params.items()}
        return _Trial(handle, seed, time.perf_counter()), np.asarray(jax.random.PRNGKey(seed)), values

    def first(self) -> tuple[np.ndarray, object]:
        """The batch's first trials: keys (batch, 2) and traced values."""
        asked = [self.ask() for _ in range(min(self.study.batch, self.left()))]
        self.places = [t for t, _, _ in asked]
        return np.stack([k for _, k, _ in asked]), space.hyper_of(self.study.config, [v for _, _, v in asked])

    def left(self) -> int:
        """Trials still to start: none once the compute cap is spent."""
        if self.study.compute is not None and spent(self.s) + self.running >= self.study.compute:
            return 0
        return self.study.trials - finished(self.s) - sum(t is not None for t in self.places)

    def __call__(self, chunk: ChunkReport):
        now = time.perf_counter()
        done = []
        self.running = sum(int(chunk.carry.step[i]) for i, t in enumerate(self.places) if t is not None)
        capped = self.study.compute is not None and spent(self.s) + self.running >= self.study.compute
        for i, trial in enumerate(self.places):
            if trial is None:
                continue
            trial.logs.append(jax.tree.map(lambda x: x[i, : chunk.stepped[i]], chunk.log))
            steps = int(chunk.carry.step[i])
            trial.clock.append((steps, now - trial.started))
            trial.greedy.append(float(chunk.greedy[0][i]))
            solved = int(chunk.carry.solved_episode[i]) >= 0
            value = self._value(trial)
            if (self.study.objective == "solve" and solved) or steps >= self.budget:
                done.append((i, TrialState.COMPLETE if value is not None else TrialState.FAIL, value))
            else:
                if value is not None:
                    trial.handle.report(value, steps)
                if capped:
                    trial.handle.set_user_attr("stopped", "compute")
                    done.append((i, TrialState.PRUNED if value is not None else TrialState.FAIL, value))
                elif value is not None and trial.handle.should_prune():
                    done.append((i, TrialState.PRUNED, value))
        if not done:
            return None
        runs, keys, values, halt = [], [], [], []
        for i, state, value in done:
            self._finish(self.places[i], state, value, now)
            self.places[i] = None
            self.running -= int(chunk.carry.step[i])
            if self.left() > 0:
                self.places[i], key, vs = self.ask()
                runs.append(i), keys.append(key), values.append(vs)
            else:
                halt.append(i)
        hyper = space.hyper_of(self.study.config, values)
        return Restart(np.asarray(runs, np.int64), np.asarray(keys, np.uint32).reshape(len(runs), 2), hyper,
                       np.asarray(halt, np.int64))

    def _log(self, trial: _Trial) -> StepLog:
        return jax.tree.map(lambda *xs: np.concatenate(xs), *trial.logs)

    def _value(self, trial: _Trial) -> float | None:
        """The trial's objective so far (None: no value yet, no episode has ended)."""
        if self.study.objective == "greedy":
            return trial.greedy[-1] if np.isfinite(trial.greedy[-1]) else None
        log = self._log(trial)
        scores, _ = episodes(log.done, log.score, log.length)
        step = solve_step(log.done, solved_episode(scores, self.task))
        if step is not None:
            return float(step)
        if not len(scores):
            return None
        best = float(moving_average(scores, self.task.window).max())
        return float(self.budget + max(self.task.target - best, 0.0))

    def _finish(self, trial: _Trial, state: TrialState, value: float | None, now: float) -> None:
        log, (steps, seconds) = self._log(trial), np.asarray(trial.clock).T
        at = lambda step: float(np.interp(step, np.concatenate([[0], steps]), np.concatenate([[0], seconds])))
        greedy = (np.asarray(trial.greedy), steps.astype(np.int64))
        summary, _, _ = summarise(log, self.task, int(steps[-1]), float(seconds[-1]), 0.0, at, greedy)
        keep = {k: summary[k] for k in ("solved_episode", "solve_step", "episodes", "final_avg100", "max_avg100",
                                        "final_greedy_score", "max_greedy_score", "env_steps", "wall_seconds")}
        for k, v in keep.items():
            trial.handle.set_user_attr(k, v)
        trial.handle.set_user_attr("finished_at_seconds", round(now - self.start, 2))
        trial.handle.set_user_attr("greedy_scores", [round(g, 4) if np.isfinite(g) else None for g in trial.greedy])
        self.s.tell(trial.handle, value if state == TrialState.COMPLETE else None, state=state)
        shown = "" if value is None else f" value {value:.6g}"
        print(f"trial {trial.handle.number} {state.name.lower()}{shown} after {keep['env_steps']:,} env steps "
              f"({', '.join(f'{k}={v:.3g}' for k, v in trial.handle.params.items())})", flush=True)


def search(study: Study, out: Path, progress: bool = True) -> optuna.Study:
    """Runs (or resumes) ``study`` in ``out``; writes trials.csv and history.png; returns the
    Optuna study."""
    check_memory(study.config, study.batch)
    Path(out).mkdir(parents=True, exist_ok=True)
    s = open_study(study, Path(out))
    start = time.perf_counter()
    while finished(s) < study.trials and (study.compute is None or spent(s) < study.compute):
        batch = _Batch(study, s, start)
        keys, hyper = batch.first()
        print(f"optuna: {finished(s)} of {study.trials} trials done; {len(keys)} start as one batch", flush=True)
        run(study.config, keys, hyper, stop_when_solved=study.objective == "solve", progress=progress, on_chunk=batch)
    write_outputs(s, out, study)
    return s


def trial_rows(s: optuna.Study) -> list[dict]:
    """One row per trial: number, state, value, seed, the searched values and what the trial
    logged (its greedy scores, a list, stay in the study)."""
    return [{"trial": t.number, "state": t.state.name.lower(), "value": t.value, **t.params,
             **{k: v for k, v in t.user_attrs.items() if k != "greedy_scores"}} for t in s.get_trials(deepcopy=False)]


def write_outputs(s: optuna.Study, out: Path, study: Study) -> None:
    rows = trial_rows(s)
    report.write_csv(out / "trials.csv", rows)
    done = [r for r in rows if r["state"] == "complete"]
    if not done:
        return
    values = [r["value"] for r in done]
    report.plot_history(out / "history.png", [r["trial"] for r in done], values, study.objective == "solve",
                        "env step solved (unsolved: budget + shortfall)" if study.objective == "solve" else "final greedy score")
    artifacts.atomic_write(out / "best.json", json.dumps({"trial": s.best_trial.number, "value": s.best_value,
                                                          "params": s.best_params}, indent=2))
