"""Episodes and wall-clock to solve Tennis over many seeds: median, IQR, solve rate, plot.

Trains --seeds independent runs of the default config (or --algorithm's), --group at a time
(default: one per XLA device, i.e. per core, so each run has a core to itself, as a lone
``python -m jaxddpg.train`` would), each until solved or --total-steps. A run's time to
solve is its group's compile time plus the training time up to the env step at which it
solved. Unsolved runs count as +inf in the median and quartiles. Writes
benchmarks/results/time_to_solve.json and time_to_solve.png.

    python -m benchmarks.time_to_solve [--seeds 8] [--total-steps 100000] [--algorithm ddpg]
    python -m benchmarks.time_to_solve --wall --seeds 16 [--first-seed 16] [--presets default fast]

``--wall`` instead times ``python -m jaxddpg.train`` processes, from each process's start
(interpreter, imports and compile included) to its solve, with a cold and a warm compile
cache (``wall_clock``); it writes benchmarks/results/time_to_solve_wall.json. By default one
process runs at a time, with the machine to itself, as a user runs ``train``; ``--at-once N``
runs N together, each pinned to its own core (faster to measure, but each then compiles on
one core).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from jaxddpg import compile_cache
from jaxddpg.devices import set_up_process, usable_cores

set_up_process()
compile_cache.enable()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import count, RESULTS, seed_number, table, write  # noqa: E402
from jaxddpg.loop import task_of  # noqa: E402
from jaxddpg import AGENTS, Config  # noqa: E402
from jaxddpg.artifacts import config_dict  # noqa: E402
from jaxddpg.episodes import moving_average  # noqa: E402
from jaxddpg.report import plot_run_averages  # noqa: E402
from jaxddpg.stats import censored_quantiles  # noqa: E402
from jaxddpg.runner import run  # noqa: E402


def measure(config: Config, seeds: int, group: int, max_episodes: int, first_seed: int = 0
            ) -> tuple[list[dict], list[np.ndarray], dict]:
    """Per-run records (seeds first_seed .. first_seed + seeds - 1), their moving averages, and the summary."""
    task = task_of(config)
    records, curves = [], []
    for start in range(first_seed, first_seed + seeds, group):
        ids = list(range(start, min(start + group, first_seed + seeds)))
        result = run(config, np.stack([jax.random.PRNGKey(s) for s in ids]), progress=True)
        for i, seed in enumerate(ids):
            s, scores, _ = result.summary_of(i, task)
            if s["solved_episode"] is not None and s["solved_episode"] > max_episodes:
                s["solved_episode"] = s["seconds_to_solve"] = None
            records.append({"seed": seed, **s, "group_env_steps": result.env_steps})
            curves.append(moving_average(scores))
    eps = censored_quantiles([r["solved_episode"] for r in records])
    secs = censored_quantiles([r["seconds_to_solve"] for r in records])
    summary = {
        "algorithm": config.algorithm, "seeds": seeds, "solved": sum(r["solved_episode"] is not None for r in records),
        "median_episodes": eps["median"], "iqr_episodes": [eps["q25"], eps["q75"]],
        "median_seconds_to_solve": secs["median"], "iqr_seconds_to_solve": [secs["q25"], secs["q75"]],
        "env_steps_per_second": float(np.median([r["env_steps_per_second"] for r in records])),
        "max_avg100": [r["max_avg100"] for r in records],
    }
    return records, curves, summary


def _train(seed: int, preset: str | None, cache: Path, out: Path, core: int | None, total_steps: int) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "jaxddpg.train", "--seed", str(seed), "--total-steps", str(total_steps), "--no-progress",
           "--out", str(out)] + (["--preset", preset] if preset else [])
    if core is not None and shutil.which("taskset"):
        cmd = ["taskset", "-c", str(core)] + cmd
    env = os.environ | {"JAXDDPG_CACHE_DIR": str(cache)}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def wall_clock(preset: str | None, seeds: range, warm: bool, total_steps: int, workdir: Path, at_once: int = 1) -> list[dict]:
    """``python -m jaxddpg.train`` per seed as a fresh process, ``at_once`` at a time (more than
    one: each pinned to its own core with taskset where it exists): seconds from the process's
    start to its solve (``process_seconds_to_solve``). Cold: each process gets an empty
    compile cache; warm: they share one that an untimed run of the same config filled first."""
    cores = min(at_once, usable_cores())
    shared = workdir / f"cache-{preset or 'default'}"
    if warm:
        _train(10_000, preset, shared, workdir / f"fill-{preset or 'default'}", 0 if cores > 1 else None, total_steps).wait()
    records, pending = [], list(seeds)
    running: dict[int, tuple] = {}
    while pending or running:
        for core in range(cores):
            if core not in running and pending:
                seed = pending.pop(0)
                out = workdir / f"{preset or 'default'}-{'warm' if warm else 'cold'}-{seed}"
                cache = shared if warm else workdir / f"cache-cold-{preset or 'default'}-{seed}"
                running[core] = (seed, out, _train(seed, preset, cache, out, core if cores > 1 else None, total_steps))
        for core, (seed, out, proc) in list(running.items()):
            if proc.poll() is not None:
                del running[core]
                if proc.returncode != 0:
                    raise RuntimeError(f"jaxddpg.train --seed {seed} failed: {proc.stderr.read()[-2000:]}")
                r = json.loads((out / "results.json").read_text())
                records.append({k: r.get(k) for k in ("seed", "solved_episode", "episodes", "env_steps", "compile_seconds",
                                                      "seconds_to_solve", "process_seconds_to_solve", "final_greedy_score")})
                print(f"  {preset or 'default'} {'warm' if warm else 'cold'} seed {seed}: {records[-1]}", flush=True)
        time.sleep(0.05)
    return sorted(records, key=lambda r: r["seed"])


def wall_main(args) -> None:
    results, rows = {}, []
    with tempfile.TemporaryDirectory(prefix="jaxddpg-time-to-solve-") as tmp:
        for preset in args.presets:
            name = None if preset == "default" else preset
            steps = args.total_steps if name is None else min(args.total_steps, 40_000)
            for warm in (False, True):
                records = wall_clock(name, range(args.first_seed, args.first_seed + args.seeds), warm, steps, Path(tmp), args.at_once)
                secs = censored_quantiles([r["process_seconds_to_solve"] for r in records])
                compile_s = float(np.median([r["compile_seconds"] for r in records]))
                label = f"{preset}, {'warm' if warm else 'cold'} cache"
                results[label] = {"runs": records, "median": secs["median"], "iqr": [secs["q25"], secs["q75"]],
                                  "median_compile_seconds": compile_s}
                fmt = lambda v: "-" if v is None else f"{v:.1f}"
                rows.append([label, f"{sum(r['solved_episode'] is not None for r in records)}/{len(records)}",
                             fmt(secs["median"]), f"{fmt(secs['q25'])}-{fmt(secs['q75'])}", f"{compile_s:.1f}"])
                print(rows[-1], flush=True)
    write("time_to_solve_wall", {"seeds": args.seeds, "first_seed": args.first_seed, "total_steps": args.total_steps,
                                 "processes_at_once": args.at_once, "settings": results})
    print(table(["setting", "solved", "median s from process start to solve", "IQR", "median compile s"], rows))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=count, default=8)
    parser.add_argument("--first-seed", type=seed_number, default=0, help="seeds first-seed .. first-seed + seeds - 1 (for "
                        "seeds a preset was not chosen on)")
    parser.add_argument("--group", type=count, default=None, help="runs trained together (default: the device count)")
    parser.add_argument("--total-steps", type=count, default=100_000)
    parser.add_argument("--max-episodes", type=count, default=2000, help="a solve later than this counts as a failure")
    parser.add_argument("--algorithm", choices=list(AGENTS), default="ddpg")
    parser.add_argument("--wall", action="store_true", help="time python -m jaxddpg.train processes from their start, "
                        "cold and warm compile cache, for --presets (writes time_to_solve_wall.json)")
    parser.add_argument("--presets", nargs="+", choices=["default", "fast"], default=["default", "fast"])
    parser.add_argument("--at-once", type=count, default=1, help="with --wall: train processes run together, each "
                        "pinned to its own core (default 1: each has the machine to itself)")
    args = parser.parse_args()
    if args.wall:
        return wall_main(args)
    config = Config(algorithm=args.algorithm, total_steps=args.total_steps)
    records, curves, summary = measure(config, args.seeds, args.group or jax.device_count(), args.max_episodes, args.first_seed)
    name = "time_to_solve" if args.algorithm == "ddpg" else f"time_to_solve_{args.algorithm}"
    write(name, {"config": config_dict(config), "max_episodes": args.max_episodes, "summary": summary, "runs": records})
    plot_run_averages(RESULTS / f"{name}.png", curves, [f"seed {r['seed']}: {r['solved_episode'] or 'unsolved'}" for r in records],
                      f"jaxddpg {args.algorithm}, default config: episodes to solve, per seed")
    fmt = lambda v: "-" if v is None else f"{v:.0f}"
    print(table(["seed", "solved at episode", "seconds to solve", "episodes run"],
                [[r["seed"], fmt(r["solved_episode"]), fmt(r["seconds_to_solve"]), r["episodes"]] for r in records]))
    print(summary)


if __name__ == "__main__":
    main()
