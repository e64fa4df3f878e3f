"""Brax's MuJoCo envs under the two Cholesky lowerings on CPU: jaxlib's LAPACK call and
XLA's ops (``jaxddpg.cholesky``, what the command lines use).

Each cell runs in a fresh process (a lowering is process-wide) on the command lines' device
layout (one XLA device per core) with the threefry lowering: --batches auto-resetting envs
per device under ``pmap``, random actions drawn inside a 100-step ``lax.scan``; the first
call's seconds (trace, compile, run), then the median env steps/s over --repeats calls;
written to benchmarks/results/cholesky_lowering.json. With --train CELL, instead, a training
program under each lowering: a suite cell's config (``benchmarks.suite.CELLS``) on
--train-seeds seeds for one chunk, compiled afresh (no compile cache), its compile and wall
seconds as the runner counts them; written to cholesky_lowering-train.json. A process that
uses no CPU for --idle seconds before it finishes is recorded as hung (LAPACK's call waits
on a thread pool it has filled: ``jaxddpg.cholesky``). Prints a table.

    python -m benchmarks.cholesky_lowering [--batches 16 1024] [--repeats 3] [--idle 30]
                                           [--train halfcheetah-sac-brax] [--train-seeds 8]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from benchmarks.common import count, machine, table, write

ENVS = ("brax/reacher", "brax/inverted_double_pendulum", "brax/halfcheetah")
LOWERINGS = ("lapack", "xla")
STEPS = 100

SET_UP = """
import json, sys, time
from jaxddpg import cholesky
from jaxddpg.devices import unroll_threefry_on_cpu, use_cpu_cores
use_cpu_cores(); unroll_threefry_on_cpu()
if sys.argv[1] == "xla":
    cholesky.inline_on_cpu()
import jax
"""
"""A cell's first lines: the command lines' layout and threefry, and the lowering sys.argv[1]."""

CELL = SET_UP + """
from envs import make_vec_env, registry
from benchmarks.common import median_time
n = int(sys.argv[3])
env = make_vec_env(n, registry.make(sys.argv[2]))
devices, repeats, steps = jax.local_device_count(), int(sys.argv[4]), int(sys.argv[5])

def rollout(key):
    def body(state, k):
        action = jax.random.uniform(k, (n, env.num_agents, env.action_size), minval=-1.0, maxval=1.0)
        return env.step(state, action), None
    k_reset, k_act = jax.random.split(key)
    return jax.lax.scan(body, env.reset(k_reset), jax.random.split(k_act, steps))[0].obs.sum()

f = jax.pmap(rollout)
keys = jax.random.split(jax.random.PRNGKey(0), devices)
start = time.perf_counter()
f(keys).block_until_ready()
first = time.perf_counter() - start
median, _ = median_time(lambda: f(keys).block_until_ready(), repeats)
print(json.dumps({"first_call_s": round(first, 2), "env_steps_per_s": round(devices * n * steps / median),
                  "devices": devices}))
"""


TRAIN = SET_UP + """
from jaxddpg.artifacts import config_from_dict
from jaxddpg.runner import run
c = config_from_dict(json.loads(sys.argv[2]))
r = run(c, jax.random.split(jax.random.PRNGKey(0), int(sys.argv[3])), progress=False, stop_when_solved=False)
print(json.dumps({"compile_s": round(r.compile_seconds, 1), "wall_s": round(r.wall_seconds, 1), "devices": jax.device_count()}))
"""


def _cpu_seconds(pid: int) -> float:
    """User and system CPU seconds of a process so far (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(code: str, args: list[str], idle: float) -> dict:
    """``code`` run with ``args`` in a fresh process: the JSON of its last line, or ``hung``
    once it has used no CPU for ``idle`` seconds (LAPACK's wait) before finishing."""
    child = subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    used, since = 0.0, time.monotonic()
    while child.poll() is None:
        time.sleep(1.0)
        try:
            now = _cpu_seconds(child.pid)
        except (OSError, IndexError):  # it ended meanwhile
            continue
        if now > used + 0.05:
            used, since = now, time.monotonic()
        elif time.monotonic() - since > idle:
            child.kill()
            child.communicate()
            return {"hung": True, "cpu_seconds_before": round(used, 1)}
    out, err = child.communicate()
    if child.returncode != 0:
        error = [line for line in err.splitlines() if "Error" in line] or err.splitlines() or ["no output"]
        raise RuntimeError(f"{' '.join(args)[:120]}: {error[-1]}")
    return {"hung": False, **json.loads(out.strip().splitlines()[-1])}


def _train_cells(names: list[str], seeds: int, idle: int) -> list[dict]:
    """Each named suite cell's first chunk, under each lowering, afresh (this process, which
    compiles nothing, takes the suite's process set-up on import)."""
    from benchmarks.suite import CELLS, EVAL_EPISODES, EVALUATIONS
    from jaxddpg.artifacts import config_dict

    unknown = [name for name in names if name not in CELLS]
    if unknown:
        raise SystemExit(f"--train: no suite cell {unknown[0]!r}; the cells: {', '.join(CELLS)}")
    cells = []
    for name in names:
        chunk = CELLS[name].config.total_steps // EVALUATIONS
        c = CELLS[name].config.replace(total_steps=chunk, chunk_steps=chunk, eval_episodes=EVAL_EPISODES)
        cells += [{"cell": name, "seeds": seeds, "lowering": lo,
                   **measure(TRAIN, [lo, json.dumps(config_dict(c)), str(seeds)], idle)} for lo in LOWERINGS]
    return cells


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=count, nargs="+", default=[16, 1024], help="envs per device")
    p.add_argument("--repeats", type=count, default=3, help="timed calls per cell, after the first")
    p.add_argument("--idle", type=count, default=30, help="seconds without CPU time before a cell counts as hung")
    p.add_argument("--train", nargs="+", default=[], metavar="CELL",
                   help="suite cells whose training program to compile instead (writes cholesky_lowering-train.json)")
    p.add_argument("--train-seeds", type=count, default=8, help="seeds of a --train program")
    args = p.parse_args(argv)
    here = {k: v for k, v in machine().items() if k not in ("devices", "cholesky")}  # each cell records its own
    if args.train:
        cells = _train_cells(args.train, args.train_seeds, args.idle)
        rows = [[c["cell"], c["seeds"], c["lowering"], *(["hung"] * 2 if c["hung"] else [c["compile_s"], c["wall_s"]])]
                for c in cells]
        print(table(["suite cell", "seeds", "Cholesky", "compile s", "wall s (one chunk)"], rows))
        out = {"machine": here, "idle_s": args.idle, "cells": cells}
        write("cholesky_lowering-train", out)
        return out
    cells = [{"env": e, "envs_per_device": b, "lowering": lo,
              **measure(CELL, [lo, e, str(b), str(args.repeats), str(STEPS)], args.idle)}
             for e in ENVS for b in args.batches for lo in LOWERINGS]
    rows = [[c["env"], c["envs_per_device"], c["lowering"], "hung" if c["hung"] else c["first_call_s"],
             "hung" if c["hung"] else float(c["env_steps_per_s"])] for c in cells]
    print(table(["env", "envs per device", "Cholesky", "first call s", "env steps/s"], rows))
    out = {"machine": here, "steps": STEPS, "repeats": args.repeats, "idle_s": args.idle, "cells": cells}
    write("cholesky_lowering", out)
    return out


if __name__ == "__main__":
    main()
