"""``python -m jaxddpg.train``: one DDPG training on Tennis, with progress, stopping once solved.

Every Config field is a flag (``--lr-actor 1e-3``, ``--hidden 128 128``...). Writes
results.json, scores.csv, scores.png and the networks into ``--out``. The full training state
is checkpointed to ``--out``/checkpoint.npz every ``--checkpoint-every`` chunks (and on
Ctrl-C); ``--resume DIR`` continues a stopped run bit for bit.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import tyro

from jaxddpg import artifacts
from jaxddpg import checkpoint as ckpt
from jaxddpg.config import Config, check_count, replay_bytes
from jaxddpg.devices import use_cpu_cores
from jaxddpg.episodes import episodes, moving_average, post_solve_stability, solved_episode
from jaxddpg.runner import run

RUN = "run.json"
CHECKPOINT = "checkpoint.npz"


@dataclass(frozen=True)
class Args:
    """Train shared DDPG on the two-agent Tennis task."""

    config: Config = Config()
    seed: int = 0
    """Random seed of the run (network init, serves, noise, replay sampling)."""
    out: Path | None = None
    """Output folder (default: runs/train-<time>-seed<seed>); must be new or empty."""
    resume: Path | None = None
    """Continue the stopped run in this folder (its saved config and seed; other flags must match)."""
    checkpoint_every: int = 1
    """Save the full training state every this many chunks (of --chunk-steps env steps)."""
    full_budget: bool = False
    """Keep training to --total-steps after solving (default: stop at the chunk that solves)."""
    force: bool = False
    """Allow writing into an --out folder that already holds files."""
    progress: bool = True
    """Show a progress bar."""


def summarise(log, scores, seed: int, config: Config, env_steps: int, wall: float, compile_s: float) -> dict:
    """results.json for one run; ``log`` is one run's StepLog (steps, ...), ``scores`` its episodes'."""
    avg = moving_average(scores) if len(scores) else np.zeros(0)
    updated = np.asarray(log.updated, bool)
    q = np.asarray(log.q_mean)[updated]
    return {
        "seed": seed,
        "solved_episode": solved_episode(scores),
        "episodes": int(len(scores)),
        "env_steps": int(env_steps),
        "wall_seconds": round(wall, 3),
        "compile_seconds": round(compile_s, 3),
        "env_steps_per_second": round(env_steps / max(wall - compile_s, 1e-9), 1),
        "final_avg100": float(avg[-1]) if len(avg) else None,
        "max_avg100": float(avg.max()) if len(avg) else None,
        "post_solve_stability": post_solve_stability(scores),
        "final_critic_loss": float(np.asarray(log.critic_loss)[updated][-1]) if updated.any() else None,
        "final_q_mean": float(q[-1]) if len(q) else None,
        "replay_bytes": replay_bytes(config),
        "config": artifacts.config_dict(config),
    }


def _start(args: Args) -> tuple[Config, int, Path]:
    """(config, seed, out folder) of a new run, or of the stopped run that --resume names."""
    check_count("--seed", args.seed, 0)
    check_count("--checkpoint-every", args.checkpoint_every, 1)
    if args.resume is None:
        out = args.out or Path("runs") / f"train-{time.strftime('%Y%m%d-%H%M%S')}-seed{args.seed}"
        out = artifacts.prepare_out(out, args.force)
        artifacts.atomic_write(out / RUN, json.dumps({"seed": args.seed, "config": artifacts.config_dict(args.config)}, indent=2))
        return args.config, args.seed, out
    out = Path(args.resume)
    if not (out / RUN).is_file():
        raise FileNotFoundError(f"--resume {out}: no {RUN} there, so it is not a folder python -m jaxddpg.train started")
    if (out / artifacts.RESULTS).exists():
        raise FileExistsError(f"--resume {out}: that run already finished ({artifacts.RESULTS} is there)")
    saved = json.loads((out / RUN).read_text())
    config, seed = artifacts.config_from_dict(saved["config"]), saved["seed"]
    for name, given, kept in (("config", args.config, config), ("seed", args.seed, seed)):
        if given != kept and given != getattr(Args, name):
            raise ValueError(f"--resume {out}: the run was started with a different {name}; drop the other flags to continue it")
    if args.out is not None and Path(args.out) != out:
        raise ValueError("--resume continues in its own folder; drop --out")
    return config, seed, out


def main(argv: list[str] | None = None) -> dict:
    use_cpu_cores()
    try:
        args = tyro.cli(Args, args=argv, config=(tyro.conf.OmitArgPrefixes,))
    except ValueError as e:  # Config validation: name the bad field, no traceback
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    try:
        c, seed, out = _start(args)
    except (FileExistsError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    print(f"jaxddpg.train: seed {seed}, {c.total_steps:,} env steps max, {c.num_envs} env(s), "
          f"replay {replay_bytes(c) / 2**20:,.0f} MiB, on {jax.devices()[0].platform} -> {out}")
    checkpoint = out / CHECKPOINT
    try:
        result = run(c, jax.random.PRNGKey(seed)[None], stop_when_solved=not args.full_budget, progress=args.progress,
                     checkpoint=checkpoint, checkpoint_every=args.checkpoint_every, resume=args.resume is not None)
    except (ckpt.CheckpointError, MemoryError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    except KeyboardInterrupt:
        raise SystemExit(130)
    log = jax.tree.map(lambda x: x[0], result.log)
    scores, lengths = episodes(log.done, log.score, log.length)
    summary = summarise(log, scores, seed, c, result.env_steps, result.wall_seconds, result.compile_seconds)
    summary["resumed_from_step"] = result.resumed_from
    diverged = int(result.diverged_step[0])
    summary["diverged_step"] = diverged if diverged >= 0 else None
    artifacts.write_scores_csv(out / "scores.csv", scores, lengths)
    solved = summary["solved_episode"]
    title = f"jaxddpg seed {seed}: " + (f"solved at episode {solved}" if solved else "not solved")
    artifacts.plot_scores(out / "scores.png", scores, title)
    artifacts.save_networks(out, jax.tree.map(lambda x: x[0], result.carry.learner))
    artifacts.atomic_write(out / artifacts.RESULTS, json.dumps(summary, indent=2) + "\n")
    for p in (checkpoint, ckpt.previous(checkpoint)):  # the results above supersede them
        p.unlink(missing_ok=True)
    if summary["diverged_step"] is not None:
        print(f"warning: the run diverged (NaN/Inf) at env step {diverged}; its learner was frozen there", file=sys.stderr)

    verdict = f"solved in {solved} episodes" if solved else f"not solved (max avg100 {summary['max_avg100']})"
    print(f"{verdict}; {summary['episodes']} episodes, {summary['env_steps']:,} env steps in "
          f"{summary['wall_seconds']:.1f} s (compile {summary['compile_seconds']:.1f} s); wrote {out}")
    return summary


if __name__ == "__main__":
    main()
