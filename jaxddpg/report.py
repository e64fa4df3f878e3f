"""Sweep results as tables and figures: per-run rows, per-config aggregates, learning curves.

Episodes to solve are right-censored (a run that never solves has an unknown, larger value),
so medians and quartiles count unsolved runs as +inf: a median exists only when at least half
the runs solved, and is reported as None otherwise.
"""
from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from jaxddpg.artifacts import atomic_write
from jaxddpg.episodes import moving_average


def censored_quantiles(solved: list[int | None]) -> dict:
    """Median and quartiles of episodes to solve, unsolved runs counted as +inf."""
    x = np.array([np.inf if s is None else s for s in solved], float)
    with np.errstate(invalid="ignore"):  # inf - inf while interpolating between two unsolved runs
        q = {name: float(np.quantile(x, p)) for name, p in (("q25", 0.25), ("median", 0.5), ("q75", 0.75))}
    return {k: (None if not np.isfinite(v) else v) for k, v in q.items()}


def aggregate(rows: list[dict], keys: list[str]) -> list[dict]:
    """One row per distinct setting of ``keys``: runs, solve rate, episodes and seconds to solve."""
    out: dict[tuple, list[dict]] = {}
    for r in rows:
        out.setdefault(tuple(r[k] for k in keys), []).append(r)
    table = []
    for setting, runs in out.items():
        solved = [r["solved_episode"] for r in runs]
        eps = censored_quantiles(solved)
        secs = censored_quantiles([r["seconds_to_solve"] for r in runs])
        stab = [r["post_solve_stability"] for r in runs if r["post_solve_stability"] is not None]
        table.append({
            **dict(zip(keys, setting)),
            "runs": len(runs),
            "solved": sum(s is not None for s in solved),
            "solve_rate": sum(s is not None for s in solved) / len(runs),
            "median_episodes": eps["median"], "q25_episodes": eps["q25"], "q75_episodes": eps["q75"],
            "median_seconds": secs["median"],
            "median_final_avg100": float(np.median([r["final_avg100"] for r in runs])),
            "median_post_solve_stability": float(np.median(stab)) if stab else None,
            "diverged": sum(r["diverged_step"] is not None for r in runs),
        })
    return table


def write_csv(path: Path, rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else v) for k, v in r.items()})
    atomic_write(path, buf.getvalue())


def text_table(rows: list[dict], columns: list[str]) -> str:
    fmt = lambda v: "-" if v is None else (f"{v:.3g}" if isinstance(v, float) else str(v))
    cells = [[fmt(r[c]) for c in columns] for r in rows]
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


def plot_curves(path: Path, labels: list[str], scores_by_label: dict[str, list[np.ndarray]]) -> None:
    """Per config: each run's 100-episode average (thin), their median and IQR band, the 0.5 line."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 4.8))
    for i, label in enumerate(labels):
        runs = [moving_average(s) for s in scores_by_label[label] if len(s)]
        if not runs:
            continue
        n = max(len(r) for r in runs)
        padded = np.full((len(runs), n), np.nan)
        for j, r in enumerate(runs):
            padded[j, : len(r)] = r
        alive = np.sum(~np.isnan(padded), axis=0) >= max(1, len(runs) // 2)  # where half the runs still play
        x = np.arange(1, n + 1)[alive]
        color = f"C{i % 10}"
        for r in runs:
            ax.plot(np.arange(1, len(r) + 1), r, color=color, lw=0.5, alpha=0.3)
        ax.plot(x, np.nanmedian(padded, axis=0)[alive], color=color, lw=2, label=f"{label} (median of {len(runs)})")
        lo, hi = np.nanpercentile(padded, [25, 75], axis=0)
        ax.fill_between(x, lo[alive], hi[alive], color=color, alpha=0.2)
    ax.axhline(0.5, color="k", ls="--", lw=1, label="solved (0.5)")
    ax.set_xlabel("episode")
    ax.set_ylabel("100-episode average score")
    ax.legend(loc="upper left", fontsize=8)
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
            ax.scatter(i + jitter[len(ok):], [top] * misses, marker="x", color="k", s=25)
        if ok:
            ax.hlines(np.median(ok), i - 0.3, i + 0.3, color="k", lw=1)
    ax.axhline(top, color="0.7", lw=0.5)
    ax.text(len(labels) - 0.5, top, "not solved", va="bottom", ha="right", fontsize=8)
    ax.set_xticks(range(len(labels)), labels, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("episodes to solve")
    _save(fig, path)


def plot_against(path: Path, field: str, table: list[dict]) -> None:
    """Episodes and seconds to solve (median, IQR bars) against one swept field: the seed's Figure 1."""
    plt = _pyplot()
    xs = [str(r[field]) for r in table]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (what, key) in zip(axes, (("episodes to solve", "episodes"), ("seconds to solve", "seconds"))):
        med = [r[f"median_{key}"] for r in table]
        if key == "episodes":
            lo = [r["q25_episodes"] for r in table]
            hi = [r["q75_episodes"] for r in table]
        else:
            lo = hi = med
        for i, (m, l, h) in enumerate(zip(med, lo, hi)):
            if m is None:
                ax.scatter([i], [0], marker="x", color="k")
                continue
            err = [[m - (l if l is not None else m)], [(h if h is not None else m) - m]]
            ax.errorbar([i], [m], yerr=err, fmt="o", color="C0", capsize=4)
        ax.set_xticks(range(len(xs)), xs)
        ax.set_xlabel(field)
        ax.set_ylabel(f"{what} (median" + (", IQR)" if key == "episodes" else ")"))
        solved = [f"{r['solved']}/{r['runs']}" for r in table]
        for i, s in enumerate(solved):
            ax.annotate(s, (i, 0), textcoords="offset points", xytext=(0, -28), ha="center", fontsize=7,
                        annotation_clip=False)
    _save(fig, path)
