"""The thin Python loop around the compiled chunks: progress, early stop, timing.

The chunk function is compiled once (its compile time measured apart), then called back to
back; the logs of all chunks, concatenated, are exactly those of one long scan.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import jax
import numpy as np
from tqdm.auto import tqdm

from jaxddpg.config import Config
from jaxddpg.ddpg import Hyper
from jaxddpg.loop import Carry, StepLog, make_chunks


@dataclass
class RunResult:
    """carry: the final state (leading runs axis); log: StepLog of numpy arrays (runs, steps, ...)."""

    carry: Carry
    log: StepLog
    env_steps: int
    wall_seconds: float
    compile_seconds: float


def run(
    config: Config,
    keys: jax.Array,
    hyper: Hyper | None = None,
    stop_when_solved: bool = True,
    progress: bool = True,
) -> RunResult:
    """Trains ``len(keys)`` independent runs (vmapped), chunk by chunk.

    hyper: None (the config's values for every run) or a Hyper with a leading runs axis.
    Stops after the chunk in which every run has solved, unless ``stop_when_solved`` is False.
    """
    runs = keys.shape[0]
    chunks = make_chunks(config)
    if hyper is None:
        hyper = jax.tree.map(lambda x: np.broadcast_to(x, (runs,)), Hyper.from_config(config))
    start = time.perf_counter()
    carry = jax.jit(jax.vmap(chunks.init))(keys)
    shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (carry, hyper))

    def compiled(length: int):
        fn = jax.jit(jax.vmap(lambda c, h: chunks.run(c, h, length)), donate_argnums=0)
        return fn.lower(*shapes).compile()

    steps_left = config.total_steps
    first = min(config.chunk_steps, steps_left)
    compile_start = time.perf_counter()
    chunk_fn = {first: compiled(first)}
    compile_seconds = time.perf_counter() - compile_start

    logs, done_steps = [], 0
    bar = tqdm(total=config.total_steps, unit="step", disable=not progress, dynamic_ncols=True)
    chunk_start = time.perf_counter()
    while steps_left > 0:
        length = min(config.chunk_steps, steps_left)
        if length not in chunk_fn:  # the last, shorter chunk
            chunk_fn[length] = compiled(length)
        carry, log = chunk_fn[length](carry, hyper)
        log = jax.tree.map(np.asarray, log)
        logs.append(log)
        steps_left -= length
        done_steps += length
        now = time.perf_counter()
        solved = np.asarray(carry.solved_episode)
        bar.update(length)
        bar.set_postfix(
            episodes=int(np.asarray(carry.episodes).min()),
            avg100=f"{float(np.median(log.avg100[:, -1])):.3f}",
            solved=f"{int((solved >= 0).sum())}/{runs}",
            steps_s=f"{length * runs / (now - chunk_start):,.0f}",
        )
        chunk_start = now
        if stop_when_solved and np.all(solved >= 0):
            break
    bar.close()
    log = jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *logs)
    return RunResult(
        carry=carry,
        log=log,
        env_steps=done_steps,
        wall_seconds=time.perf_counter() - start,
        compile_seconds=compile_seconds,
    )
