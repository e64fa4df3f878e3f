"""What a training run leaves in its output folder, and reading it back.

results.json (summary, config, seed), scores.csv, and the trained networks as flax msgpack
(actor.msgpack, critic.msgpack: the variables the algorithm's ``export`` names). Files are
written to a temporary name and renamed, so a crash never leaves a half-written file.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import os
from pathlib import Path

import jax
import numpy as np
from flax import serialization

from envs.registry import Task
from jaxddpg.config import AlgorithmDefault, Config
from jaxddpg.episodes import moving_average

RESULTS = "results.json"


class WriteError(OSError):
    """A file that could not be written (a full disk, no permission), named, with what is kept."""


def atomic_write(path: Path, data: bytes | str) -> None:
    """Writes ``path`` through a temporary file and a rename, so it is whole or as it was.
    Where the write fails (a full disk) the temporary file is removed and WriteError names both."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        kept = f"{path} is as it was" if path.exists() else f"{path} was not written"
        raise WriteError(e.errno, f"cannot write {path}: {e.strerror or e}; {kept}") from None


OUTPUTS = ("run.json", "results.json", "scores.csv", "scores.png", "actor.msgpack", "critic.msgpack", "policy.jax",
           "policy.json", "match.gif", "evaluation.json", "checkpoint.npz", "checkpoint.prev.npz", "checkpoint.npz.tmp")
"""The files a run folder gets from train, evaluate and export: what --force replaces."""
LOCK = ".jaxddpg.lock"


def lock(out: Path):
    """Holds ``out`` for this process (an open file with an exclusive ``flock``; the OS drops it
    when the process ends), refusing a folder another process holds. Keep the returned file."""
    import fcntl

    handle = open(Path(out) / LOCK, "a+")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise FileExistsError(f"--out {out} is in use by another jaxddpg process; wait for it or choose another folder") from None
    return handle


def read_json(path: Path) -> dict:
    """A JSON file jaxddpg wrote; a truncated or edited one is refused naming the file."""
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path} is not valid JSON ({e}): truncated or edited by hand?") from None


def make_out(out: Path) -> Path:
    """Creates the folder ``out`` and checks it takes files, or names why not in one line."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"--out {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".jaxddpg-probe-{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError as e:
        raise FileExistsError(f"--out {out}: cannot create files there ({e.strerror or e})") from None
    return out


def holds_files(out: Path) -> bool:
    """Whether the folder ``out`` holds anything but its lock."""
    return Path(out).is_dir() and any(p.name != LOCK for p in Path(out).iterdir())


def prepare_out(out: Path, force: bool):
    """Creates and locks ``out`` (``lock``: returns the held file); refuses a folder that
    already holds files unless ``force``, which removes the files an earlier run wrote
    (``OUTPUTS``) and keeps any other."""
    out = Path(out)
    if holds_files(out) and not force:
        raise FileExistsError(f"--out {out} already holds files (a previous run?); pass --force to overwrite them, or choose another folder")
    held = lock(make_out(out))
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)
    return held


def config_dict(c: Config, set_only: bool = False) -> dict:
    """``c``'s fields as JSON values. set_only: less those left at their algorithm's default
    (``config.AlgorithmDefault``): a base that gives each algorithm of a grid its own."""
    d = {k: v for k, v in dataclasses.asdict(c).items() if not (set_only and isinstance(v, AlgorithmDefault))}
    d["hidden"] = list(c.hidden)
    return d


def config_from_dict(d: dict) -> Config:
    """A saved config; fields added since it was saved take their defaults."""
    fields = {f.name for f in dataclasses.fields(Config)}
    unknown = set(d) - fields
    if unknown:
        raise ValueError(f"results.json config has unknown fields {sorted(unknown)}")
    return Config(**{**d, "hidden": tuple(d.get("hidden", Config.hidden))})


def write_scores_csv(path: Path, scores: np.ndarray, lengths: np.ndarray, returns: np.ndarray, task: Task) -> None:
    """One row per episode: its score under the run's rule and that score's window average
    (what decides solving), the max and the mean over agents of their returns (returns:
    (episodes, agents)), each of a competitive task's teams' scores, and its length in env steps."""
    buf = io.StringIO()
    w = csv.writer(buf)
    teams = task.team_scores(returns)
    w.writerow(["episode", "score", "avg100", "score_max", "score_mean", *(f"score_{t}" for t in teams), "length"])
    returns = np.asarray(returns, np.float32)
    columns = (scores, moving_average(scores, task.window), returns.max(-1), returns.mean(-1), *teams.values())
    for i, (row, n) in enumerate(zip(zip(*columns), lengths), start=1):
        w.writerow([i, *(f"{v:.4f}" for v in row), int(n)])
    atomic_write(path, buf.getvalue())


def save_networks(out: Path, exported: dict) -> dict[str, str]:
    """Each of an agent's exported variable trees (``{"actor": ..., "critic": ...}``) as
    NAME.msgpack; returns each file's SHA-256, which results.json keeps so a damaged file is
    refused (``load_networks``)."""
    digests = {}
    for name, tree in exported.items():
        data = serialization.to_bytes(jax.tree.map(np.asarray, tree))
        atomic_write(Path(out) / f"{name}.msgpack", data)
        digests[f"{name}.msgpack"] = hashlib.sha256(data).hexdigest()
    return digests


def load_run(run_dir: Path) -> tuple[Config, dict]:
    """(config, results dict) of a finished run folder."""
    results_path = Path(run_dir) / RESULTS
    if not results_path.is_file():
        raise FileNotFoundError(f"{results_path} not found: --run must be a folder written by python -m jaxddpg.train")
    results = read_json(results_path)
    return config_from_dict(results["config"]), results


def load_networks(run_dir: Path, name: str, template):
    """The variables saved as NAME.msgpack, checked against the SHA-256 results.json keeps
    for it (where it keeps one) and restored into ``template``'s structure."""
    path = Path(run_dir) / f"{name}.msgpack"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: --run must be a folder written by python -m jaxddpg.train")
    data = path.read_bytes()
    want = read_json(Path(run_dir) / RESULTS).get("sha256", {}).get(path.name) if (Path(run_dir) / RESULTS).is_file() else None
    if want is not None and hashlib.sha256(data).hexdigest() != want:
        raise ValueError(f"{path} is corrupted: its SHA-256 differs from the one {RESULTS} recorded when it was saved")
    try:
        loaded = serialization.from_bytes(template, data)
    except Exception as e:  # msgpack raises several types for corrupt or mismatched files
        raise ValueError(f"{path} does not hold the {name} of this run's config: {e}") from e
    shape = lambda tree: jax.tree.map(lambda x: tuple(np.shape(x)), tree)
    if shape(loaded) != shape(template):  # from_bytes keeps whatever shapes the file has
        raise ValueError(f"{path}: its arrays' shapes differ from those this run's config builds "
                         "(networks of another algorithm, env or hidden widths?)")
    return loaded
