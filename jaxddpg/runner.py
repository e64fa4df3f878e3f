"""The thin Python loop around the compiled chunks: progress, early stop, timing.

The chunk function is compiled once (its compile time measured apart), then called back to
back; the logs of all chunks, concatenated, are exactly those of one long scan. The runs axis
is sharded over the devices (``jaxddpg.devices``): runs never exchange data, so each device
steps its own share with no communication.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import numpy as np
from jax.experimental import multihost_utils
from tqdm.auto import tqdm

from envs import registry
from jaxddpg import checkpoint as ckpt
from jaxddpg import compile_cache

from jaxddpg.agents import AGENTS
from jaxddpg.config import Config
from jaxddpg.devices import default_vmap_width, runs_sharding
from jaxddpg.episodes import summarise
from jaxddpg.loop import Carry, StepLog, make_chunks, replay_bytes, window_average


@dataclass
class RunResult:
    """carry: the final state (leading runs axis, on the devices); log: StepLog of numpy arrays
    (runs, env_steps, ...), where a run that stopped early (solved, with stop_when_solved)
    logs zeros after its last step; run_steps: (runs,) the env steps each run ran (its log is
    ``log_of(i)``); solved_episode, diverged_step: (runs,) numpy, -1 where not;
    greedy_score, greedy_step: (runs, chunks) the mean score of the noise-free episodes played
    after each chunk (``Config.eval_episodes``; NaN when 0) and each run's env step then.
    compile_seconds: building the initial state (compiling it, mostly) and compiling the chunk;
    near 0 when this process already compiled the same config and layout."""

    carry: Carry
    log: StepLog
    env_steps: int
    wall_seconds: float
    compile_seconds: float
    solved_episode: np.ndarray
    diverged_step: np.ndarray
    run_steps: np.ndarray
    greedy_score: np.ndarray
    greedy_step: np.ndarray
    resumed_from: int = 0

    def seconds_at(self, step: int) -> float:
        """Wall-clock from this call's start to env step ``step``: the compile, then the
        training time pro rata (after a resume, of the steps this call ran)."""
        ran = max(self.env_steps - self.resumed_from, 1)
        return self.compile_seconds + (self.wall_seconds - self.compile_seconds) * max(step - self.resumed_from, 0) / ran

    def log_of(self, i: int) -> StepLog:
        """Run ``i``'s log (steps, ...), up to the last step it ran."""
        return jax.tree.map(lambda x: x[i, : self.run_steps[i]], self.log)

    def summary_of(self, i: int, task) -> tuple[dict, np.ndarray, np.ndarray]:
        """Run ``i``'s ``episodes.summarise``: its summary, episode scores and lengths."""
        return summarise(self.log_of(i), task, int(self.run_steps[i]), self.wall_seconds, self.compile_seconds, self.seconds_at,
                         (self.greedy_score[i], self.greedy_step[i]))


def to_host(x) -> np.ndarray:
    """A (possibly multi-host) global array as one numpy array on every process."""
    if jax.process_count() > 1 and not x.is_fully_addressable:
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)


def available_memory() -> int | None:
    """Bytes of host memory available now (Linux /proc/meminfo), or None where unknown."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def check_memory(config: Config, runs: int, available: int | None = None) -> None:
    """Refuses, before allocating, run sets whose replay buffers would not fit in memory.

    A chunk holds its input and its output state at once, so the need is counted twice."""
    available = available_memory() if available is None else available
    need = 2 * runs * replay_bytes(config)
    if available is not None and need > 0.9 * available:
        raise MemoryError(
            f"{runs} runs x buffer_size {config.buffer_size:,} need about {need / 2**30:.1f} GiB for their replay "
            f"buffers; {available / 2**30:.1f} GiB is available. Lower buffer_size or the number of runs.")


def fingerprint(config: Config, keys, hyper) -> str:
    """Identifies a run set (config, keys, hyperparameters) so a checkpoint is only resumed by the same one."""
    h = hashlib.sha256(json.dumps(dataclasses.asdict(config), sort_keys=True, default=list).encode())
    for x in jax.tree.leaves((keys, hyper)):
        h.update(np.ascontiguousarray(np.asarray(x)).tobytes())
    return h.hexdigest()[:16]


@dataclass
class _Progress:
    """Where a run set stands between chunks: its state on the devices, the host logs of the
    chunks run so far, their greedy evaluations ((score, step), each (runs,)), and the env
    steps done."""

    carry: Carry
    logs: list
    evals: list
    steps_done: int


def _joined(logs: list) -> StepLog:
    """Chunk logs (runs, steps, ...) joined along steps."""
    return jax.tree.map(lambda *xs: np.concatenate(xs, axis=1), *logs)


def _evals(evals: list, runs: int) -> tuple[np.ndarray, np.ndarray]:
    """Greedy scores and steps, each (runs, chunks)."""
    if not evals:
        return np.zeros((runs, 0), np.float32), np.zeros((runs, 0), np.int32)
    return tuple(np.stack(x, axis=1) for x in zip(*evals))


def _log_arrays(logs: list, evals: list) -> dict[str, np.ndarray]:
    """Chunk logs joined along steps, and the greedy evaluations, as flat name -> array
    (metrics as ``metrics/<name>``, evaluations as ``greedy/score``, ``greedy/step``)."""
    if not logs:
        return {}
    log = _joined(logs)
    out = {k: getattr(log, k) for k in StepLog._fields if k != "metrics"}
    score, step = _evals(evals, log.done.shape[0])
    return out | {f"metrics/{k}": v for k, v in log.metrics.items()} | {"greedy/score": score, "greedy/step": step}


def _log_from_arrays(arrays: dict[str, np.ndarray]) -> tuple[StepLog, list]:
    metrics = {k.removeprefix("metrics/"): v for k, v in arrays.items() if k.startswith("metrics/")}
    evals = list(zip(arrays["greedy/score"].T, arrays["greedy/step"].T))
    return StepLog(**{k: arrays[k] for k in StepLog._fields if k != "metrics"}, metrics=metrics), evals


class ChunkReport(NamedTuple):
    """What ``run``'s ``on_chunk`` callback receives after each chunk: env steps done so far;
    the state (runs on the devices); this chunk's log (host numpy, (runs, steps, ...)); the
    greedy evaluation after it ((runs,) scores and env steps); each run's env steps in this
    chunk and the chunk's wall-clock seconds; the runs' traced hyperparameters (runs,)."""

    steps_done: int
    carry: Carry
    log: StepLog
    greedy: tuple[np.ndarray, np.ndarray]
    stepped: np.ndarray
    seconds: float
    hyper: object


class _Placement(NamedTuple):
    """A run set laid out on the devices: its compiled program, keys, hyperparameters and
    limits (each run's last env step, and whether it stops once solved)."""

    program: "_Program"
    keys: jax.Array
    hyper: object
    limits: tuple
    shapes: object
    runs: int
    padded: int
    fingerprint: str
    to_devices: Callable


def _place(config: Config, keys: np.ndarray, hyper, vmap_width, stop_when_solved: bool) -> _Placement:
    runs = keys.shape[0]
    hyper = config.hyper() if hyper is None else hyper
    hyper = jax.tree.map(lambda x: np.broadcast_to(np.asarray(x, np.float32), (runs,)), hyper)
    limits = (np.full((runs,), config.total_steps, np.int32), np.full((runs,), stop_when_solved))
    sharding, padded = runs_sharding(runs)

    def to_devices(x: np.ndarray) -> jax.Array:
        x = np.concatenate([x, np.repeat(x[-1:], padded - runs, axis=0)]) if padded > runs else x
        return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])

    keys_d, hyper_d, limits_d = jax.tree.map(to_devices, (keys, hyper, limits))
    width = default_vmap_width() if vmap_width == "auto" else vmap_width
    program = _Program.get(config, sharding, width)
    carry_shapes = program.init_shapes(keys_d)
    shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), (carry_shapes, hyper_d, *limits_d))
    return _Placement(program, keys_d, hyper_d, limits_d, shapes, runs, padded, fingerprint(config, keys, hyper), to_devices)


def _start_or_resume(p: _Placement, checkpoint: Path | None, resume: bool) -> _Progress:
    """A fresh initial state, or the checkpoint's (checked against this run set's fingerprint)."""
    carry = jax.block_until_ready(p.program.init(p.keys))
    if checkpoint is None or not resume or not Path(checkpoint).exists():
        return _Progress(carry, [], [], 0)
    saved, saved_logs, header = ckpt.load(checkpoint, carry, {"fingerprint": p.fingerprint})
    steps = header["steps_done"]
    log, evals = _log_from_arrays(saved_logs) if steps else (None, [])
    return _Progress(jax.tree.map(p.to_devices, saved), [log] if steps else [], evals, steps)


def _save(p: _Placement, progress: _Progress, checkpoint: Path) -> None:
    host = jax.tree.map(lambda x: to_host(x)[: p.runs], progress.carry)
    if jax.process_index() == 0:
        ckpt.save(checkpoint, host, _log_arrays(progress.logs, progress.evals),
                  {"fingerprint": p.fingerprint, "steps_done": progress.steps_done})


def run(
    config: Config,
    keys: jax.Array,
    hyper=None,
    stop_when_solved: bool = True,
    progress: bool = True,
    checkpoint: Path | None = None,
    checkpoint_every: int = 1,
    resume: bool = False,
    vmap_width: int | None | str = "auto",
    on_chunk: Callable[[ChunkReport], None] | None = None,
) -> RunResult:
    """Trains ``len(keys)`` independent runs (vmapped, sharded over devices), chunk by chunk.

    hyper: None (the config's values for every run) or ``config.hyper()``'s record with a
    leading runs axis. With ``stop_when_solved`` each run stops after the env step in which
    it solved (its log ends there: ``RunResult.log_of``), and the set stops once all have.
    Every chunk has ``min(chunk_steps, total_steps)`` steps, so one program is compiled.
    checkpoint: a file to save the full state to every ``checkpoint_every`` chunks (and on
    Ctrl-C); with ``resume`` an existing one is loaded first, and the run continues bit for
    bit as if it had never stopped.
    vmap_width: how many of a device's runs step together under ``vmap``; the rest go one
    after another (``lax.map``). None vmaps them all (GPUs); 1 runs them one by one, which
    on CPU is as fast and gives every run the same numbers whatever the device layout
    ("auto": 1 on CPU, None elsewhere).
    on_chunk: called with a ``ChunkReport`` after every chunk (tracking, probes).
    """
    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be >= 1, got {checkpoint_every}")
    keys = np.asarray(keys)
    check_memory(config, keys.shape[0])
    start = time.perf_counter()
    p = _place(config, keys, hyper, vmap_width, stop_when_solved)
    state = _start_or_resume(p, checkpoint, resume)
    resumed_from = state.steps_done
    if state.steps_done < config.total_steps:
        p.program.chunk(_chunk_length(config), p.shapes)
    compile_seconds = time.perf_counter() - start  # placing and compiling (init runs in a blink)
    state = _chunk_loop(config, p, state, stop_when_solved, progress, checkpoint, checkpoint_every, on_chunk)
    log = _joined(state.logs) if state.logs else None
    greedy_score, greedy_step = _evals(state.evals, p.runs)
    carry = state.carry
    return RunResult(
        carry=jax.tree.map(lambda x: x[: p.runs], carry) if p.padded > p.runs else carry,  # slicing copies the buffers
        log=log,
        env_steps=state.steps_done,
        wall_seconds=time.perf_counter() - start,
        compile_seconds=compile_seconds,
        solved_episode=to_host(carry.solved_episode)[: p.runs],
        diverged_step=to_host(carry.diverged_step)[: p.runs],
        run_steps=to_host(carry.step)[: p.runs],
        greedy_score=greedy_score,
        greedy_step=greedy_step,
        resumed_from=resumed_from,
    )


def _chunk_loop(config: Config, p: _Placement, state: _Progress, stop_when_solved: bool, progress: bool,
                checkpoint: Path | None, checkpoint_every: int, on_chunk) -> _Progress:
    """Runs chunks until the budget is spent (or every run solved): progress bar, checkpoints,
    and a last checkpoint on Ctrl-C."""
    runs, length = p.runs, _chunk_length(config)
    bar = tqdm(total=config.total_steps, initial=state.steps_done, unit="step", disable=not progress, dynamic_ncols=True)
    chunk_start, chunks_run = time.perf_counter(), 0
    run_steps = to_host(state.carry.step)[:runs]
    try:
        while state.steps_done < config.total_steps and not (stop_when_solved and _all_solved(state.carry, runs)):
            ran = min(length, config.total_steps - state.steps_done)  # a last, shorter chunk skips its tail
            carry, log, score = p.program.chunk(length, p.shapes)(state.carry, p.hyper, *p.limits)
            log = jax.tree.map(lambda x: to_host(x)[:runs, :ran], log)
            steps = to_host(carry.step)[:runs]
            evaluation = (to_host(score)[:runs], steps)
            state = _Progress(carry, state.logs + [log], state.evals + [evaluation], state.steps_done + ran)
            chunks_run += 1
            now = time.perf_counter()
            stepped, run_steps = steps - run_steps, steps
            episodes, recent = to_host(carry.episodes)[:runs], to_host(carry.recent)[:runs]
            bar.update(ran)
            bar.set_postfix(
                episodes=int(episodes.min()),
                avg100=f"{float(np.median(jax.vmap(window_average)(recent, episodes))):.3f}",
                greedy=f"{float(np.median(evaluation[0])):.2f}",
                solved=f"{int((to_host(carry.solved_episode)[:runs] >= 0).sum())}/{runs}",
                steps_s=f"{stepped.sum() / (now - chunk_start):,.0f}",
            )
            seconds, chunk_start = now - chunk_start, now
            if checkpoint is not None and chunks_run % checkpoint_every == 0:
                _save(p, state, checkpoint)
            if on_chunk is not None:
                hyper = jax.tree.map(lambda x: to_host(x)[:runs], p.hyper)
                on_chunk(ChunkReport(state.steps_done, carry, log, evaluation, stepped, seconds, hyper))
    except KeyboardInterrupt:
        # Interrupted inside a chunk, the state it started from was donated to it and is gone:
        # the last checkpoint written stays the one to resume from.
        if checkpoint is not None and not any(x.is_deleted() for x in jax.tree.leaves(state.carry)):
            _save(p, state, checkpoint)
            print(f"\ninterrupted: state saved to {checkpoint} after {state.steps_done:,} env steps; resume with the same command and --resume")
        elif checkpoint is not None:
            print(f"\ninterrupted inside a chunk: resume with the same command and --resume from the last checkpoint in {checkpoint}")
        raise
    finally:
        bar.close()
    if checkpoint is not None and chunks_run % checkpoint_every:
        _save(p, state, checkpoint)
    return state


class _Program:
    """The compiled init and chunk functions of one config on one device layout, kept for
    the process's lifetime so repeated runs (benchmarks, sweeps of equal groups) compile once."""

    _cache: dict = {}

    def __init__(self, config: Config, sharding, width: int | None, key: tuple):
        """key: everything the programs depend on besides the sources (``compile_cache.traced``)."""
        chunks = make_chunks(config)
        self._chunks, self._compiled, self._key = chunks, {}, key
        self._per_device = lambda fn: jax.shard_map(_over_runs(fn, width), mesh=sharding.mesh, in_specs=sharding.spec,
                                                    out_specs=sharding.spec, check_vma=False)
        self._init, self._initial = self._per_device(chunks.init), {}

    @classmethod
    def get(cls, config: Config, sharding, width: int | None) -> "_Program":
        # the budget and chunking do not enter the compiled step
        key = (config.replace(total_steps=1, chunk_steps=1), tuple(d.id for d in sharding.mesh.devices.flat), width)
        if key not in cls._cache:
            entry = registry.ENVS.get(config.env)  # what the config names but does not hold
            source = (entry.make.__module__, entry.make.__qualname__, entry.num_agents, entry.task) if entry else None
            maker = AGENTS.get(config.algorithm)
            cls._cache[key] = cls(config, sharding, width, key + (source, maker and (maker.__module__, maker.__qualname__)))
        return cls._cache[key]

    def init_shapes(self, keys):
        """The initial state's shapes for ``keys`` (runs, 2), without building it."""
        return jax.eval_shape(self._init, keys)

    def init(self, keys):
        """The initial state of each run (compiled once per shape and layout of ``keys``)."""
        shape = jax.ShapeDtypeStruct(keys.shape, keys.dtype, sharding=keys.sharding)
        if shape not in self._initial:
            self._initial[shape] = compile_cache.traced(self._init, (shape,), donate=0, what=("init", self._key))
        return self._initial[shape](keys)

    def chunk(self, length: int, shapes):
        """``(carry, hyper, end, stop) -> (carry, log, greedy score)`` over ``length`` env
        steps, then the greedy evaluation of the carry it ends with, compiled."""
        key = (length, jax.tree.structure(shapes), tuple(x.shape for x in jax.tree.leaves(shapes)))
        if key not in self._compiled:
            def chunk(carry, hyper, end, stop):
                carry, log = self._chunks.run(carry, hyper, length, end, stop)
                return carry, log, self._chunks.evaluate(carry)

            self._compiled[key] = compile_cache.traced(self._per_device(chunk), shapes, donate=1,
                                                       what=("chunk", self._key, length))
        return self._compiled[key]


def _over_runs(fn, width: int | None):
    """fn over a leading runs axis: vmapped ``width`` runs at a time (None: all at once)."""
    if width is None:
        return jax.vmap(fn)
    return lambda *args: jax.lax.map(lambda a: fn(*a), args, batch_size=width if width > 1 else None)


def _chunk_length(config: Config) -> int:
    return min(config.chunk_steps, config.total_steps)


def _all_solved(carry: Carry, runs: int) -> bool:
    return bool(np.all(to_host(carry.solved_episode)[:runs] >= 0))
