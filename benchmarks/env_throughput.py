"""Env steps/s of the JAX Tennis env (one env step = both agents, 5 physics sub-steps).

Compares ``jit(vmap)`` + ``lax.scan`` over 1 ... 16384 parallel envs, raw and with the
auto-reset wrapper, against the conventional loop: one env, a jitted step called from Python.
Actions are uniform random, drawn inside the scan. Writes benchmarks/results/env_throughput.json.

    python benchmarks/env_throughput.py [--repeats 5]
"""
from __future__ import annotations

import argparse

from jaxddpg.devices import use_cpu_lowerings

use_cpu_lowerings()  # as the command lines run

import jax  # noqa: E402
import jax.numpy as jnp
import numpy as np

from benchmarks.common import count, median_time, table, write
from envs import Tennis, make_vec_env
from envs.tennis import VmapWrapper

BATCHES = (1, 64, 1024, 4096, 16384)


def scanned(env, num_envs: int, length: int):
    def rollout(key):
        k_reset, k_act = jax.random.split(key)

        def body(state, k):
            action = jax.random.uniform(k, (num_envs, 2, 2), minval=-1.0, maxval=1.0)
            state = env.step(state, action)
            return state, state.done.sum()

        return jax.lax.scan(body, env.reset(k_reset), jax.random.split(k_act, length))[1].sum()

    return jax.jit(rollout)


def python_loop_rate(steps: int, repeats: int) -> float:
    env = Tennis()
    step, reset = jax.jit(env.step), jax.jit(env.reset)
    actions = jnp.asarray(np.random.default_rng(0).uniform(-1, 1, (steps, 2, 2)), jnp.float32)
    actions = list(actions)

    def run():
        state = reset(jax.random.PRNGKey(0))
        for a in actions:
            state = step(state, a)
            if state.done:  # the conventional loop reads done every step, as a Gym loop does
                state = reset(jax.random.PRNGKey(int(state.info["steps"])))
        jax.block_until_ready(state)

    run()
    seconds, _ = median_time(run, repeats)
    return steps / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=count, default=5)
    parser.add_argument("--env-steps", type=count, default=2_000_000, help="env steps per timed call and batch size")
    args = parser.parse_args()

    rows, results = [], []
    loop = python_loop_rate(2000, args.repeats)
    for n in BATCHES:
        length = max(50, min(5000, args.env_steps // n))
        row = {"num_envs": n, "scan_length": length}
        for label, env in (("raw", VmapWrapper(Tennis(), batch_size=n)), ("auto_reset", make_vec_env(n))):
            fn = scanned(env, n, length)
            jax.block_until_ready(fn(jax.random.PRNGKey(0)))  # compile
            seconds, times = median_time(lambda: jax.block_until_ready(fn(jax.random.PRNGKey(1))), args.repeats)
            row[f"{label}_steps_per_s"] = n * length / seconds
            row[f"{label}_seconds"] = times
        results.append(row)
        rows.append([n, row["raw_steps_per_s"], row["auto_reset_steps_per_s"], f"{row['auto_reset_steps_per_s'] / loop:,.0f}x"])
    best = max(r["auto_reset_steps_per_s"] for r in results)
    path = write("env_throughput", {
        "repeats": args.repeats,
        "python_loop_steps_per_s": loop,
        "batches": results,
        "best_auto_reset_steps_per_s": best,
        "best_raw_steps_per_s": max(r["raw_steps_per_s"] for r in results),
        "speedup_vs_python_loop": best / loop,
    })
    print(f"one env, jitted step from a Python loop: {loop:,.0f} env steps/s")
    print(table(["envs", "raw steps/s", "auto-reset steps/s", "auto-reset vs loop"], rows))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
