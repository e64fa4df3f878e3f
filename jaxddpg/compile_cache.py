"""Compile once per machine: JAX's persistent compilation cache, and traced programs kept as
``jax.export`` artifacts, both on by default for the CLIs and benchmarks.

A second ``train`` or ``sweep`` of the same config (same shapes, same code, same JAX) then
loads its programs from disk instead of tracing and compiling them again. A cached program
is the one JAX would trace and XLA would compile, so the numbers do not change.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import os
import pickle
import sys
from pathlib import Path
from typing import Callable

import jax

from jaxddpg.cholesky import inlined as cholesky_inlined
from jaxddpg.devices import threefry_unrolled


def default_dir() -> Path:
    """``$JAXDDPG_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxddpg/xla`` (``~/.cache/jaxddpg/xla``)."""
    if os.environ.get("JAXDDPG_CACHE_DIR"):
        return Path(os.environ["JAXDDPG_CACHE_DIR"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "jaxddpg" / "xla"


def enable(directory: Path | None = None) -> Path:
    """Caches every compiled program (however quick to compile) under ``directory`` (default
    ``default_dir()``); a cache directory the user already gave JAX is kept. Call it before
    the first compile. Returns the directory in use."""
    current = jax.config.jax_compilation_cache_dir
    if current and directory is None:
        return Path(current)
    path = Path(directory) if directory is not None else default_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return path


def disable() -> None:
    """Compile everything afresh (``--no-compile-cache``)."""
    jax.config.update("jax_compilation_cache_dir", None)


def use(enabled: bool) -> Path | None:
    """``enable()`` or ``disable()``, as the CLIs' ``--compile-cache/--no-compile-cache`` ask."""
    if enabled:
        return enable()
    disable()
    return None


_PACKAGES = ("jax", "jaxlib", "flax", "optax", "chex", "numpy")
_FLAGS = ("jax_enable_x64", "jax_default_matmul_precision", "jax_threefry_partitionable")


@functools.lru_cache(maxsize=None)
def _resolved(file: str) -> Path:
    """A module file's real path, resolved once per process (a call per loaded module, per
    program, cost more than hashing the sources)."""
    return Path(file).resolve()


def _sources_digest() -> str:
    """A hash of the Python sources a trace may read: jaxddpg's and envs' own, and every
    loaded module outside the Python installation (a user's env or agent, tests), so an edit
    to any of them retraces."""
    root = Path(__file__).resolve().parent.parent
    installed = tuple(str(_resolved(p)) for p in {sys.prefix, sys.base_prefix, sys.exec_prefix})
    files = {_resolved(str(p)) for package in ("jaxddpg", "envs") for p in (root / package).rglob("*.py")}
    for module in list(sys.modules.values()):
        file = getattr(module, "__file__", None)
        if file and file.endswith(".py") and not str(path := _resolved(file)).startswith(installed):
            files.add(path)
    h = hashlib.sha256()
    for path in sorted(files):
        h.update(str(path).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def traced(fn: Callable, args: tuple, donate: int, what) -> Callable:
    """``fn`` jitted (its first ``donate`` arguments donated), lowered for ``args`` (arrays or
    ShapeDtypeStructs) and compiled, with its trace kept on disk as a ``jax.export`` artifact
    next to the persistent cache: a later process loads it instead of tracing ``fn`` again.

    ``what`` (any repr-able value) names every static input of ``fn``: its config, lengths,
    layout. The key joins it with the argument shapes and shardings, the devices, the library
    versions, a few JAX flags, the threefry and Cholesky lowerings and a hash of the sources. An unreadable entry is traced again
    and rewritten. When the persistent cache is off, or on several processes, ``fn`` is
    traced as usual. The returned function takes and returns the same trees as ``fn``."""
    directory = jax.config.jax_compilation_cache_dir
    if not directory or jax.process_count() > 1:
        return jax.jit(fn, donate_argnums=tuple(range(donate))).lower(*args).compile()
    leaves, in_tree = jax.tree.flatten(args)
    key = hashlib.sha256(repr((what, in_tree, [(x.shape, x.dtype, getattr(x, "sharding", None)) for x in leaves],
                               [(d.platform, d.device_kind, d.id) for d in jax.devices()],
                               [importlib.metadata.version(p) for p in _PACKAGES], _sources_digest(),
                               [getattr(jax.config, f, None) for f in _FLAGS], threefry_unrolled(), cholesky_inlined())).encode()).hexdigest()
    path = Path(directory) / "programs" / f"{key[:32]}.jax"
    donated = tuple(range(len(jax.tree.leaves(args[:donate]))))
    try:
        exported, out_tree = pickle.loads(path.read_bytes())
        exported = jax.export.deserialize(exported)
    except Exception:  # missing, or not readable by this process: trace afresh
        out_trees = []

        def flat(*xs):
            out, tree = jax.tree.flatten(fn(*jax.tree.unflatten(in_tree, xs)))
            out_trees.append(tree)
            return out

        exported = jax.export.export(jax.jit(flat, donate_argnums=donated))(*leaves)
        out_tree = out_trees[0]
        try:
            blob = pickle.dumps((bytes(exported.serialize()), out_tree))
        except (pickle.PicklingError, AttributeError, ValueError):
            blob = None  # a tree of local classes: traced afresh each time
        if blob is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_bytes(blob)
            tmp.replace(path)
    compiled = jax.jit(exported.call, donate_argnums=donated).lower(*leaves).compile()
    return lambda *xs: jax.tree.unflatten(out_tree, compiled(*jax.tree.leaves(xs)))
