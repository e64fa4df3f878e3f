"""Host memory over a long training: flat after warm-up (the replay buffer is allocated once).

Trains --runs seeds of the default config (1e6-transition buffers) for --steps env steps in
chunks of --chunk env steps, reading the process's resident memory (VmRSS; on CPU the
device memory is host memory) after every chunk. Reports the growth from the first chunk to
the last, next to what the per-step logs kept on the host account for. Writes
benchmarks/results/memory.json.

    python -m benchmarks.memory [--steps 60000] [--chunk 5000] [--runs 2]
"""
from __future__ import annotations

import argparse
from pathlib import Path

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process

set_up_process()
compile_cache.enable()

import jax  # noqa: E402

from benchmarks.common import count, table, write  # noqa: E402
from jaxddpg import Config  # noqa: E402
from jaxddpg.loop import replay_bytes  # noqa: E402
from jaxddpg.runner import run  # noqa: E402


def rss_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=count, default=60_000)
    parser.add_argument("--chunk", type=count, default=5_000)
    parser.add_argument("--runs", type=count, default=2)
    args = parser.parse_args()

    config = Config(total_steps=args.steps, chunk_steps=args.chunk)
    samples = []
    r = run(config, jax.random.split(jax.random.PRNGKey(0), args.runs), progress=False, stop_when_solved=False,
            on_chunk=lambda chunk: samples.append((chunk.steps_done, rss_mib())))
    log_bytes_per_step = sum(x.nbytes for x in jax.tree.leaves(r.log)) / r.env_steps
    first, last = samples[0][1], samples[-1][1]
    expected_logs = log_bytes_per_step * (samples[-1][0] - samples[0][0]) / 2**20
    result = {"runs": args.runs, "buffer_size": config.buffer_size,
              "replay_mib_all_runs": args.runs * replay_bytes(config) / 2**20,
              "rss_mib_by_env_step": samples, "growth_mib_after_first_chunk": last - first,
              "host_log_growth_mib": expected_logs}
    path = write("memory", result)
    print(table(["env steps", "resident MiB"], [[s, f"{m:,.0f}"] for s, m in samples]))
    print(f"growth after the first chunk: {last - first:.1f} MiB (per-step logs kept on the host: {expected_logs:.1f} MiB); "
          f"replay buffers: {result['replay_mib_all_runs']:,.0f} MiB; wrote {path}")


if __name__ == "__main__":
    main()
