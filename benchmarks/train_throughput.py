"""Training env steps/s with one batch-512 update per env step: 1 seed and N seeds together,
achieved GFLOP/s, prioritised against uniform replay, and a conventional JAX DDPG timed beside it.

Each setting trains N seeds of the default config (warm-up 0, so every step updates) for
--steps env steps, compile excluded, the median of --repeats. One seed is timed as
``python -m jaxddpg.train`` runs it: in a fresh process kept to one core with one XLA device
(``jaxddpg.devices.keep_to_one_core``), and, in the same process, ``benchmarks.conventional``
(a CleanRL-style loop: jitted update called from Python, numpy replay, no batch norm), and
the ratio to it both of one seed without batch norm (the same work on the same core) and of
the default with batch norm (what ``train`` runs).
N seeds run as one sharded program, the layout ``jaxddpg.sweep`` uses: one XLA device per
core, the seeds split across them (1 seed there too, for comparison). GFLOP/s: the FLOPs of
one update from XLA's cost analysis of the compiled update, times the updates per second;
beside it, the core's own limit, timed in the one-seed process: XLA's GFLOP/s on a chain of
the update's commonest product (the hidden x hidden kernel by a hidden x batch activation)
and on a 1024 x 1024 product.
Prioritised replay's cost: one seed and --seeds' largest count, each with
``replay="prioritized"`` and the default 1e6-transition buffer (the sum tree's depth is the
real one's), against uniform replay with the same buffer, timed in the same run.
Writes benchmarks/results/train_throughput.json.

    python -m benchmarks.train_throughput [--steps 1000] [--repeats 3] [--seeds 1 2 4 8 16 32]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process(one_core="--lone" in sys.argv)  # the one-seed part runs in its own process, as train does
compile_cache.enable()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from benchmarks import conventional  # noqa: E402
from benchmarks.common import count, median_time, table, write  # noqa: E402
from jaxddpg import Config, replay  # noqa: E402
from jaxddpg.loop import build  # noqa: E402
from jaxddpg.runner import run  # noqa: E402

SEEDS = (1, 2, 4, 8, 16, 32)


def update_flops(c: Config) -> float:
    """FLOPs of one update of ``c``'s agent, from XLA's cost analysis of it compiled alone."""
    parts = build(c)
    key = jax.random.PRNGKey(0)
    state = jax.eval_shape(parts.agent.init, key)
    buf = jax.eval_shape(lambda: replay.init(c.buffer_size // parts.spec.num_agents, parts.spec.num_agents,
                                             parts.spec.obs_size, parts.spec.action_size, parts.agent.unit))
    batch = jax.eval_shape(lambda b, k: replay.sample(b, k, c.batch_size), buf, key)
    compiled = jax.jit(lambda s, b, k, h: parts.agent.update(s, b, None, k, h)).lower(state, batch, key, c.hyper()).compile()
    analysis = compiled.cost_analysis()
    return float((analysis[0] if isinstance(analysis, list) else analysis)["flops"])


def seeds_per_second(config: Config, n: int, repeats: int) -> tuple[float, list[float]]:
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    times = []
    for _ in range(repeats):
        r = run(config, keys, progress=False, stop_when_solved=False)
        times.append(r.wall_seconds - r.compile_seconds)
    return n * config.total_steps / statistics.median(times), times


def product_gflops(rows: int, inner: int, cols: int, repeats: int, chain: int) -> float:
    """GFLOP/s of this process's XLA device on ``chain`` products (rows, inner) @ (inner, cols)
    in a row (``rows == inner``: each multiplies the last result by an orthogonal matrix, so
    the values neither vanish nor grow), the median of ``repeats``."""
    q = jnp.linalg.qr(jax.random.normal(jax.random.PRNGKey(1), (inner, inner)))[0]
    x = jax.random.normal(jax.random.PRNGKey(2), (inner, cols))
    f = jax.jit(lambda x: jax.lax.fori_loop(0, chain, lambda _, y: q @ y, x))
    f(x).block_until_ready()
    seconds, _ = median_time(lambda: f(x).block_until_ready(), repeats)
    return 2 * rows * inner * cols * chain / seconds / 1e9


def lone(config: Config, args) -> dict:
    """One seed as ``jaxddpg.train`` runs it (this process kept to one core), with and without
    batch norm, the conventional loop, and the core's GFLOP/s on plain products."""
    ours, times = seeds_per_second(config, 1, args.repeats)
    plain = config.replace(norm="none")
    no_norm, _ = seeds_per_second(plain, 1, args.repeats)
    base = statistics.median(conventional.steps_per_second(plain, args.baseline_steps) for _ in range(args.repeats))
    width = max(config.hidden)
    return {"devices": jax.device_count(), "steps_per_s": ours, "seconds": times, "no_norm_steps_per_s": no_norm,
            "conventional_steps_per_s": base, "ratio": no_norm / base, "ratio_with_batch_norm": ours / base,
            "product_gflop_per_s": {f"{width}x{width} @ {width}x{config.batch_size}": product_gflops(width, width, config.batch_size,
                                                                                                      args.repeats, 2000),
                                    "1024x1024 @ 1024x1024": product_gflops(1024, 1024, 1024, args.repeats, 20)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=count, default=1000)
    parser.add_argument("--repeats", type=count, default=3)
    parser.add_argument("--seeds", type=count, nargs="+", default=list(SEEDS))
    parser.add_argument("--baseline-steps", type=count, default=2000)
    parser.add_argument("--lone", action="store_true", help=argparse.SUPPRESS)  # internal: the one-seed process
    args = parser.parse_args()

    config = Config(total_steps=args.steps, chunk_steps=args.steps, learning_starts=0, buffer_size=100_000, eval_episodes=0)
    if args.lone:
        print(json.dumps(lone(config, args)))
        return
    flops = update_flops(config)
    cmd = [sys.executable, "-m", "benchmarks.train_throughput", "--lone", "--steps", str(args.steps), "--repeats", str(args.repeats),
           "--baseline-steps", str(args.baseline_steps)]
    one = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1])
    one["gflop_per_s"] = one["steps_per_s"] * config.updates_per_step * flops / 1e9
    one["share_of_product_gflop_per_s"] = {k: one["gflop_per_s"] / v for k, v in one["product_gflop_per_s"].items()}
    print(f"one seed, train's layout ({one['devices']} device, one core): {one['steps_per_s']:,.0f} env steps/s", flush=True)
    rows, results = [], []
    for n in args.seeds:
        total, times = seeds_per_second(config, n, args.repeats)
        gflops = total * config.updates_per_step * flops / 1e9
        results.append({"seeds": n, "steps_per_seed": args.steps, "seconds": times, "aggregate_steps_per_s": total,
                        "per_seed_steps_per_s": total / n, "gflop_per_s": gflops})
        rows.append([n, total, total / n, f"{gflops:.1f}"])
        print(rows[-1], flush=True)
    per_rows, per = [], []
    for n in sorted({1, max(args.seeds)}):
        full = config.replace(buffer_size=Config.buffer_size)
        uniform, _ = seeds_per_second(full, n, args.repeats)
        prioritized, _ = seeds_per_second(full.replace(replay="prioritized"), n, args.repeats)
        per.append({"seeds": n, "uniform_steps_per_s": uniform, "prioritized_steps_per_s": prioritized,
                    "ratio": prioritized / uniform})
        per_rows.append([n, f"{uniform:,.0f}", f"{prioritized:,.0f}", f"{prioritized / uniform:.2f}"])
        print(per_rows[-1], flush=True)
    path = write("train_throughput", {"config": {"batch_size": config.batch_size, "hidden": list(config.hidden),
                                                 "norm": config.norm, "updates_per_step": config.updates_per_step,
                                                 "devices": jax.device_count()},
                                      "update_mflop": flops / 1e6, "repeats": args.repeats, "lone": one, "settings": results,
                                      "prioritized": per})
    print(f"one seed as jaxddpg.train runs it (one core): {one['steps_per_s']:,.0f} env steps/s, {one['gflop_per_s']:.1f} GFLOP/s; "
          "the same core on plain products: " + ", ".join(f"{k} {v:.1f}" for k, v in one["product_gflop_per_s"].items()))
    print(table(["seeds (sweep layout)", "env steps/s, all seeds", "env steps/s per seed", "GFLOP/s, all seeds"], rows))
    print(table(["seeds", "uniform env steps/s", "prioritized env steps/s", "ratio"], per_rows))
    print(f"one update: {flops / 1e6:.1f} MFLOP (XLA cost analysis)")
    print(f"one seed, one core, against the conventional loop ({one['conventional_steps_per_s']:,.0f} env steps/s, no batch "
          f"norm): jaxddpg without batch norm {one['no_norm_steps_per_s']:,.0f}, {one['ratio']:.2f}x; with batch norm "
          f"(the default) {one['steps_per_s']:,.0f}, {one['ratio_with_batch_norm']:.2f}x")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
