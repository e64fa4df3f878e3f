"""What a training run leaves in its output folder, and reading it back.

results.json (summary, config, seed), scores.csv, and the trained networks as flax msgpack
(actor.msgpack, critic.msgpack: the variables the algorithm's ``export`` names). Files are
written to a temporary name and renamed, so a crash never leaves a half-written file.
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
from jaxddpg.episodes import moving_average

RESULTS = "results.json"


def atomic_write(path: Path, data: bytes | str) -> None:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(tmp, path)


def read_json(path: Path) -> dict:
    """A JSON file jaxddpg wrote; a truncated or edited one is refused naming the file."""
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path} is not valid JSON ({e}): truncated or edited by hand?") from None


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
    """A saved config; fields added since it was saved take their defaults."""
    fields = {f.name for f in dataclasses.fields(Config)}
    unknown = set(d) - fields
    if unknown:
        raise ValueError(f"results.json config has unknown fields {sorted(unknown)}")
    return Config(**{**d, "hidden": tuple(d.get("hidden", Config.hidden))})


def write_scores_csv(path: Path, scores: np.ndarray, lengths: np.ndarray, returns: np.ndarray, window: int) -> None:
    """One row per episode: its score under the run's rule and that score's ``window``-episode
    average (what decides solving), the max and the mean over agents of their returns
    (returns: (episodes, agents)), and its length in env steps."""
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["episode", "score", "avg100", "score_max", "score_mean", "length"])
    returns = np.asarray(returns, np.float32)
    rows = zip(scores, moving_average(scores, window), returns.max(-1), returns.mean(-1), lengths)
    for i, (s, a, hi, mean, n) in enumerate(rows, start=1):
        w.writerow([i, f"{s:.4f}", f"{a:.4f}", f"{hi:.4f}", f"{mean:.4f}", int(n)])
    atomic_write(path, buf.getvalue())


def save_networks(out: Path, exported: dict) -> None:
    """Each of an agent's exported variable trees (``{"actor": ..., "critic": ...}``) as NAME.msgpack."""
    for name, tree in exported.items():
        atomic_write(Path(out) / f"{name}.msgpack", serialization.to_bytes(jax.tree.map(np.asarray, tree)))


def load_run(run_dir: Path) -> tuple[Config, dict]:
    """(config, results dict) of a finished run folder."""
    results_path = Path(run_dir) / RESULTS
    if not results_path.is_file():
        raise FileNotFoundError(f"{results_path} not found: --run must be a folder written by python -m jaxddpg.train")
    results = read_json(results_path)
    return config_from_dict(results["config"]), results


def load_networks(run_dir: Path, name: str, template):
    """The variables saved as NAME.msgpack, restored into ``template``'s structure."""
    path = Path(run_dir) / f"{name}.msgpack"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: --run must be a folder written by python -m jaxddpg.train")
    try:
        loaded = serialization.from_bytes(template, path.read_bytes())
    except Exception as e:  # msgpack raises several types for corrupt or mismatched files
        raise ValueError(f"{path} does not hold the {name} of this run's config: {e}") from e
    shape = lambda tree: jax.tree.map(lambda x: tuple(np.shape(x)), tree)
    if shape(loaded) != shape(template):  # from_bytes keeps whatever shapes the file has
        raise ValueError(f"{path}: its arrays' shapes differ from this run's config (networks saved before "
                         "jaxddpg's layers became feature-major, with kernels (in, out), do not load)")
    return loaded
