"""Statistics across runs (host side): time to solve as a censored survival problem, and
interquartile means with bootstrap intervals, as Agarwal et al. 2021 ("Deep RL at the Edge of
the Statistical Precipice") recommend.

Under a fixed budget a run that never solves is right-censored at its own last episode (or
second): it would have needed more than that. The Kaplan-Meier estimator (``scipy.stats.ecdf``
on ``CensoredData``) uses each run for as long as it was observed; a median from it exists
once the estimated share still unsolved falls to one half.

scipy.stats is imported where it is used: it takes ~0.2 s to import, and ``train`` reads
these statistics only after training, so its start stays shorter.
"""
from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 2000


def censored_quantiles(solved: list[int | None]) -> dict:
    """Median and quartiles of episodes to solve, unsolved runs counted as +inf (right only
    when every unsolved run was observed longer than every solved one; ``kaplan_meier`` is
    right in general)."""
    x = np.array([np.inf if s is None else s for s in solved], float)
    with np.errstate(invalid="ignore"):  # inf - inf while interpolating between two unsolved runs
        q = {name: float(np.quantile(x, p)) for name, p in (("q25", 0.25), ("median", 0.5), ("q75", 0.75))}
    return {k: (None if not np.isfinite(v) else v) for k, v in q.items()}


class Survival(NamedTuple):
    """The Kaplan-Meier estimate of the share of runs not yet solved.

    times: (K,) the distinct observed times; unsolved, low, high: (K,) the estimate just after
    each time and its pointwise 95% interval (log-log); median, median_low, median_high: the
    first time the estimate (its lower, its upper band) falls to 0.5 or below, None where it
    never does (the Brookmeyer-Crowley interval of the median)."""

    times: np.ndarray
    unsolved: np.ndarray
    low: np.ndarray
    high: np.ndarray
    median: float | None
    median_low: float | None
    median_high: float | None


def kaplan_meier(times, solved) -> Survival:
    """times: each run's time to solve if ``solved``, else the last time it was observed."""
    times, solved = np.asarray(times, float), np.asarray(solved, bool)
    if times.shape != solved.shape or times.ndim != 1 or not len(times):
        raise ValueError(f"kaplan_meier: times {times.shape} and solved {solved.shape} must be equal, non-empty 1-D")
    if not solved.any():  # nothing ever solved: the estimate stays at 1
        t = np.unique(times)
        one = np.ones(len(t))
        return Survival(t, one, one, one, None, None, None)
    from scipy import stats

    sf = stats.ecdf(stats.CensoredData(uncensored=times[solved], right=times[~solved])).sf
    with warnings.catch_warnings():  # "undefined at some observations": where the estimate is 0 or 1
        warnings.simplefilter("ignore", RuntimeWarning)
        band = sf.confidence_interval(CONFIDENCE, method="log-log")
    p = sf.probabilities
    # log-log bands are undefined where the estimate is 0 or 1; there they collapse onto it
    fill = lambda b: np.where(np.isnan(b), p, b)
    low, high = fill(band.low.probabilities), fill(band.high.probabilities)
    first = lambda curve: next((float(t) for t, s in zip(sf.quantiles, curve) if s <= 0.5 + 1e-12), None)
    return Survival(sf.quantiles, p, low, high, first(p), first(low), first(high))


class Interval(NamedTuple):
    """A point estimate and its bootstrap interval (None where there are too few values)."""

    value: float | None
    low: float | None
    high: float | None


def iqm(values) -> float:
    """The interquartile mean: the mean of the middle 50% (25% trimmed from each end)."""
    from scipy import stats

    return float(stats.trim_mean(np.asarray(values, float), 0.25))


def iqm_interval(values, seed: int = 0) -> Interval:
    """IQM of ``values`` (one per run, Nones dropped) with its 95% percentile-bootstrap
    interval over runs: the stratified bootstrap of Agarwal et al. with one task, so one
    stratum. Deterministic for a given ``seed``."""
    x = np.array([v for v in values if v is not None], float)
    if len(x) == 0:
        return Interval(None, None, None)
    value = iqm(x)
    if len(x) < 2 or np.ptp(x) == 0:
        return Interval(value, value if len(x) > 1 else None, value if len(x) > 1 else None)
    from scipy import stats

    ci = stats.bootstrap((x,), lambda s, axis: stats.trim_mean(s, 0.25, axis=axis), confidence_level=CONFIDENCE,
                         n_resamples=RESAMPLES, method="percentile", rng=np.random.default_rng(seed)).confidence_interval
    return Interval(value, float(ci.low), float(ci.high))


ELO_SCALE = 400.0 / np.log(10.0)
"""Elo points per unit of the Bradley-Terry log-strength: P(i beats j) = 1 / (1 + 10^((R_j - R_i) / 400))."""


def elo(players: int, first, second, outcome, anchor: int | None = None, base: float = 1200.0) -> np.ndarray:
    """Elo ratings (players,) fitted to every game at once: the Bradley-Terry maximum
    likelihood on the Elo scale, where game k between ``first[k]`` and ``second[k]`` scored
    ``outcome[k]`` for the first (1 a win, 0.5 a draw, 0 a loss). One virtual draw per pair
    that played keeps a player who won every game at a finite rating. The ``anchor`` player
    (None: the mean rating) sits at ``base``; a player in no game at all is refused."""
    from scipy import optimize

    first, second, outcome = np.asarray(first, int), np.asarray(second, int), np.asarray(outcome, float)
    if not np.all(np.isin(np.arange(players), np.concatenate([first, second]))):
        raise ValueError("every player must play at least one game")
    pairs = np.unique(np.sort(np.stack([first, second], 1), 1), axis=0)
    i, j = np.concatenate([first, pairs[:, 0]]), np.concatenate([second, pairs[:, 1]])
    s = np.concatenate([outcome, np.full(len(pairs), 0.5)])

    def loss(theta):
        p = 1.0 / (1.0 + np.exp(theta[j] - theta[i]))  # P(first wins)
        nll = -np.sum(s * np.log(p) + (1 - s) * np.log1p(-p))
        g = np.zeros(players)
        np.add.at(g, i, -(s - p))
        np.add.at(g, j, s - p)
        return nll, g

    theta = optimize.minimize(loss, np.zeros(players), jac=True, method="L-BFGS-B").x
    ratings = ELO_SCALE * theta
    return ratings - (ratings[anchor] if anchor is not None else ratings.mean()) + base


def elo_interval(players: int, first, second, outcome, anchor: int | None = None, resamples: int = RESAMPLES,
                 seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``elo`` and its 95% percentile-bootstrap interval per player (each (players,)), the games
    of each pair resampled within the pair. Deterministic for a given ``seed``."""
    first, second, outcome = np.asarray(first, int), np.asarray(second, int), np.asarray(outcome, float)
    ratings = elo(players, first, second, outcome, anchor)
    pair = np.unique(np.sort(np.stack([first, second], 1), 1), axis=0, return_inverse=True)[1].ravel()
    groups = [np.flatnonzero(pair == p) for p in range(pair.max() + 1)]
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(resamples):
        k = np.concatenate([rng.choice(g, len(g)) for g in groups])
        draws.append(elo(players, first[k], second[k], outcome[k], anchor))
    alpha = (1 - CONFIDENCE) / 2
    lo, hi = np.quantile(np.array(draws), [alpha, 1 - alpha], axis=0)
    return ratings, lo, hi
