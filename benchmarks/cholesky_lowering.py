"""Brax's MuJoCo envs under the two Cholesky lowerings on CPU: jaxlib's LAPACK call and
XLA's ops (``jaxddpg.cholesky``, what the command lines use).

Each cell runs in a fresh process (a lowering is process-wide) on the command lines' device
layout (one XLA device per core) with the threefry lowering: ``--envs`` auto-resetting envs
per device under ``pmap``, random actions drawn inside a 100-step ``lax.scan``; the first
call's seconds (trace, compile, run), then the median env steps/s over --repeats calls. A
process that uses no CPU for --idle seconds before it finishes is recorded as hung (LAPACK's
call waits on a thread pool it has filled: ``jaxddpg.cholesky``). Writes
benchmarks/results/cholesky_lowering.json and prints a table.

    python -m benchmarks.cholesky_lowering [--batches 16 1024] [--repeats 3] [--idle 30]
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

CELL = """
import json, sys, time
import jax, jax.numpy as jnp
from jaxddpg import cholesky
from jaxddpg.devices import unroll_threefry_on_cpu, use_cpu_cores
use_cpu_cores(); unroll_threefry_on_cpu()
if sys.argv[2] == "xla":
    cholesky.inline_on_cpu()
from envs import make_vec_env, registry
from benchmarks.common import median_time
n = int(sys.argv[3])
env = make_vec_env(n, registry.make(sys.argv[1]))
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


def _cpu_seconds(pid: int) -> float:
    """User and system CPU seconds of a process so far (Linux ``/proc``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(env: str, lowering: str, batch: int, repeats: int, idle: float) -> dict:
    """One cell in a fresh process: its first call and throughput, or ``hung`` once it has
    used no CPU for ``idle`` seconds (LAPACK's wait) before finishing."""
    child = subprocess.Popen([sys.executable, "-c", CELL, env, lowering, str(batch), str(repeats), str(STEPS)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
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
        raise RuntimeError(f"{env} {lowering} x{batch}: {error[-1]}")
    return {"hung": False, **json.loads(out.strip().splitlines()[-1])}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", type=count, nargs="+", default=[16, 1024], help="envs per device")
    p.add_argument("--repeats", type=count, default=3, help="timed calls per cell, after the first")
    p.add_argument("--idle", type=count, default=30, help="seconds without CPU time before a cell counts as hung")
    args = p.parse_args(argv)
    cells = [{"env": e, "envs_per_device": b, "lowering": lo, **measure(e, lo, b, args.repeats, args.idle)}
             for e in ENVS for b in args.batches for lo in LOWERINGS]
    rows = [[c["env"], c["envs_per_device"], c["lowering"], "hung" if c["hung"] else c["first_call_s"],
             "hung" if c["hung"] else float(c["env_steps_per_s"])] for c in cells]
    print(table(["env", "envs per device", "Cholesky", "first call s", "env steps/s"], rows))
    here = {k: v for k, v in machine().items() if k not in ("devices", "cholesky")}  # each cell records its own
    out = {"machine": here, "steps": STEPS, "repeats": args.repeats, "idle_s": args.idle, "cells": cells}
    write("cholesky_lowering", out)
    return out


if __name__ == "__main__":
    main()
