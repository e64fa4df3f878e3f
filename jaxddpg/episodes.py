"""Per-episode results from per-step scan logs (host side, numpy)."""
from __future__ import annotations

import numpy as np

from jaxddpg.loop import SOLVED_AT, WINDOW


def episodes(done: np.ndarray, score: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scores and lengths of finished episodes, in the order the scan recorded them.

    done, score, length: (steps, num_envs) of one run; episodes are ordered by step, then env.
    """
    done = np.asarray(done, bool)
    return np.asarray(score)[done], np.asarray(length)[done]


def solve_step(done: np.ndarray, solved: int | None) -> int | None:
    """The env step (1-based) in which episode number ``solved`` ended; done: (steps, num_envs)."""
    if solved is None:
        return None
    return int(np.searchsorted(np.cumsum(np.asarray(done).sum(-1)), solved)) + 1


def moving_average(scores: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Mean of the last ``window`` scores at each episode (fewer at the start)."""
    scores = np.asarray(scores, np.float64)
    csum = np.concatenate([[0.0], np.cumsum(scores)])
    idx = np.arange(1, len(scores) + 1)
    lo = np.maximum(idx - window, 0)
    return (csum[idx] - csum[lo]) / (idx - lo)


def solved_episode(scores: np.ndarray, window: int = WINDOW, target: float = SOLVED_AT) -> int | None:
    """1-based index of the last episode of the first full window averaging >= target."""
    avg = moving_average(np.asarray(scores, np.float32), window)
    hits = np.nonzero((np.arange(1, len(avg) + 1) >= window) & (avg >= target - 1e-6))[0]
    return int(hits[0]) + 1 if len(hits) else None


def post_solve_stability(scores: np.ndarray, window: int = WINDOW, target: float = SOLVED_AT) -> float | None:
    """Share of the full windows after solving that still average >= target."""
    first = solved_episode(scores, window, target)
    if first is None:
        return None
    avg = moving_average(scores, window)[first:]
    return float(np.mean(avg >= target - 1e-6)) if len(avg) else 1.0
