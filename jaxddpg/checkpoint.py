"""Full training state on disk: save every K chunks, resume bit for bit, refuse bad files.

A checkpoint is one ``.npz`` holding every leaf of the runs' carry (parameters, Adam states,
replay buffer, noise, env state, RNG keys, counters), the per-step logs so far, and a JSON
header with the env steps done, a fingerprint of the config and a SHA-256 over all the
arrays. It is written to a temporary name and renamed; the previous checkpoint is kept as
``<name>.prev.npz``. Only the filled rows of the replay buffer are stored (the rest are zeros),
so a checkpoint grows with the steps run, not with the buffer's capacity.
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path

import jax
import numpy as np

FORMAT = 1


class CheckpointError(ValueError):
    """A checkpoint that is missing, truncated, corrupted, or made for another config."""


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _replay_rows(carry) -> int:
    """Filled rows of the replay buffers (the same for every run: they step in lockstep)."""
    return int(np.max(np.asarray(carry.replay.size)))


def save(path: Path, carry, log: dict[str, np.ndarray], meta: dict) -> None:
    """Writes ``carry`` (any pytree with a ``.replay``), logs (name -> array) and meta atomically."""
    path = Path(path)
    rows = _replay_rows(carry)
    rest, data = _split(carry)
    arrays = {f"carry/{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(rest))}
    arrays.update({f"replay/{i}": np.asarray(x)[:, :rows] for i, x in enumerate(jax.tree.leaves(data))})
    arrays.update({f"log/{k}": np.asarray(v) for k, v in log.items()})
    header = {**meta, "format": FORMAT, "replay_rows": rows, "sha256": _digest(arrays)}
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, __header__=np.frombuffer(json.dumps(header).encode(), np.uint8), **arrays)
            f.flush()
            os.fsync(f.fileno())
    except OSError as e:  # a full disk: leave no partial file, and name what is kept
        tmp.unlink(missing_ok=True)
        kept = next((f"{p} is kept" for p in (path, previous(path)) if p.exists()), "no earlier checkpoint exists")
        raise CheckpointError(f"cannot write checkpoint {path}: {e.strerror or e}; {kept}") from None
    if path.exists():
        os.replace(path, previous(path))
    os.replace(tmp, path)


def _split(carry):
    """(the carry without its replay rows, the replay rows): stored apart so only filled rows are kept."""
    return carry.replace(replay=carry.replay.replace(data=None)), carry.replay.data


def previous(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.name.removesuffix(".npz") + ".prev.npz")


def load(path: Path, template, expect: dict):
    """(carry, logs, header) from ``path``; ``template`` is a carry of the right structure.

    ``expect``: header entries that must match (e.g. the config fingerprint). Raises
    CheckpointError naming the problem; nothing is ever loaded from a file that fails a check."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as e:
        raise CheckpointError(f"checkpoint {path} is truncated, corrupted or not a checkpoint ({e}); "
                              f"the previous one, if any, is {previous(path)}") from e
    if "__header__" not in arrays:
        raise CheckpointError(f"checkpoint {path} has no header: not written by jaxddpg")
    header = json.loads(arrays.pop("__header__").tobytes().decode())
    if header.get("sha256") != _digest(arrays):
        raise CheckpointError(f"checkpoint {path} is corrupted: its SHA-256 does not match its contents; "
                              f"the previous one, if any, is {previous(path)}")
    for key, want in expect.items():
        if header.get(key) != want:
            raise CheckpointError(f"checkpoint {path} was made for a different run: its {key} is "
                                  f"{header.get(key)!r}, this run's is {want!r}")
    rest, data = _split(template)

    def restore(prefix: str, tree, pad: bool):
        leaves, treedef = jax.tree.flatten(tree)
        names = [f"{prefix}/{i}" for i in range(len(leaves))]
        if any(n not in arrays for n in names) or f"{prefix}/{len(leaves)}" in arrays:
            raise CheckpointError(f"checkpoint {path} holds a different training state (its structure does not match this config)")
        out = []
        for t, name in zip(leaves, names):
            s = arrays[name]
            if pad and s.ndim >= 2 and s.shape[1] > t.shape[1]:
                raise CheckpointError(f"checkpoint {path} holds {s.shape[1]} replay rows; this config's buffer holds {t.shape[1]}")
            if pad and s.ndim >= 2:  # re-pad the replay rows that were not stored
                s = np.concatenate([s, np.zeros((s.shape[0], t.shape[1] - s.shape[1]) + s.shape[2:], s.dtype)], axis=1)
            if s.shape != t.shape or s.dtype != t.dtype:
                raise CheckpointError(f"checkpoint {path} holds a {s.dtype}{list(s.shape)} array where this config "
                                      f"needs {t.dtype}{list(t.shape)}")
            out.append(s)
        return jax.tree.unflatten(treedef, out)

    rest, data = restore("carry", rest, False), restore("replay", data, True)
    carry = rest.replace(replay=rest.replay.replace(data=data))
    logs = {k.removeprefix("log/"): v for k, v in arrays.items() if k.startswith("log/")}
    return carry, logs, header
