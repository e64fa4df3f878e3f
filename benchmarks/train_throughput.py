"""Training env steps/s with one batch-512 update per env step: 1 seed and N seeds together,
achieved GFLOP/s, prioritised against uniform replay, and a conventional JAX DDPG timed beside it.

Each setting trains N seeds of the default config (warm-up 0, so every step updates) for
--steps env steps as one sharded program, the layout ``jaxddpg.runner`` uses: one XLA device
per core, the seeds split across them. The median of --repeats is reported, compile excluded.
GFLOP/s: the FLOPs of one update from XLA's cost analysis of the compiled update, times the
updates per second. In the same run, ``benchmarks.conventional`` (a CleanRL-style loop:
jitted update called from Python, numpy replay, no batch norm) trains one seed, and jaxddpg
trains one seed without batch norm too, so the ratio compares the same work. Prioritised
replay's cost: one seed and --seeds' largest count, each with ``replay="prioritized"`` and the
default 1e6-transition buffer (the sum tree's depth is the real one's), against uniform replay
with the same buffer, timed in the same run.
Writes benchmarks/results/train_throughput.json.

    python -m benchmarks.train_throughput [--steps 1000] [--repeats 3] [--seeds 1 2 4 8 16 32]
"""
from __future__ import annotations

import argparse
import statistics

from jaxddpg import compile_cache
from jaxddpg.devices import use_cpu_cores

use_cpu_cores()
compile_cache.enable()

import jax  # noqa: E402

from benchmarks import conventional  # noqa: E402
from benchmarks.common import count, table, write  # noqa: E402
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=count, default=1000)
    parser.add_argument("--repeats", type=count, default=3)
    parser.add_argument("--seeds", type=count, nargs="+", default=list(SEEDS))
    parser.add_argument("--baseline-steps", type=count, default=2000)
    args = parser.parse_args()

    config = Config(total_steps=args.steps, chunk_steps=args.steps, learning_starts=0, buffer_size=100_000, eval_episodes=0)
    flops = update_flops(config)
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
    plain = config.replace(norm="none")
    ours, _ = seeds_per_second(plain, 1, args.repeats)
    base = statistics.median(conventional.steps_per_second(plain, args.baseline_steps) for _ in range(args.repeats))
    baseline = {"conventional_steps_per_s": base, "jaxddpg_no_norm_steps_per_s": ours, "ratio": ours / base,
                "jaxddpg_default_steps_per_s": results[0]["per_seed_steps_per_s"] if args.seeds[0] == 1 else None}
    path = write("train_throughput", {"config": {"batch_size": config.batch_size, "hidden": list(config.hidden),
                                                 "norm": config.norm, "updates_per_step": config.updates_per_step,
                                                 "devices": jax.device_count()},
                                      "update_mflop": flops / 1e6, "repeats": args.repeats, "settings": results,
                                      "baseline": baseline, "prioritized": per})
    print(table(["seeds", "env steps/s, all seeds", "env steps/s per seed", "GFLOP/s, all seeds"], rows))
    print(table(["seeds", "uniform env steps/s", "prioritized env steps/s", "ratio"], per_rows))
    print(f"one update: {flops / 1e6:.1f} MFLOP (XLA cost analysis)")
    print(f"one seed without batch norm: jaxddpg {ours:,.0f} env steps/s, conventional loop {base:,.0f}: {ours / base:.2f}x")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
