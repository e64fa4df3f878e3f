"""JAX's persistent compilation cache, on by default for the CLIs and benchmarks.

A second ``train`` or ``sweep`` of the same config (same shapes, same code, same JAX) then
loads its compiled programs from disk instead of compiling them again. A cached executable is
the one XLA would compile, so the numbers do not change.
"""
from __future__ import annotations

import os
from pathlib import Path

import jax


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
