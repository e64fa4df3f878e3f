"""``python -m jaxddpg.evaluate --run DIR``: play a trained policy without noise, write a GIF.

Any algorithm's saved run: plays ``--episodes`` full episodes (vmapped, each from a fresh
start; on a two-seat game with a built-in policy, against it), prints the mean episode score
under the env's task (Tennis: the Udacity score, max over agents), and for either Tennis
renders the first one to ``DIR/match.gif``.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import jax
import numpy as np
import tyro

from envs.render import COURTS, render_frames, write_gif
from jaxddpg import compile_cache, greedy
from jaxddpg.artifacts import atomic_write, load_networks, load_run
from jaxddpg.config import check_count
from jaxddpg.devices import use_cpu_lowerings
from jaxddpg.loop import build, greedy_start


@dataclass(frozen=True)
class Args:
    """Evaluate a trained jaxddpg run."""

    run: Path
    """A folder written by python -m jaxddpg.train."""
    episodes: int = 100
    """Episodes to play, each from a fresh random serve."""
    seed: int = 12345
    """Seed of the serves."""
    gif: Path | None = None
    """Where to write the GIF of the first episode (default: RUN/match.gif)."""
    compile_cache: bool = True
    """Keep compiled programs in a disk cache (``$JAXDDPG_CACHE_DIR``, default
    ~/.cache/jaxddpg/xla), so running the same config again skips compiling."""


def play(config, actor_vars, key: jax.Array, episodes: int):
    """Deterministic-policy episodes: scores (episodes,), lengths, and episode 0's states."""
    env, task, _, agent = build(config)
    policy = lambda obs: agent.policy(actor_vars, obs)
    keys = jax.random.split(key, episodes)
    start = greedy_start(config, env)
    scores, lengths = jax.jit(lambda k: greedy.play(env, task, policy, k, start))(keys)
    traj = jax.jit(lambda k: greedy.trajectory(env, policy, k, start))(keys[0])
    first = jax.tree.map(lambda x: np.asarray(x[: int(lengths[0])]), traj)
    return np.asarray(scores), np.asarray(lengths), first


def load_policy(run_dir: Path):
    """(config, actor variables) of a finished run, for any algorithm."""
    config, _ = load_run(run_dir)
    agent = build(config).agent
    template = agent.export(agent.init(jax.random.PRNGKey(0)))["actor"]
    return config, load_networks(run_dir, "actor", template)


def main(argv: list[str] | None = None) -> dict:
    """The command line, for a fresh process: it turns the compile cache on or off and
    applies the CPU lowerings for the rest of the process."""
    args = tyro.cli(Args, args=argv)
    use_cpu_lowerings()
    compile_cache.use(args.compile_cache)
    try:
        check_count("--episodes", args.episodes, 1)
        check_count("--seed", args.seed, 0)
        config, actor_vars = load_policy(args.run)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    scores, lengths, first = play(config, actor_vars, jax.random.PRNGKey(args.seed), args.episodes)
    gif = write_gif(render_frames(first), args.gif or Path(args.run) / "match.gif") if type(first) in COURTS else None
    summary = {"algorithm": config.algorithm, "env": config.env, "episodes": args.episodes, "mean_score": float(scores.mean()),
               "median_score": float(np.median(scores)), "mean_length": float(lengths.mean()),
               "gif": None if gif is None else str(gif)}
    atomic_write(Path(args.run) / "evaluation.json", json.dumps(summary, indent=2) + "\n")
    print(f"{args.episodes} episodes without noise: mean score {scores.mean():.3f} "
          f"(median {np.median(scores):.3f}), mean length {lengths.mean():.1f} steps" + (f"; GIF: {gif}" if gif else ""))
    return summary


if __name__ == "__main__":
    main()
