"""``python -m jaxddpg.train``: one training, with progress, stopping once solved.

Every Config field is a flag (``--algorithm maddpg``, ``--lr-actor 1e-3``, ``--hidden 128
128``...). Writes results.json, scores.csv, scores.png and the networks into ``--out``. The full training state
is checkpointed to ``--out``/checkpoint.npz every ``--checkpoint-every`` chunks, at most
once a minute (``--checkpoint-seconds``), and on Ctrl-C; ``--resume DIR`` continues a
stopped run bit for bit.
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from dataclasses import dataclass
from typing import Literal
from pathlib import Path

import jax
import tyro

from jaxddpg import artifacts, compile_cache, report, tracking
from jaxddpg import checkpoint as ckpt
from jaxddpg.config import PRESETS, Config, check_count, check_read, check_seconds, fields_in
from jaxddpg.devices import set_up_process
from jaxddpg.episodes import episode_returns
from jaxddpg.loop import build, replay_bytes, task_of
from jaxddpg.runner import run

RUN = "run.json"
CHECKPOINT = "checkpoint.npz"


@dataclass(frozen=True)
class Args:
    """Train an algorithm (default: shared DDPG) on a multi-agent env (default: Tennis)."""

    config: Config = Config()
    preset: Literal["fast", "ddpg-0.1"] | None = None
    """Start from a named config (jaxddpg.config.PRESETS; fast: many envs per seed, the
    shortest wall-clock to solve; ddpg-0.1: shared DDPG's and TD3's defaults up to 0.1); other flags
    override its values."""
    seed: int = 0
    """Random seed of the run (network init, serves, noise, replay sampling)."""
    out: Path | None = None
    """Output folder (default: runs/train-<time>-seed<seed>); must be new or empty."""
    resume: Path | None = None
    """Continue the stopped run in this folder, with the config and options it was started
    with (config flags, --seed, --preset, --full-budget, --track and --out are refused)."""
    checkpoint_every: int = 1
    """Save the full training state every this many chunks (of --chunk-steps env steps)."""
    checkpoint_seconds: float = 60.0
    """Save no sooner than this many seconds after the last save (0: after every
    --checkpoint-every chunks), and at the end. A save copies and writes the whole state,
    replay buffer included; with --preset fast's 1,000-step chunks, saving after each one
    doubled a run's time. A killed run resumes from its last save; Ctrl-C between chunks
    saves first."""
    full_budget: bool = False
    """Keep training to --total-steps after solving (default: stop right after the env step that solves)."""
    force: bool = False
    """Allow writing into an --out folder that already holds files."""
    progress: bool = True
    """Show a progress bar."""
    one_core: bool = True
    """Keep the run on one CPU core, the idlest, with one XLA device (a lone run is ~20%
    faster when its operations do not hop between cores; jaxddpg.devices.keep_to_one_core);
    compiling still uses every core. Turn off to let other work share the cores freely."""
    compile_cache: bool = True
    """Keep compiled programs in a disk cache (``$JAXDDPG_CACHE_DIR``, default
    ~/.cache/jaxddpg/xla), so running the same config again skips compiling."""
    track: Literal["tensorboard", "wandb"] | None = None
    """Log every chunk's scalars to TensorBoard (under --out/tensorboard) or W&B (offline
    unless WANDB_MODE says otherwise)."""


KEPT = ("seed", "preset", "full_budget", "track")
"""What run.json keeps beside the config: the options that change what a run writes, which
``--resume`` restores."""


def _start(args: Args, argv: list[str]):
    """(the args, config, out folder and its held lock) of a new run, or of the stopped run
    that --resume names, with the options it was started with."""
    check_count("--seed", args.seed, 0)
    check_count("--checkpoint-every", args.checkpoint_every, 1)
    check_seconds("--checkpoint-seconds", args.checkpoint_seconds)
    if args.resume is None:
        out = args.out or Path("runs") / f"train-{time.strftime('%Y%m%d-%H%M%S')}-seed{args.seed}"
        held = artifacts.prepare_out(out, args.force)
        artifacts.atomic_write(out / RUN, json.dumps({**{k: getattr(args, k) for k in KEPT},
                                                      "config": artifacts.config_dict(args.config)}, indent=2))
        return args, args.config, out, held
    out = Path(args.resume)
    given = list(fields_in(argv).values()) + [
        a.partition("=")[0] for a in argv if a.partition("=")[0] in ("--seed", "--preset", "--out", "--full-budget",
                                                                      "--no-full-budget", "--track")]
    if given:
        raise ValueError(f"--resume {out} continues the run with the options it was started with; drop {given[0]}")
    if not (out / RUN).is_file():
        raise FileNotFoundError(f"--resume {out}: no {RUN} there, so it is not a folder python -m jaxddpg.train started")
    if (out / artifacts.RESULTS).exists():
        raise FileExistsError(f"--resume {out}: that run already finished ({artifacts.RESULTS} is there)")
    held = artifacts.lock(out)
    saved = artifacts.read_json(out / RUN)
    config = artifacts.config_from_dict(saved["config"])
    kept = {k: saved[k] for k in KEPT if k in saved}  # a run.json from before full_budget and track were kept has neither
    return dataclasses.replace(args, config=config, **kept), config, out, held


def _process_age() -> float | None:
    """Seconds since this process started (Linux /proc; None elsewhere): the interpreter,
    the imports and JAX's start count towards a run's wall-clock to solve."""
    try:
        start_ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _preset_in(argv: list[str]) -> str | None:
    """The --preset named on the command line, read before the other flags so theirs win."""
    for i, arg in enumerate(argv):
        name = arg.partition("=")[2] if arg.startswith("--preset=") else (argv[i + 1] if arg == "--preset" and i + 1 < len(argv) else None)
        if name is not None:
            return name if name in PRESETS else None  # tyro reports an unknown one
    return None


def parse_args(argv: list[str] | None = None) -> Args:
    """The command line as Args: a --preset's values, then every other flag over them."""
    argv = sys.argv[1:] if argv is None else argv
    preset = _preset_in(argv)
    default = Args(config=Config(**PRESETS[preset]), preset=preset) if preset else Args()
    args = tyro.cli(Args, args=argv, default=default, config=(tyro.conf.OmitArgPrefixes,))
    check_read(args.config, dict.fromkeys(PRESETS[preset] if preset else (), f"--preset {preset}") | fields_in(argv))
    return args


def _write_results(out: Path, c: Config, args: Args, result, age: float | None) -> dict:
    """Writes a finished run's files (scores.csv and .png, the networks, results.json last),
    then removes the checkpoints they supersede; returns the summary."""
    task = task_of(c)
    run_summary, scores, lengths = result.summary_of(0, task)
    diverged = int(result.diverged_step[0])
    summary = {"seed": args.seed, "algorithm": c.algorithm, "env": c.env, "preset": args.preset, "full_budget": args.full_budget,
               **run_summary, "replay_bytes": replay_bytes(c),
               "resumed_from_step": result.resumed_from, "diverged_step": diverged if diverged >= 0 else None,
               "config": artifacts.config_dict(c)}
    if age is not None and summary["seconds_to_solve"] is not None and not result.resumed_from:  # one process start to solve
        summary["process_seconds_to_solve"] = round(age + summary["seconds_to_solve"], 2)
    artifacts.write_scores_csv(out / "scores.csv", scores, lengths, episode_returns(result.log_of(0)), task)
    solved = summary["solved_episode"]
    title = f"jaxddpg {c.algorithm} on {c.env}, seed {args.seed}: " + (f"solved at episode {solved}" if solved else "not solved")
    report.plot_scores(out / "scores.png", scores, title, task)
    exported = jax.tree.map(lambda x: x[0], result.carry.agent)
    summary["sha256"] = artifacts.save_networks(out, build(c).agent.export(exported))
    artifacts.atomic_write(out / artifacts.RESULTS, json.dumps(summary, indent=2) + "\n")
    checkpoint = out / CHECKPOINT
    for p in (checkpoint, ckpt.previous(checkpoint)):  # the results above supersede them
        p.unlink(missing_ok=True)
    return summary


def main(argv: list[str] | None = None) -> dict:
    """The command line, for a fresh process: it sets process-wide state (the device layout,
    the core it keeps to, the compile cache, the threefry lowering; ``devices.set_up_process``)
    and leaves it set. From Python, train with ``jaxddpg.runner.run``."""
    try:
        args = parse_args(argv)
    except ValueError as e:  # Config validation: name the bad field, no traceback
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    set_up_process(args.one_core)
    compile_cache.use(args.compile_cache)
    try:
        args, c, out, _held = _start(args, sys.argv[1:] if argv is None else argv)
        seed = args.seed
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    print(f"jaxddpg.train: {c.algorithm} on {c.env}, seed {seed}, {c.total_steps:,} env steps max, {c.num_envs} env(s), "
          f"replay {replay_bytes(c) / 2**20:,.0f} MiB, on {jax.devices()[0].platform} -> {out}")
    checkpoint = out / CHECKPOINT
    age = _process_age()
    tracker = None
    try:
        tracker = tracking.make(args.track, out, {"seed": seed, "preset": args.preset, **artifacts.config_dict(c)})
        result = run(c, jax.random.PRNGKey(seed)[None], stop_when_solved=not args.full_budget, progress=args.progress,
                     checkpoint=checkpoint, checkpoint_every=args.checkpoint_every,
                     checkpoint_seconds=args.checkpoint_seconds, resume=args.resume is not None,
                     on_chunk=tracker.runs([""]) if tracker else None)
    except (ckpt.CheckpointError, artifacts.WriteError, MemoryError, ImportError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    except KeyboardInterrupt:
        raise SystemExit(130)
    finally:
        if tracker is not None:
            tracker.close()
    try:
        summary = _write_results(out, c, args, result, age)
    except artifacts.WriteError as e:
        kept = [p.name for p in (checkpoint, ckpt.previous(checkpoint)) if p.exists()]
        print(f"error: {e}; " + (f"{kept[0]} is kept: free space, then --resume {out}" if kept else "no checkpoint is kept"),
              file=sys.stderr)
        raise SystemExit(2)
    solved, diverged = summary["solved_episode"], summary["diverged_step"]
    if diverged is not None:
        print(f"warning: the run diverged (NaN/Inf) at env step {diverged}; its learner was frozen there", file=sys.stderr)

    verdict = f"solved in {solved} episodes" if solved else f"not solved (max avg100 {summary['max_avg100']})"
    if summary.get("final_greedy_score") is not None:
        verdict += f", greedy score {summary['final_greedy_score']:.2f} over {c.eval_episodes} noise-free episodes"
    print(f"{verdict}; {summary['episodes']} episodes, {summary['env_steps']:,} env steps in "
          f"{summary['wall_seconds']:.1f} s (compile {summary['compile_seconds']:.1f} s); wrote {out}")
    return summary


if __name__ == "__main__":
    main()
