"""The thin Python loop around the compiled chunks: progress, early stop, timing.

The chunk function is compiled once (its compile time measured apart), then called back to
back; the logs of all chunks, concatenated, are exactly those of one long scan. The runs axis
is sharded over the devices (``jaxddpg.devices``): runs never exchange data, so each device
steps its own share with no communication. A device's runs are held as slots, one state per
slot (``_Layout``): each chunk call steps one slot, one run (or ``vmap_width`` runs) on every
device, in place; a loop over the runs inside one program would copy each run's state, replay
buffer included, in and out of the stacked state every chunk.
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils
from tqdm.auto import tqdm

from envs import registry
from jaxddpg import checkpoint as ckpt
from jaxddpg import compile_cache

from jaxddpg.agents import AGENTS
from jaxddpg.config import Config, check_count, check_seconds, traced_fields
from jaxddpg.devices import default_vmap_width, runs_sharding
from jaxddpg.episodes import summarise
from jaxddpg.loop import Carry, StepLog, make_chunks, replay_bytes, window_average


@dataclass
class RunResult:
    """carry: the final state (leading runs axis; host numpy, joined from the devices' slots
    when first read); log: StepLog of numpy arrays
    (runs, env_steps, ...), where a run that stopped early (solved, with stop_when_solved)
    logs zeros after its last step; run_steps: (runs,) the env steps each run ran (its log is
    ``log_of(i)``); solved_episode, diverged_step: (runs,) numpy, -1 where not;
    greedy_score, greedy_step: (runs, chunks) the mean score of the noise-free episodes played
    after each chunk (``Config.eval_episodes``; NaN when 0) and each run's env step then.
    compile_seconds: building the initial state (compiling it, mostly) and compiling the chunk;
    near 0 when this process already compiled the same config and layout."""

    slots: list
    layout: "_Layout"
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
    earlier: tuple[float, float] = (0.0, 0.0)

    @functools.cached_property
    def carry(self) -> Carry:
        return self.layout.host(self.slots)

    def seconds_at(self, step: int) -> float:
        """Wall-clock from the run's start to env step ``step``, over every call that ran it:
        each call's compile, then its training time pro rata over the steps it ran.
        ``earlier``: (wall, compile) seconds of the calls before a resume, to its checkpoint."""
        wall, compile_s = self.earlier
        if step <= self.resumed_from:
            return compile_s + (wall - compile_s) * step / max(self.resumed_from, 1)
        here_wall, here_compile = self.wall_seconds - wall, self.compile_seconds - compile_s
        ran = max(self.env_steps - self.resumed_from, 1)
        return wall + here_compile + (here_wall - here_compile) * (step - self.resumed_from) / ran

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

    The states live on the devices; the final state joined on the host (``RunResult.carry``)
    or a checkpoint's host copy needs as much again, so the need is counted twice."""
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
    """Where a run set stands between chunks: its state on the devices (one Carry per slot,
    ``_Layout``), the host logs of the chunks run so far, their greedy evaluations ((score,
    step), each (runs,)), the env steps done, the (wall, compile) seconds of the calls
    that ran it before this one, up to the checkpoint it resumed from, and the traced values
    per slot where an ``Exploit`` changed them (None: the placement's)."""

    carry: list
    logs: list
    evals: list
    steps_done: int
    earlier: tuple[float, float] = (0.0, 0.0)
    hyper: list | None = None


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
    the state without its replay buffers (host numpy, (runs, ...)); this chunk's log (host
    numpy, (runs, steps, ...)); the greedy evaluation after it ((runs,) scores and env
    steps); each run's env steps in this chunk and the chunk's wall-clock seconds; the runs'
    traced hyperparameters (runs,)."""

    steps_done: int
    carry: Carry
    log: StepLog
    greedy: tuple[np.ndarray, np.ndarray]
    stepped: np.ndarray
    seconds: float
    hyper: object


class Restart(NamedTuple):
    """An ``on_chunk`` answer that hands runs' places to new runs, as a search does with the
    trials it finished or pruned: run ``runs[j]`` starts afresh from key ``keys[j]`` with the
    traced values of row j of ``hyper`` (a ``Config.hyper()`` record of (len(runs),)
    arrays), from env step 0 with its own full budget, and each run in ``halt`` stops where it
    is. The fresh states come from the compiled init and are written into the slots in place:
    nothing recompiles. keys: (len(runs), 2) uint32."""

    runs: np.ndarray
    keys: np.ndarray
    hyper: object
    halt: np.ndarray = np.zeros(0, np.int64)


class Exploit(NamedTuple):
    """An ``on_chunk`` answer of population-based training: run ``dst[j]`` takes run
    ``src[j]``'s agent state (networks, targets, optimiser and noise states) and, with
    ``replay``, its replay buffer, as they were after the chunk; then every run's traced values
    become ``hyper`` (a ``Config.hyper()`` record of (runs,) arrays). Its own env, key, step
    and episode record stay. A checkpoint saved after the chunk holds the result."""

    dst: np.ndarray
    src: np.ndarray
    hyper: object
    replay: bool = False


class _Layout(NamedTuple):
    """Where each run's state lives: ``slots`` states, each holding ``width`` runs on each of
    ``devices`` devices (a leading axis of ``devices * width``, sharded by ``sharding``).

    Run ``r`` (of ``padded``, the runs rounded up with copies of the last) is on device
    ``r % devices``, dealt round the devices as cards are, at slot ``r // (devices * width)``:
    a sweep's seeds of one setting spread over every device, so a device's share of slow and
    fast runs evens out. Every chunk call steps one slot and updates it in place (it is
    donated)."""

    sharding: object
    devices: int
    width: int
    slots: int
    runs: int

    @classmethod
    def of(cls, runs: int, width: int | None) -> "_Layout":
        sharding, padded = runs_sharding(runs)
        devices = len(sharding.mesh.devices.flat)
        per_device = padded // devices
        width = per_device if width is None else min(width, per_device)
        return cls(sharding, devices, width, -(-per_device // width), runs)

    @property
    def padded(self) -> int:
        return self.devices * self.width * self.slots

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """(runs, ...) -> one (devices * width, ...) array per slot."""
        x = np.asarray(x)
        x = np.concatenate([x, np.repeat(x[-1:], self.padded - self.runs, axis=0)]) if self.padded > self.runs else x
        x = x.reshape(self.slots, self.width, self.devices, *x.shape[1:]).swapaxes(1, 2)
        return list(x.reshape(self.slots, self.devices * self.width, *x.shape[3:]))

    def join(self, parts: list) -> np.ndarray:
        """The inverse of ``split``: per-slot arrays (on the host or the devices) -> (runs, ...) numpy."""
        x = np.stack([to_host(part) for part in parts])
        x = x.reshape(self.slots, self.devices, self.width, *x.shape[2:]).swapaxes(1, 2)
        return x.reshape(self.padded, *x.shape[3:])[: self.runs]

    def field(self, slots: list, name: str) -> np.ndarray:
        """One Carry field of every run, (runs, ...) numpy, from the per-slot states."""
        return self.join([getattr(c, name) for c in slots])

    def host(self, slots: list):
        """A pytree of per-slot states as one of (runs, ...) numpy arrays."""
        return jax.tree.map(lambda *parts: self.join(parts), *slots)

    def place(self, tree) -> list:
        """A pytree of (runs, ...) host arrays as one pytree of device arrays per slot."""
        parts = jax.tree.map(self.split, tree)
        return [jax.tree.map(lambda x: jax.make_array_from_callback(x.shape, self.sharding, lambda idx: x[idx]),
                             jax.tree.map(lambda xs: xs[i], parts, is_leaf=lambda v: isinstance(v, list)))
                for i in range(self.slots)]


class _Placement(NamedTuple):
    """A run set laid out on the devices: its compiled program, and per slot its keys,
    traced hyperparameters and limits (each run's last env step, and whether it stops once
    solved)."""

    program: "_Program"
    layout: _Layout
    keys: list
    hyper: list
    limits: list
    shapes: object
    runs: int
    fingerprint: str


def _place(config: Config, keys: np.ndarray, hyper, vmap_width, stop_when_solved: bool) -> _Placement:
    runs = keys.shape[0]
    hyper = config.hyper() if hyper is None else hyper
    hyper = jax.tree.map(lambda x: np.broadcast_to(np.asarray(x, np.float32), (runs,)), hyper)
    limits = (np.full((runs,), config.total_steps, np.int32), np.full((runs,), stop_when_solved))
    width = default_vmap_width() if vmap_width == "auto" else vmap_width
    layout = _Layout.of(runs, width)
    keys_d, hyper_d, limits_d = layout.place(keys), layout.place(hyper), layout.place(limits)
    program = _Program.get(config, layout.sharding, layout.width)
    carry_shapes = program.init_shapes(keys_d[0])
    shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=layout.sharding),
                          (carry_shapes, hyper_d[0], *limits_d[0]))
    return _Placement(program, layout, keys_d, hyper_d, limits_d, shapes, runs, fingerprint(config, keys, hyper))


def _start_or_resume(p: _Placement, checkpoint: Path | None, resume: bool) -> _Progress:
    """A fresh initial state, or the checkpoint's (checked against this run set's fingerprint).

    Where the checkpoint is missing but the one before it is there (a kill between the two
    renames of ``checkpoint.save``), that one is resumed, and the run says so."""
    found = None if checkpoint is None or not resume else next(
        (f for f in (Path(checkpoint), ckpt.previous(checkpoint)) if f.exists()), None)
    if found is None:
        return _Progress([jax.block_until_ready(p.program.init(k)) for k in p.keys], [], [], 0)
    if found != Path(checkpoint):
        print(f"{checkpoint} is missing: resuming from the one before it, {found}", file=sys.stderr)
    template = jax.tree.map(lambda x: jax.ShapeDtypeStruct((p.runs, *x.shape[1:]), x.dtype), p.shapes[0])
    saved, saved_logs, header = ckpt.load(found, template, {"fingerprint": p.fingerprint})
    steps = header["steps_done"]
    log, evals = _log_from_arrays(saved_logs) if steps else (None, [])
    earlier = (header.get("wall_seconds", 0.0), header.get("compile_seconds", 0.0))
    record = type(p.hyper[0])  # the traced values an Exploit set, where the checkpoint holds them
    hyper = (p.layout.place(record(*(saved_logs[f"hyper/{k}"] for k in record._fields)))
             if f"hyper/{record._fields[0]}" in saved_logs else None)
    return _Progress(p.layout.place(saved), [log] if steps else [], evals, steps, earlier, hyper)


def _save(p: _Placement, progress: _Progress, checkpoint: Path, clock: "_Clock") -> None:
    host = p.layout.host(progress.carry)
    wall, compile_s = clock.totals(progress.earlier)
    hyper = {} if progress.hyper is None else {f"hyper/{k}": v for k, v in p.layout.host(progress.hyper)._asdict().items()}
    if jax.process_index() == 0:
        ckpt.save(checkpoint, host, _log_arrays(progress.logs, progress.evals) | hyper,
                  {"fingerprint": p.fingerprint, "steps_done": progress.steps_done, "wall_seconds": wall,
                   "compile_seconds": compile_s})


class _Clock(NamedTuple):
    """This call's start (``time.perf_counter``) and compile seconds."""

    start: float
    compile_seconds: float

    def totals(self, earlier: tuple[float, float]) -> tuple[float, float]:
        """(wall, compile) seconds of the run so far, the calls before this one included."""
        return earlier[0] + time.perf_counter() - self.start, earlier[1] + self.compile_seconds


def run(
    config: Config,
    keys: jax.Array,
    hyper=None,
    stop_when_solved: bool = True,
    progress: bool = True,
    checkpoint: Path | None = None,
    checkpoint_every: int = 1,
    checkpoint_seconds: float = 0.0,
    resume: bool = False,
    vmap_width: int | None | str = "auto",
    on_chunk: Callable[[ChunkReport], bool | None] | None = None,
) -> RunResult:
    """Trains ``len(keys)`` independent runs (sharded over devices), chunk by chunk.

    hyper: None (the config's values for every run) or ``config.hyper()``'s record with a
    leading runs axis. With ``stop_when_solved`` each run stops after the env step in which
    it solved (its log ends there: ``RunResult.log_of``), and the set stops once all have.
    Every chunk has ``min(chunk_steps, total_steps)`` steps, so one program is compiled.
    checkpoint: a file to save the full state to every ``checkpoint_every`` chunks, but no
    sooner than ``checkpoint_seconds`` after the last save, and at the end (and on Ctrl-C);
    with ``resume`` an existing one is loaded first, and the run continues bit for bit as if
    it had never stopped. A save copies and writes the whole state, replay included: with
    short chunks, saving after each one took as long as the training.
    vmap_width: how many of a device's runs step together under ``vmap``; the rest go one
    slot after another (``_Layout``). None vmaps them all (GPUs); 1 runs them one by one,
    which on CPU is as fast and gives every run the same numbers whatever the device layout
    ("auto": 1 on CPU, None elsewhere).
    on_chunk: called with a ``ChunkReport`` after every chunk (tracking, probes); a true
    return stops the set after that chunk, as a stopping rule of the caller's; a ``Restart``
    starts new runs in the places of some (a run without a checkpoint only), and an
    ``Exploit`` copies runs' agents into others and sets the traced values. A checkpoint saved
    after the chunk holds what the callback changed. The set ends once no run has steps left.
    """
    check_count("checkpoint_every", checkpoint_every)
    check_seconds("checkpoint_seconds", checkpoint_seconds)
    keys = np.asarray(keys)
    check_memory(config, keys.shape[0])
    start = time.perf_counter()
    p = _place(config, keys, hyper, vmap_width, stop_when_solved)
    state = _start_or_resume(p, checkpoint, resume)
    resumed_from = state.steps_done
    if state.steps_done < config.total_steps:
        p.program.chunk(_chunk_length(config), p.shapes)
    clock = _Clock(start, time.perf_counter() - start)  # placing and compiling (init runs in a blink)
    state = _chunk_loop(config, p, state, stop_when_solved, progress, _Saves(checkpoint, checkpoint_every, checkpoint_seconds),
                        on_chunk, clock)
    log = _joined(state.logs) if state.logs else None
    greedy_score, greedy_step = _evals(state.evals, p.runs)
    field = functools.partial(p.layout.field, state.carry)
    wall, compile_seconds = clock.totals(state.earlier)
    return RunResult(
        slots=state.carry,
        layout=p.layout,
        log=log,
        env_steps=state.steps_done,
        wall_seconds=wall,
        compile_seconds=compile_seconds,
        solved_episode=field("solved_episode"),
        diverged_step=field("diverged_step"),
        run_steps=field("step"),
        greedy_score=greedy_score,
        greedy_step=greedy_step,
        resumed_from=resumed_from,
        earlier=state.earlier,
    )


class _Saves(NamedTuple):
    """Where the chunk loop saves the state (None: nowhere), after every ``every`` chunks and
    no sooner than ``seconds`` after the last save."""

    path: Path | None
    every: int
    seconds: float


class Interrupted(KeyboardInterrupt):
    """A run stopped by Ctrl-C or SIGTERM after the chunk that was running, saved first
    where it has a checkpoint."""


class _StopAfterChunk:
    """While active (in the main thread), Ctrl-C and SIGTERM ask the chunk loop to stop after
    the running chunk, so that chunk is kept; a second one stops at once."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.requested, self._before = None, {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._before = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc):
        for s, handler in self._before.items():
            signal.signal(s, handler)

    def _handle(self, signum, frame):
        if self.requested is not None:
            raise KeyboardInterrupt
        self.requested = signal.Signals(signum).name
        print(f"\n{self.requested}: stopping after the running chunk to keep it (again to stop now and lose it)",
              file=sys.stderr, flush=True)


def _chunk_loop(config: Config, p: _Placement, state: _Progress, stop_when_solved: bool, progress: bool, saves: _Saves,
                on_chunk, clock: _Clock) -> _Progress:
    """Runs chunks until the budget is spent (or every run solved, or on_chunk says enough):
    progress bar, checkpoints, and a last checkpoint at the end and when Ctrl-C or SIGTERM
    stops it after a chunk."""
    runs, length, layout, checkpoint = p.runs, _chunk_length(config), p.layout, saves.path
    bar = tqdm(total=config.total_steps, initial=state.steps_done, unit="step", disable=not progress, dynamic_ncols=True)
    chunk_start = saved_at = time.perf_counter()
    unsaved = 0  # chunks run since the last save
    saved_steps = state.steps_done if state.steps_done else None  # what the checkpoint on disk holds
    run_steps = layout.field(state.carry, "step")
    chunk = p.program.chunk(length, p.shapes)
    enough = False  # what on_chunk last said
    places = _Places(p.keys, state.hyper or p.hyper, p.limits, layout.host(p.limits))  # what a Restart or Exploit changes
    try:
        with _StopAfterChunk() as stop:
            while not enough:
                left = places.steps_left(run_steps, layout.field(state.carry, "solved_episode"))
                if not left.any():
                    break
                ran = min(length, int(left.max()))  # a last, shorter chunk skips its tail
                outs = [chunk(c, h, *lim) for c, h, lim in zip(state.carry, places.hyper, places.limits)]  # dispatched together
                carry = [o[0] for o in outs]
                log = jax.tree.map(lambda *xs: layout.join(xs)[:, :ran], *[o[1] for o in outs])
                steps = layout.field(carry, "step")
                evaluation = (layout.join([o[2] for o in outs]), steps)
                state = dataclasses.replace(state, carry=carry, logs=state.logs + [log], evals=state.evals + [evaluation],
                                       steps_done=state.steps_done + ran)
                unsaved += 1
                now = time.perf_counter()
                stepped, run_steps = steps - run_steps, steps
                episodes, recent = layout.field(carry, "episodes"), layout.field(carry, "recent")
                bar.update(ran)
                elo = {"elo": f"{float(np.median(log.metrics['elo'][:, -1])):.0f}"} if "elo" in log.metrics else {}
                bar.set_postfix(
                    episodes=int(episodes.min()),
                    avg100=f"{float(np.median(jax.vmap(window_average)(recent, episodes))):.3f}",
                    greedy=f"{float(np.median(evaluation[0])):.2f}",
                    solved=f"{int((layout.field(carry, 'solved_episode') >= 0).sum())}/{runs}",
                    **elo,
                    steps_s=f"{stepped.sum() / (now - chunk_start):,.0f}",
                )
                seconds, chunk_start = now - chunk_start, now
                if on_chunk is not None:
                    small = layout.host([c.replace(replay=None) for c in carry])
                    answer = on_chunk(ChunkReport(state.steps_done, small, log, evaluation, stepped, seconds, layout.host(places.hyper)))
                    if isinstance(answer, Restart):
                        if checkpoint is not None:
                            raise ValueError("a Restart needs a run without a checkpoint: its runs would no longer match it")
                        places, carry = places.restart(p, carry, answer, config.total_steps)
                        run_steps = layout.field(carry, "step")
                        left = places.steps_left(run_steps, layout.field(carry, "solved_episode"))
                        bar.total = state.steps_done + int(left.max(initial=0))
                        bar.refresh()
                    elif isinstance(answer, Exploit):
                        places, carry = places.exploit(p, carry, answer)
                    else:
                        enough = bool(answer)
                    state = dataclasses.replace(state, carry=carry, hyper=places.hyper)
                if checkpoint is not None and unsaved >= saves.every and now - saved_at >= saves.seconds:
                    _save(p, state, checkpoint, clock)
                    saved_at, unsaved, saved_steps = time.perf_counter(), 0, state.steps_done
                if stop.requested:
                    if checkpoint is not None and unsaved:
                        _save(p, state, checkpoint, clock)
                    kept = (f"saved to {checkpoint}; resume with the same command and --resume" if checkpoint is not None
                            else "nothing saved (no checkpoint)")
                    print(f"{stop.requested}: stopped after {state.steps_done:,} env steps, {kept}", file=sys.stderr)
                    raise Interrupted
    except KeyboardInterrupt as e:
        if not isinstance(e, Interrupted) and checkpoint is not None:
            # Stopped inside a chunk: the state it started from was donated to it and is gone.
            kept = (f"the last checkpoint, {checkpoint}, holds {saved_steps:,} env steps; resume from it with --resume"
                    if saved_steps is not None else "nothing was saved yet")
            print(f"\ninterrupted inside a chunk after {state.steps_done:,} env steps: {kept}", file=sys.stderr)
        raise
    finally:
        bar.close()
    if checkpoint is not None and unsaved:
        _save(p, state, checkpoint, clock)
    return state


class _Places(NamedTuple):
    """Per slot, the keys, traced values and limits ((end, stop) per run) the chunks run
    with, and the limits on the host ((runs,) each): a placement's, until a ``Restart`` or an
    ``Exploit`` changes them."""

    keys: list
    hyper: list
    limits: list
    host_limits: tuple

    def steps_left(self, steps: np.ndarray, solved: np.ndarray) -> np.ndarray:
        """(runs,) env steps each run has left: to its end, or none once it stopped solved."""
        end, stop = self.host_limits
        return np.where(stop & (solved >= 0), 0, np.maximum(end - steps, 0))

    def restart(self, p: "_Placement", carry: list, r: Restart, total_steps: int) -> tuple["_Places", list]:
        """The places after ``r`` and the slots' states with its runs fresh (``Restart``)."""
        layout, runs = p.layout, np.asarray(r.runs, np.int64)
        halt = np.asarray(r.halt, np.int64)
        for name, rows in (("runs", runs), ("halt", halt)):
            if rows.size and (rows.min() < 0 or rows.max() >= layout.runs or len(set(rows.tolist())) < rows.size):
                raise ValueError(f"Restart.{name}={rows.tolist()}: must be distinct runs in [0, {layout.runs})")
        keys = layout.join(self.keys)
        keys[runs] = np.asarray(r.keys, keys.dtype).reshape(len(runs), *keys.shape[1:])
        hyper = jax.tree.map(np.array, layout.host(self.hyper))
        for name in hyper._fields:
            getattr(hyper, name)[runs] = np.asarray(getattr(r.hyper, name), np.float32)
        end, stop = (x.copy() for x in self.host_limits)
        end[halt] = layout.field(carry, "step")[halt]
        end[runs] = total_steps
        fresh = np.zeros(layout.runs, bool)
        fresh[runs] = True
        placed_keys, placed_fresh, overwrite = layout.place(keys), layout.place(fresh), _placed(_overwrite, layout.sharding)
        carry = [overwrite(c, p.program.init(k), m) if layout.split(fresh)[i].any() else c
                 for i, (c, k, m) in enumerate(zip(carry, placed_keys, placed_fresh))]
        return _Places(placed_keys, layout.place(hyper), layout.place((end, stop)), (end, stop)), carry

    def exploit(self, p: "_Placement", carry: list, e: Exploit) -> tuple["_Places", list]:
        """The places with ``e``'s traced values, and the slots' states after its copies."""
        layout = p.layout
        dst, src = np.asarray(e.dst, np.int64), np.asarray(e.src, np.int64)
        if dst.shape != src.shape or (dst.size and (min(dst.min(), src.min()) < 0 or max(dst.max(), src.max()) >= layout.runs
                                                     or len(set(dst.tolist())) < dst.size)):
            raise ValueError(f"Exploit dst={dst.tolist()}, src={src.tolist()}: must pair distinct runs with runs in [0, {layout.runs})")
        source = np.arange(layout.runs)
        source[dst] = src
        at = np.stack(layout.split(np.arange(layout.runs)))  # (slots, devices * width): the run in each place
        slot_of = {int(r): divmod(i, at.shape[1]) for i, r in reversed(list(enumerate(at.ravel())))}  # its first place
        where = np.asarray([[slot_of[int(r)] for r in row] for row in np.stack(layout.split(source))])  # (slots, places, 2)
        part = (lambda c: (c.agent, c.replay)) if e.replay else (lambda c: c.agent)
        taken = _gather(layout.sharding)([part(c) for c in carry], where[..., 0], where[..., 1])
        carry = [c.replace(agent=t[0], replay=t[1]) if e.replay else c.replace(agent=t) for c, t in zip(carry, taken)]
        hyper = jax.tree.map(lambda x: np.asarray(x, np.float32), e.hyper)
        return self._replace(hyper=layout.place(hyper)), carry


@functools.cache
def _gather(sharding):
    """``(parts, slot, place) -> parts``: each slot's part at every place taken from part
    ``slot[i, j]``'s place ``place[i, j]`` (slot, place: (slots, devices * width) ints), laid
    out on ``sharding`` again: one program across the devices, which moves what crosses them."""
    def gather(parts, slot, place):
        stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *parts)
        return [jax.tree.map(lambda x: x[slot[i], place[i]], stacked) for i in range(len(parts))]

    return jax.jit(gather, out_shardings=sharding)


@functools.partial(jax.jit, donate_argnums=0)
def _overwrite(carry, fresh, mask):
    """carry with the runs where ``mask`` ((devices * width,) bool) holds taken from ``fresh``."""
    return jax.tree.map(lambda a, b: jnp.where(mask.reshape(-1, *(1,) * (a.ndim - 1)), b, a), carry, fresh)


class _Program:
    """The compiled init and chunk functions of one config on one device layout, kept for
    the process's lifetime so repeated runs (benchmarks, sweeps of equal groups) compile once."""

    _cache: dict = {}

    def __init__(self, config: Config, sharding, width: int, key: tuple):
        """key: everything the programs depend on besides the sources (``compile_cache.traced``)."""
        chunks = make_chunks(config)
        self._chunks, self._compiled, self._key = chunks, {}, key
        on_devices = lambda fn: jax.shard_map(fn, mesh=sharding.mesh, in_specs=sharding.spec, out_specs=sharding.spec, check_vma=False)
        self._per_device = lambda fn: on_devices(_over_slot(fn, width))
        # init is vmapped at any width: its draws are elementwise, so each run gets the numbers
        # it gets alone, and XLA:CPU compiles it faster than a lone init whose every output
        # gains the runs axis after
        self._init, self._initial = on_devices(jax.vmap(chunks.init)), {}

    @classmethod
    def get(cls, config: Config, sharding, width: int) -> "_Program":
        # the budget, the chunking and the traced values (arguments of the programs) do not
        # enter the compiled step: a config that differs only there shares its programs
        defaults = {f.name: f.default for f in dataclasses.fields(Config) if f.name in traced_fields()}
        entry = registry.ENVS.get(config.env)  # what the config names but does not hold
        source = (entry.make.__module__, entry.make.__qualname__, entry.num_agents, entry.task) if entry else None
        maker = AGENTS.get(config.algorithm)
        key = (config.replace(total_steps=1, chunk_steps=1, **defaults), tuple(d.id for d in sharding.mesh.devices.flat), width,
               source, maker and (maker.__module__, maker.__qualname__))
        if key not in cls._cache:
            cls._cache[key] = cls(config, sharding, width, key)
        return cls._cache[key]

    def init_shapes(self, keys):
        """The initial state's shapes for one slot's ``keys`` (devices * width, 2), without building it."""
        return jax.eval_shape(self._init, keys)

    def init(self, keys):
        """The initial state of one slot's runs (compiled once per shape and layout of ``keys``)."""
        shape = jax.ShapeDtypeStruct(keys.shape, keys.dtype, sharding=keys.sharding)
        if shape not in self._initial:
            self._initial[shape] = _placed(compile_cache.traced(self._init, (shape,), donate=0, what=("init", self._key)),
                                           keys.sharding)
        return self._initial[shape](keys)

    def chunk(self, length: int, shapes):
        """``(carry, hyper, end, stop) -> (carry, log, greedy score)`` of one slot over
        ``length`` env steps, then the greedy evaluation of the carry it ends with, compiled."""
        key = (length, jax.tree.structure(shapes), tuple(x.shape for x in jax.tree.leaves(shapes)))
        if key not in self._compiled:
            def chunk(carry, hyper, end, stop):
                carry, log = self._chunks.run(carry, hyper, length, end, stop)
                return carry, log, self._chunks.evaluate(carry)

            self._compiled[key] = _placed(compile_cache.traced(self._per_device(chunk), shapes, donate=1,
                                                               what=("chunk", self._key, length)),
                                          jax.tree.leaves(shapes)[0].sharding)
        return self._compiled[key]


def _placed(fn, sharding):
    """``fn`` with the zero-size arrays it returns put back on ``sharding``: XLA hands them
    back replicated (Brax's mjx state holds some), and a program that takes them refuses that."""
    def call(*args):
        return jax.tree.map(lambda x: jax.device_put(x, sharding) if x.size == 0 and x.sharding != sharding else x, fn(*args))

    return call


def _over_slot(fn, width: int):
    """fn over a device's share of one slot, a leading axis of ``width`` runs: vmapped, or
    for one run, called on it alone (the numbers a run gets on its own, on any layout)."""
    if width > 1:
        return jax.vmap(fn)
    return lambda *args: jax.tree.map(lambda y: y[None], fn(*jax.tree.map(lambda x: x[0], args)))


def _chunk_length(config: Config) -> int:
    return min(config.chunk_steps, config.total_steps)
