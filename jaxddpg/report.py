"""Sweep results as tables and figures: per-run rows, per-config aggregates, learning curves.

Episodes to solve are right-censored (a run that never solves has an unknown, larger value).
The aggregates give Kaplan-Meier medians with 95% intervals, each unsolved run censored at
its own last episode (``jaxddpg.stats``), interquartile means of the final and best
100-episode averages with bootstrap intervals, and, for continuity, the plain medians and
quartiles that count unsolved runs as +inf.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from jaxddpg.artifacts import atomic_write
from jaxddpg.episodes import moving_average
from jaxddpg.stats import Survival, censored_quantiles, iqm_interval, kaplan_meier


def survival_of(runs: list[dict], what: str = "episodes") -> Survival:
    """The Kaplan-Meier estimate over runs (summary rows) of episodes or seconds to solve:
    a solved run at its solve, an unsolved one censored at its last episode (its run time)."""
    if what == "episodes":
        times = [r["solved_episode"] if r["solved_episode"] is not None else r["episodes"] for r in runs]
    else:
        times = [r["seconds_to_solve"] if r["seconds_to_solve"] is not None else r["wall_seconds"] for r in runs]
    return kaplan_meier(times, [r["solved_episode"] is not None for r in runs])


def _estimates(name: str, point, low, high) -> dict:
    return {name: point, f"{name}_low": low, f"{name}_high": high}


def _teams(runs: list[dict]) -> list[str]:
    """The teams a competitive task scored apart in these runs."""
    prefix = "final_avg100_"
    return list(dict.fromkeys(k[len(prefix):] for r in runs for k in r if k.startswith(prefix)))


def aggregate(rows: list[dict], keys: list[str]) -> list[dict]:
    """One row per distinct setting of ``keys``: runs, solve rate, Kaplan-Meier medians of
    episodes and seconds to solve with 95% intervals, IQMs of the final and best 100-episode
    averages (and of each competitive team's final one) with 95% bootstrap intervals, and the
    censored medians and quartiles."""
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    table = []
    for setting, runs in out.items():
        solved = [r["solved_episode"] for r in runs]
        eps = censored_quantiles(solved)
        secs = censored_quantiles([r["seconds_to_solve"] for r in runs])
        stab = [r["post_solve_stability"] for r in runs if r["post_solve_stability"] is not None]
        km_eps, km_secs = survival_of(runs, "episodes"), survival_of(runs, "seconds")
        table.append({
            **dict(zip(keys, setting)),
            "runs": len(runs),
            "solved": sum(s is not None for s in solved),
            "solve_rate": sum(s is not None for s in solved) / len(runs),
            **_estimates("km_median_episodes", km_eps.median, km_eps.median_low, km_eps.median_high),
            **_estimates("km_median_seconds", km_secs.median, km_secs.median_low, km_secs.median_high),
            **_estimates("iqm_final_avg100", *iqm_interval([r["final_avg100"] for r in runs])),
            **_estimates("iqm_max_avg100", *iqm_interval([r["max_avg100"] for r in runs])),
            **{k: v for team in _teams(runs) for k, v in _estimates(f"iqm_final_avg100_{team}", *iqm_interval(
                [r.get(f"final_avg100_{team}") for r in runs])).items()},
            "median_episodes": eps["median"], "q25_episodes": eps["q25"], "q75_episodes": eps["q75"],
            "median_seconds": secs["median"],
            "median_final_avg100": _median([r["final_avg100"] for r in runs]),
            "median_final_greedy": _median([r.get("final_greedy_score") for r in runs]),
            "median_post_solve_stability": float(np.median(stab)) if stab else None,
            "diverged": sum(r["diverged_step"] is not None for r in runs),
        })
    return table


def _number(v) -> str:
    """A table cell: 3 significant digits, but whole numbers from 1,000 up in full (6995
    episodes, not 7e+03); "-" for none."""
    if v is None:
        return "-"
    if isinstance(v, float) and abs(v) >= 1000:
        return f"{v:.0f}"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def with_intervals(table: list[dict]) -> list[dict]:
    """Aggregate rows for printing: each estimate with a ``_low``/``_high`` pair shown as
    "value [low, high]" (an open end as "-")."""
    out = []
    for row in table:
        shown = {k: v for k, v in row.items() if not k.endswith(("_low", "_high"))}
        for k in shown:
            if f"{k}_low" in row and row[k] is not None:
                shown[k] = f"{_number(row[k])} [{_number(row[f'{k}_low'])}, {_number(row[f'{k}_high'])}]"
        out.append(shown)
    return out


def _median(values) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def write_csv(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(dict.fromkeys(k for r in rows for k in r)))  # rows of several envs differ
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    atomic_write(path, buf.getvalue())


def text_table(rows: list[dict], columns: list[str]) -> str:
    cells = [[_number(r.get(c)) for c in columns] for r in rows]  # a column some rows lack (another env's teams): "-"
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(columns)]
    line = lambda items: "  ".join(s.rjust(w) for s, w in zip(items, widths))
    return "\n".join([line(columns), line(["-" * w for w in widths]), *map(line, cells)])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110)
    _pyplot().close(fig)
    atomic_write(path, buf.getvalue())


def _band(runs: list[np.ndarray]):
    """(x, median, q25, q75) across runs, over the episodes every run reached: past the
    first run's end the band would be of the runs still going, and jump where one stops."""
    n = min(len(r) for r in runs)
    lo, med, hi = np.percentile(np.stack([r[:n] for r in runs]), [25, 50, 75], axis=0)
    return np.arange(1, n + 1), med, lo, hi


def plot_scores(path: Path, scores: np.ndarray, title: str, task) -> None:
    """One run (the write-up's Figure 2): per-episode scores, their moving average and the solve line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    x = np.arange(1, len(scores) + 1)
    ax.plot(x, scores, lw=0.7, alpha=0.6, label=f"episode score ({task.score} over agents)")
    ax.plot(x, moving_average(scores, task.window), lw=2, label=f"{task.window}-episode average")
    if task.target is not None:
        ax.axhline(task.target, color="k", ls="--", lw=1, label=f"solved ({task.target})")
    ax.set_xlabel("episode")
    ax.set_ylabel("score")
    ax.set_title(title)
    ax.legend(loc="upper left")
    _save(fig, path)


def plot_history(path: Path, trials: list[int], values: list[float], minimise: bool, ylabel: str) -> None:
    """A search's trials in order: each finished trial's value, and the best so far."""
    plt = _pyplot()
    values = np.asarray(values, float)
    best = np.minimum.accumulate(values) if minimise else np.maximum.accumulate(values)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.scatter(trials, values, s=14, label="trial")
    ax.step(trials, best, where="post", color="C3", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(ylabel)
    ax.legend()
    _save(fig, path)


def plot_curves(path: Path, labels: list[str], scores_by_label: dict[str, list[np.ndarray]]) -> None:
    """Per config, across its runs: the per-episode scores (top) and the 100-episode average
    (bottom), as median lines with IQR bands while every run is going; below, each run's
    average drawn thin to its last episode, which a dot marks (a run that stops once solved
    ends there); the 0.5 line."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 7.5), sharex=True)
    for i, label in enumerate(labels):
        runs = [np.asarray(s, float) for s in scores_by_label[label] if len(s)]
        if not runs:
            continue
        color = f"C{i % 10}"
        for ax, curves in zip(axes, (runs, [moving_average(r) for r in runs])):
            x, med, lo, hi = _band(curves)
            ax.plot(x, med, color=color, lw=1.5 if ax is axes[1] else 0.8,
                    label=f"{label} (median of {len(runs)} and IQR band, while all {len(runs)} run)")
            ax.fill_between(x, lo, hi, color=color, alpha=0.2)
        for r in runs:
            average = moving_average(r)
            axes[1].plot(np.arange(1, len(r) + 1), average, color=color, lw=0.5, alpha=0.5)
            axes[1].plot(len(r), average[-1], "o", color=color, ms=3)
    for ax, what in zip(axes, ("episode score (max over agents)", "100-episode average score")):
        ax.axhline(0.5, color="k", ls="--", lw=1, label="solved (0.5)")
        ax.set_ylabel(what)
    axes[1].set_xlabel("episode")
    axes[0].legend(loc="upper left", fontsize=8)
    _save(fig, path)


def plot_solve_distribution(path: Path, labels: list[str], solved_by_label: dict[str, list]) -> None:
    """Each run's solve episode per config; unsolved runs drawn as crosses above the rest."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(max(5, 1.2 * len(labels) + 2), 4.5))
    finite = [s for label in labels for s in solved_by_label[label] if s is not None]
    top = (max(finite) if finite else 100) * 1.15
    rng = np.random.default_rng(0)
    for i, label in enumerate(labels):
        vals = solved_by_label[label]
        ok = [s for s in vals if s is not None]
        jitter = rng.uniform(-0.15, 0.15, len(vals))
        ax.scatter(i + jitter[: len(ok)], ok, color=f"C{i % 10}", s=20)
        misses = len(vals) - len(ok)
        if misses:
            ax.scatter(i + jitter[len(ok):], [top] * misses, marker="x", color="k", s=25,
                       label="not solved" if i == next(j for j, lb in enumerate(labels) if None in solved_by_label[lb]) else None)
        if ok:
            ax.hlines(np.median(ok), i - 0.3, i + 0.3, color="k", lw=1)
    ax.axhline(top, color="0.7", lw=0.5)
    if any(None in v for v in solved_by_label.values()):
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xticks(range(len(labels)), labels, rotation=20 if len(labels) > 3 else 0, ha="right" if len(labels) > 3 else "center", fontsize=8)
    ax.set_ylabel("episodes to solve")
    _save(fig, path)


def plot_survival(path: Path, labels: list[str], runs_by_label: dict[str, list[dict]], title: str = "") -> None:
    """Per setting, the Kaplan-Meier share of runs solved by each episode (one minus the
    survival curve of the unsolved) with its pointwise 95% band; unsolved runs are
    censored at their own last episode, marked with a tick."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, label in enumerate(labels):
        runs = runs_by_label[label]
        km = survival_of(runs)
        color, style = f"C{i % 10}", ("-", "--", ":")[i // 10 % 3]
        x = np.concatenate([[0.0], km.times])
        step = lambda y: np.concatenate([[0.0], 1.0 - y])
        median = "-" if km.median is None else f"{km.median:.0f}"
        ax.step(x, step(km.unsolved), where="post", color=color, ls=style, lw=1.5,
                label=f"{label}: {sum(r['solved_episode'] is not None for r in runs)}/{len(runs)} solved, median {median}")
        ax.fill_between(x, step(km.high), step(km.low), step="post", color=color, alpha=0.15)
        censored = [r["episodes"] for r in runs if r["solved_episode"] is None]
        if censored:
            at = np.searchsorted(km.times, censored, side="right") - 1
            ax.plot(censored, 1.0 - km.unsolved[at], "|", color=color, ms=10)
    ax.axhline(0.5, color="0.6", lw=0.7, ls=":")
    solved = [r["solved_episode"] for runs in runs_by_label.values() for r in runs if r["solved_episode"] is not None]
    if solved:  # unsolved runs may run far longer (short episodes): show where the solving happens
        ax.set_xlim(0, 1.15 * max(solved))
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("episode")
    ax.set_ylabel("share of runs solved (Kaplan-Meier)")
    ax.set_title(title or "solved by episode; band: 95% pointwise, |: unsolved run censored", fontsize=9)
    ax.legend(loc="lower right", fontsize=8)
    _save(fig, path)


def plot_against(path: Path, field: str, rows: list[dict], table: list[dict]) -> None:
    """The write-up's Figure 1 with spread: against one swept field, each run's episodes and
    seconds to solve (dots; unsolved runs as crosses on top; median and IQR bar where at
    least half solved), and the training time per 1000 env steps of each setting's group."""
    plt = _pyplot()
    values = [r[field] for r in table]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, key, what in ((axes[0], "solved_episode", "episodes to solve"), (axes[1], "seconds_to_solve", "seconds to solve")):
        per = [[r[key] for r in rows if r[field] == v] for v in values]
        finite = [x for xs in per for x in xs if x is not None]
        top = (max(finite) if finite else 1.0) * 1.12
        for i, xs in enumerate(per):
            ok = [x for x in xs if x is not None]
            ax.scatter([i] * len(ok), ok, color="C0", s=18, zorder=3)
            ax.scatter([i] * (len(xs) - len(ok)), [top] * (len(xs) - len(ok)), marker="x", color="k", s=25)
            q = censored_quantiles(xs)
            if q["median"] is not None:
                lo, hi = q["q25"] if q["q25"] is not None else q["median"], q["q75"] if q["q75"] is not None else top
                ax.errorbar([i + 0.12], [q["median"]], yerr=[[q["median"] - lo], [hi - q["median"]]], fmt="s", color="C1", capsize=4)
            ax.annotate(f"{len(ok)}/{len(xs)} solved", (i, top), textcoords="offset points", xytext=(0, 8), ha="center", fontsize=7)
        ax.set_ylim(0, top * 1.12)
        ax.set_ylabel(what)
        ax.set_title("dots: runs; x: not solved; square: median, IQR", fontsize=8)
    secs = [float(np.median([r["wall_seconds"] - r["compile_seconds"] for r in rows if r[field] == v])) for v in values]
    steps = [float(np.median([r["env_steps"] for r in rows if r[field] == v])) for v in values]
    axes[2].bar(range(len(values)), [1e3 * s / n for s, n in zip(secs, steps)], color="C2")
    axes[2].set_ylabel("seconds per 1000 env steps")
    axes[2].set_title("training time of the setting's runs (compile excluded)", fontsize=8)
    for ax in axes:
        ax.set_xticks(range(len(values)), [str(v) for v in values])
        ax.set_xlabel(field)
    _save(fig, path)


def plot_lineage(path: Path, fields: dict[str, bool], rows: list[dict], members: int) -> None:
    """A population's searched fields (name -> on a log scale) against the env step, one panel
    per field and a line per member (lineage rows: member, step, donor, a value per field);
    crosses mark the steps where a member took a donor's state."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(fields), 1, figsize=(7, 2.2 * len(fields)), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], list(fields)):
        for m in range(members):
            mine = [r for r in rows if int(r["member"]) == m]
            steps, values = [int(r["step"]) for r in mine], [float(r[name]) for r in mine]
            ax.plot(steps, values, lw=1, color=f"C{m % 10}")
            ax.scatter([s for s, r in zip(steps, mine) if r["donor"] != ""], [v for v, r in zip(values, mine) if r["donor"] != ""],
                       marker="x", s=14, color=f"C{m % 10}")
        ax.set_ylabel(name)
        ax.set_yscale("log" if fields[name] else "linear")
    axes[-1, 0].set_xlabel("env step")
    _save(fig, path)


def plot_timelines(path: Path, runs_by_label: dict[str, list[list[tuple[float, float]]]], mark: float | None, ylabel: str) -> None:
    """Runs' evaluations against wall-clock seconds, a colour per learner and a line per run
    (each run a list of (seconds, score)); ``mark``: a dashed line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, (label, runs) in enumerate(runs_by_label.items()):
        for j, points in enumerate(runs):
            ax.plot(*zip(*points), lw=1, marker=".", ms=3, color=f"C{i % 10}", label=f"{label} ({len(runs)} runs)" if j == 0 else None)
    if mark is not None:
        ax.axhline(mark, color="k", ls="--", lw=1)
    ax.set_xlabel("wall-clock seconds, compile included")
    ax.set_ylabel(ylabel)
    ax.legend()
    _save(fig, path)


def plot_run_averages(path: Path, curves: list[np.ndarray], labels: list[str], title: str, target: float | None = 0.5) -> None:
    """Each run's 100-episode average against the episode, one line per run."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for curve, label in zip(curves, labels):
        ax.plot(np.arange(1, len(curve) + 1), curve, lw=1, label=label)
    if target is not None:
        ax.axhline(target, color="k", ls="--", lw=1)
    ax.set_xlabel("episode")
    ax.set_ylabel("100-episode average score")
    ax.set_title(title)
    ax.legend(fontsize=7, ncol=2)
    _save(fig, path)


def plot_average_bands(path: Path, curves_by_label: dict[str, list[np.ndarray]], title: str, xlabel: str, ylabel: str,
                       baseline: str | None = None) -> None:
    """Per setting, the median and IQR band over runs of a per-episode curve; ``baseline``
    (a label) is drawn in black."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, (label, runs) in enumerate(curves_by_label.items()):
        x, med, lo, hi = _band(runs)
        color = "k" if label == baseline else f"C{i % 10}"
        ax.plot(x, med, color=color, lw=1.5, label=f"{label} (median of {len(runs)} and IQR band, while all run)")
        ax.fill_between(x, lo, hi, color=color, alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_curve_panels(path: Path, panels: dict[str, tuple[float | None, dict[str, tuple]]], xlabel: str, ylabel: str) -> None:
    """One panel per title: each label's curves (x (points,), ys (runs, points)) as the median
    and IQR band over runs, and the panel's threshold (None: none) dashed."""
    plt = _pyplot()
    from matplotlib.ticker import EngFormatter

    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.8), squeeze=False)
    for ax, (title, (threshold, curves)) in zip(axes[0], panels.items()):
        for label, (x, ys) in curves.items():
            ys = np.asarray(ys, float)
            (line,) = ax.plot(x, np.median(ys, 0), label=label)
            ax.fill_between(x, *np.percentile(ys, [25, 75], 0), color=line.get_color(), alpha=0.2)
        if threshold is not None:
            ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}")
        ax.set(title=title, xlabel=xlabel, ylabel=ylabel)
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))  # 50k, not 50000: long budgets' ticks overlap
        ax.legend(fontsize=7)
    _save(fig, path)


def plot_scaling(path: Path, xs: list[int], series: dict[str, list[float]], xlabel: str, ylabel: str, title: str) -> None:
    """Throughput against a count on a log2 axis, one line per series."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for (label, ys), style in zip(series.items(), ("o-", "s--", "^:", "d-.")):
        ax.plot(xs, ys, style, label=label)
    ax.set_xscale("log", base=2)
    ax.set_xticks(xs, [str(x) for x in xs])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, None)
    ax.legend()
    ax.set_title(title)
    _save(fig, path)
