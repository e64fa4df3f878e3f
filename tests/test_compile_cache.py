"""Programs kept on disk (``compile_cache.traced``): a later process loads the trace instead
of redoing it, gets the same numbers, and any change to what the trace read retraces."""
import dataclasses
import importlib
from pathlib import Path
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxddpg import compile_cache


@pytest.fixture
def cache_dir(tmp_path):
    yield from _cache_at(str(tmp_path))


def _cache_at(directory):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", directory)
    try:
        yield directory and Path(directory)
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def _step(state, x):
    return {"total": state["total"] + jnp.sum(x**2), "count": state["count"] + 1}, jnp.tanh(x)


def _refuses_to_trace(*_):
    raise AssertionError("traced again")


ARGS = ({"total": jnp.float32(1.5), "count": jnp.int32(0)}, jnp.arange(6.0).reshape(2, 3))


def test_a_kept_program_is_loaded_without_tracing_and_gives_the_same_numbers(cache_dir):
    first = compile_cache.traced(_step, ARGS, donate=0, what=("step", 1))
    assert len(list((cache_dir / "programs").glob("*.jax"))) == 1
    loaded = compile_cache.traced(_refuses_to_trace, ARGS, donate=0, what=("step", 1))  # from disk
    expected = jax.jit(_step)(*ARGS)
    for fn in (first, loaded):
        jax.tree.map(np.testing.assert_array_equal, fn(*ARGS), expected)
    with pytest.raises(AssertionError, match="traced again"):  # another static input: another program
        compile_cache.traced(_refuses_to_trace, ARGS, donate=0, what=("step", 2))
    with pytest.raises(AssertionError, match="traced again"):  # other shapes
        compile_cache.traced(_refuses_to_trace, (ARGS[0], jnp.zeros((2, 4))), donate=0, what=("step", 1))


@pytest.mark.parametrize("lowering", ["threefry_unrolled", "cholesky_inlined"])
def test_each_cpu_lowering_is_part_of_a_kept_programs_key(lowering, cache_dir, monkeypatch):
    """The unrolled and the rolled threefry (the same bits), LAPACK's Cholesky and XLA's ops
    (the same factors to rounding), are other programs: a process that did not call
    ``devices.use_cpu_lowerings`` must not load the other's."""
    applied = getattr(compile_cache, lowering)()
    compile_cache.traced(_step, ARGS, donate=0, what="key")
    monkeypatch.setattr(compile_cache, lowering, lambda: not applied)
    with pytest.raises(AssertionError, match="traced again"):
        compile_cache.traced(_refuses_to_trace, ARGS, donate=0, what="key")


def test_an_unreadable_entry_is_traced_again_and_rewritten(cache_dir):
    compile_cache.traced(_step, ARGS, donate=0, what="step")
    (entry,) = (cache_dir / "programs").glob("*.jax")
    entry.write_bytes(b"not a program")
    again = compile_cache.traced(_step, ARGS, donate=0, what="step")
    jax.tree.map(np.testing.assert_array_equal, again(*ARGS), jax.jit(_step)(*ARGS))
    assert entry.read_bytes() != b"not a program"


@pytest.fixture
def no_cache():
    yield from _cache_at(None)


def test_without_the_persistent_cache_nothing_is_kept(tmp_path, no_cache):
    fn = compile_cache.traced(_step, ARGS, donate=0, what="step")
    jax.tree.map(np.testing.assert_array_equal, fn(*ARGS), jax.jit(_step)(*ARGS))
    assert not list(tmp_path.rglob("*.jax"))


def test_editing_a_loaded_module_outside_the_installation_changes_the_key(tmp_path, monkeypatch):
    (tmp_path / "user_env.py").write_text("SCALE = 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    module = importlib.import_module("user_env")
    try:
        before = compile_cache._sources_digest()
        (tmp_path / "user_env.py").write_text("SCALE = 2.0\n")
        assert compile_cache._sources_digest() != before
    finally:
        sys.modules.pop(module.__name__)


def test_a_second_process_runs_the_kept_programs_and_matches_the_first(tmp_path):
    """The runner's init and chunk programs, traced, compiled and kept by one process from an
    empty cache, then loaded by the next (which writes nothing new), give the same numbers."""
    from shared import TINY

    c = TINY.replace(eval_episodes=2)  # the greedy evaluation is part of the chunk program
    script = textwrap.dedent(f"""
        import sys, jax, numpy as np
        from jaxddpg import compile_cache
        compile_cache.enable({str(tmp_path / "cache")!r})
        from jaxddpg import Config
        from jaxddpg.runner import run
        c = Config(**{dataclasses.asdict(c)!r})
        r = run(c, jax.random.split(jax.random.PRNGKey(4), 2), progress=False, stop_when_solved=False)
        np.savez(sys.argv[1], *[np.asarray(x) for x in jax.tree.leaves((r.log, r.greedy_score, r.carry))])
    """)
    programs = tmp_path / "cache" / "programs"
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "cold.npz")], check=True)
    kept = {p: p.stat().st_mtime_ns for p in programs.glob("*.jax")}
    assert len(kept) == 2  # init and chunk
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "warm.npz")], check=True)
    assert {p: p.stat().st_mtime_ns for p in programs.glob("*.jax")} == kept
    with np.load(tmp_path / "cold.npz") as cold, np.load(tmp_path / "warm.npz") as warm:
        assert cold.files == warm.files and len(cold.files) > 10
        for name in cold.files:
            np.testing.assert_array_equal(warm[name], cold[name], err_msg=name)


def test_one_config_runs_run_sets_of_any_size_in_one_process():
    """The runner keeps one program per config and layout; its init and chunks are compiled
    per shape, so a later run set of another size is not called with the first one's."""
    from jaxddpg.runner import run
    from shared import TINY

    for runs in (1, 3, 2):
        r = run(TINY, jax.random.split(jax.random.PRNGKey(0), runs), progress=False, stop_when_solved=False)
        assert r.log.done.shape[:2] == (runs, TINY.total_steps)
