"""Per-episode results from per-step scan logs, and one run's summary (host side, numpy).

The solve rule is the env's task (``envs.registry.Task``): for Tennis the first 100-episode
average of the max-over-agents score that reaches 0.5.
"""
from __future__ import annotations

import numpy as np

from envs.registry import ENVS, Task

TENNIS = ENVS["tennis"].task


def episodes(done: np.ndarray, score: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scores and lengths of finished episodes, in the order the scan recorded them.

    done, score, length: (steps, num_envs) of one run; episodes are ordered by step, then env.
    """
    done = np.asarray(done, bool)
    return np.asarray(score)[done], np.asarray(length)[done]


def episode_returns(log) -> np.ndarray:
    """Each finished episode's per-agent returns (episodes, agents), in episode order."""
    return np.asarray(log.returns)[np.asarray(log.done, bool)]


def rule_scores(returns: np.ndarray, rule: str) -> np.ndarray:
    """Episode scores (episodes,) of per-agent returns under a score rule (``Task.score``)."""
    return np.asarray(Task(score=rule).episode_score(np.asarray(returns, np.float32)))


def solve_step(done: np.ndarray, solved: int | None) -> int | None:
    """The env step (1-based) in which episode number ``solved`` ended; done: (steps, num_envs)."""
    if solved is None:
        return None
    return int(np.searchsorted(np.cumsum(np.asarray(done).sum(-1)), solved)) + 1


def moving_average(scores: np.ndarray, window: int = TENNIS.window) -> np.ndarray:
    """Mean of the last ``window`` scores at each episode (fewer at the start)."""
    scores = np.asarray(scores, np.float64)
    csum = np.concatenate([[0.0], np.cumsum(scores)])
    idx = np.arange(1, len(scores) + 1)
    lo = np.maximum(idx - window, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


def solved_episode(scores: np.ndarray, task: Task = TENNIS) -> int | None:
    """1-based index of the last episode of the first full window averaging >= the target."""
    if task.target is None:
        return None
    avg = moving_average(np.asarray(scores, np.float32), task.window)
    hits = np.nonzero((np.arange(1, len(avg) + 1) >= task.window) & (avg >= task.target - 1e-6))[0]
    return int(hits[0]) + 1 if len(hits) else None


def post_solve_stability(scores: np.ndarray, task: Task = TENNIS) -> float | None:
    """Share of the full windows after solving that still average >= the target."""
    first = solved_episode(scores, task)
    if first is None:
        return None
    avg = moving_average(scores, task.window)[first:]
    return float(np.mean(avg >= task.target - 1e-6)) if len(avg) else 1.0


def greedy_summary(score: np.ndarray, step: np.ndarray, task: Task, seconds_at) -> dict:
    """The last and best greedy scores (score, step: (evaluations,)), and the env steps and
    seconds at which each of the task's marks was first reached (None: not reached)."""
    score, step = np.asarray(score, np.float64), np.asarray(step)
    played = np.isfinite(score)
    out = {"final_greedy_score": round(float(score[played][-1]), 4) if played.any() else None,
           "max_greedy_score": round(float(score[played].max()), 4) if played.any() else None}
    for mark in task.marks:
        hit = np.nonzero(played & (score >= mark))[0]
        at = int(step[hit[0]]) if len(hit) else None
        out[f"env_steps_to_greedy_{mark:g}"] = at
        out[f"seconds_to_greedy_{mark:g}"] = None if at is None else round(float(seconds_at(at)), 2)
    return out


def summarise(log, task: Task, env_steps: int, wall: float, compile_s: float, seconds_at,
              greedy: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[dict, np.ndarray, np.ndarray]:
    """One run's summary (what results.json and a sweep's summary.csv hold), its episode
    scores and lengths; a competitive task's teams get their own window averages
    (``final_avg100_<team>``, ``max_avg100_<team>``). ``log``: one run's StepLog (steps,
    ...); ``seconds_at(step)``: the wall-clock from the start to env step ``step``
    (``RunResult.seconds_at``); greedy: the run's (scores, steps) of its greedy evaluations
    (``greedy_summary``)."""
    scores, lengths = episodes(log.done, log.score, log.length)
    avg = moving_average(scores, task.window) if len(scores) else np.zeros(0)
    solved = solved_episode(scores, task)
    step = solve_step(log.done, solved)
    updated = np.asarray(log.updated, bool)
    last = lambda name: float(np.mean(np.asarray(log.metrics[name])[updated][-1])) if updated.any() else None
    returns = episode_returns(log)
    by_rule = {}
    if task.target is not None:  # the same returns judged by the Udacity rule and the write-up's
        by_rule = {f"solved_episode_{rule}": solved_episode(rule_scores(returns, rule), task) for rule in ("max", "mean")}
    teams = {}
    for name, team in task.team_scores(returns).items():  # a competitive task's sides, apart
        team_avg = moving_average(team, task.window)
        teams |= {f"final_avg100_{name}": round(float(team_avg[-1]), 4) if len(team_avg) else None,
                  f"max_avg100_{name}": round(float(team_avg.max()), 4) if len(team_avg) else None}
    summary = {
        "solved_episode": solved,
        **by_rule,
        "solve_step": step,
        "episodes": int(len(scores)),
        "final_avg100": round(float(avg[-1]), 4) if len(avg) else None,
        "max_avg100": round(float(avg.max()), 4) if len(avg) else None,
        **teams,
        "post_solve_stability": post_solve_stability(scores, task),
        "env_steps": int(env_steps),
        "wall_seconds": round(wall, 2),
        "compile_seconds": round(compile_s, 2),
        "seconds_to_solve": None if step is None else round(float(seconds_at(step)), 2),
        "env_steps_per_second": round(env_steps / max(wall - compile_s, 1e-9), 1),
        "final_critic_loss": last("critic_loss"),
        "final_q_mean": last("q_mean"),
    }
    if "elo" in log.metrics:  # self-play: the learner's rating against its pool
        summary["final_elo"] = round(float(np.asarray(log.metrics["elo"])[-1]), 1) if len(updated) else None
    if greedy is not None:
        summary |= greedy_summary(*greedy, task, seconds_at)
    return summary, scores, lengths
