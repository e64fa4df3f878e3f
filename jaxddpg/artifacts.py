"""What a training run leaves in its output folder, and reading it back.

results.json (summary, config, seed), scores.csv, scores.png (the seed's Figure 2), and the
trained networks as flax msgpack (actor.msgpack, critic.msgpack). Files are written to a
temporary name and renamed, so a crash never leaves a half-written file.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import json
import os
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from jaxddpg.config import Config
from jaxddpg.ddpg import init_learner
from jaxddpg.episodes import moving_average

RESULTS = "results.json"


def atomic_write(path: Path, data: bytes | str) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


def prepare_out(out: Path, force: bool) -> Path:
    """Creates ``out``; refuses a folder that already holds files unless ``force``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not force:
        raise FileExistsError(f"--out {out} already holds files (a previous run?); pass --force to overwrite them, or choose another folder")
    out.mkdir(parents=True, exist_ok=True)
    return out


def config_dict(c: Config) -> dict:
    d = dataclasses.asdict(c)
    d["hidden"] = list(c.hidden)
    return d


def config_from_dict(d: dict) -> Config:
    fields = {f.name for f in dataclasses.fields(Config)}
    unknown = set(d) - fields
    if unknown:
        raise ValueError(f"results.json config has unknown fields {sorted(unknown)}")
    return Config(**{**d, "hidden": tuple(d.get("hidden", Config.hidden))})


def write_scores_csv(path: Path, scores: np.ndarray, lengths: np.ndarray) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["episode", "score", "avg100", "length"])
    for i, (s, a, n) in enumerate(zip(scores, moving_average(scores), lengths), start=1):
        w.writerow([i, f"{s:.4f}", f"{a:.4f}", int(n)])
    atomic_write(path, buf.getvalue())


def plot_scores(path: Path, scores: np.ndarray, title: str) -> None:
    """The seed's Figure 2: per-episode scores, their 100-episode average and the 0.5 line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    x = np.arange(1, len(scores) + 1)
    ax.plot(x, scores, lw=0.7, alpha=0.6, label="episode score (max over agents)")
    ax.plot(x, moving_average(scores), lw=2, label="100-episode average")
    ax.axhline(0.5, color="k", ls="--", lw=1, label="solved (0.5)")
    ax.set_xlabel("episode")
    ax.set_ylabel("score")
    ax.set_title(title)
    ax.legend(loc="upper left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write(path, buf.getvalue())


def save_networks(out: Path, learner) -> None:
    host = jax.tree.map(np.asarray, learner)
    atomic_write(Path(out) / "actor.msgpack", serialization.to_bytes(host.actor))
    atomic_write(Path(out) / "critic.msgpack", serialization.to_bytes(host.critic))


def load_run(run_dir: Path):
    """(config, results dict, actor variables) of a finished run folder."""
    run_dir = Path(run_dir)
    results_path, actor_path = run_dir / RESULTS, run_dir / "actor.msgpack"
    for p in (results_path, actor_path):
        if not p.is_file():
            raise FileNotFoundError(f"{p} not found: --run must be a folder written by python -m jaxddpg.train")
    results = json.loads(results_path.read_text())
    config = config_from_dict(results["config"])
    template = init_learner(jax.random.PRNGKey(0), config).actor
    try:
        actor = serialization.from_bytes(template, actor_path.read_bytes())
    except Exception as e:  # msgpack raises several types for corrupt or mismatched files
        raise ValueError(f"{actor_path} does not hold an actor for this run's config (hidden={config.hidden}, norm={config.norm}): {e}") from e
    return config, results, actor
