"""Many envs per seed: compile seconds, env steps/s and updates/s for 1 to 4096 envs.

One seed of the default config (64-64 networks, batch norm, batch 512) with ``num_envs``
auto-resetting Tennis envs, warm-up 0, for --steps vector steps as one chunk, through
``jaxddpg.runner`` (the CLIs' path). Compile seconds are the runner's (init and chunk);
throughput is the median of --repeats, compile excluded. ``--updates-per-step`` and
``--update-every`` set how many updates run per vector step. Runs unchanged on a GPU.
Writes benchmarks/results/many_envs.json (many_envs_u<U>_k<K>.json for other update settings).

    python -m benchmarks.many_envs [--envs 1 16 256 1024 4096] [--steps 500] [--update-every 1]
"""
from __future__ import annotations

import argparse
import statistics

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.disable()  # its compile column is the cold compile

import jax  # noqa: E402

from benchmarks.common import count, table, write  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.runner import _Program, run  # noqa: E402

ENVS = (1, 16, 256, 1024, 4096)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=count, nargs="+", default=list(ENVS))
    parser.add_argument("--steps", type=count, default=500, help="vector env steps per timed run")
    parser.add_argument("--repeats", type=count, default=3)
    parser.add_argument("--updates-per-step", type=count, default=1)
    parser.add_argument("--update-every", type=count, default=1)
    args = parser.parse_args()

    rows, results = [], []
    for n in args.envs:
        config = Config(num_envs=n, total_steps=args.steps, chunk_steps=args.steps, learning_starts=0,
                        updates_per_step=args.updates_per_step, update_every=args.update_every)
        key = jax.random.PRNGKey(0)[None]
        _Program._cache.clear()  # each size compiles cold
        first = run(config, key, progress=False, stop_when_solved=False)
        times = [first.wall_seconds - first.compile_seconds]
        for _ in range(args.repeats - 1):
            r = run(config, key, progress=False, stop_when_solved=False)
            times.append(r.wall_seconds - r.compile_seconds)
        seconds = statistics.median(times)
        updates = int(first.log.updated.sum()) * args.updates_per_step
        result = {"num_envs": n, "vector_steps": args.steps, "compile_seconds": round(first.compile_seconds, 2),
                  "seconds": times, "env_steps_per_s": n * args.steps / seconds, "updates_per_s": updates / seconds}
        results.append(result)
        rows.append([n, f"{first.compile_seconds:.1f}", f"{result['env_steps_per_s']:,.0f}", f"{result['updates_per_s']:,.0f}"])
        print(rows[-1], flush=True)
    default = args.updates_per_step == 1 and args.update_every == 1
    path = write("many_envs" if default else f"many_envs_u{args.updates_per_step}_k{args.update_every}", {"config": {"batch_size": Config.batch_size, "hidden": list(Config.hidden), "norm": Config.norm,
                                          "updates_per_step": args.updates_per_step, "update_every": args.update_every,
                                          "device": str(jax.devices()[0].device_kind)},
                               "repeats": args.repeats, "settings": results})
    print(table(["envs per seed", "compile s", "env steps/s", "updates/s"], rows))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
