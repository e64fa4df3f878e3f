"""``python -m jaxddpg.evaluate --run DIR``: play a trained actor without noise, write a GIF.

Plays ``--episodes`` full episodes (vmapped, each from a fresh serve), prints the mean
Udacity score (max over agents), and renders the first one to ``DIR/match.gif``.
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import tyro

from envs import Tennis
from envs.render import render_frames, write_gif
from jaxddpg.artifacts import atomic_write, load_run
from jaxddpg.config import check_count
from jaxddpg.ddpg import apply, networks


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


def play(config, actor_vars, key: jax.Array, episodes: int):
    """Deterministic-policy episodes: scores (episodes,), lengths, and episode 0's states."""
    env = Tennis(ball_velocity_bug=config.ball_velocity_bug, max_steps=config.max_episode_steps)
    actor = networks(config)[0]

    def episode(k):
        def body(s, _):
            nxt = env.step(s, apply(actor, actor_vars, s.obs)[0])
            nxt = jax.tree.map(lambda n, o: jnp.where(s.done > 0, o, n), nxt, s)  # hold the end
            return nxt, nxt.pipeline_state

        final, traj = jax.lax.scan(body, env.reset(k), None, length=config.max_episode_steps)
        return final.info["returns"].max(), final.info["steps"], traj

    scores, lengths, traj = jax.jit(jax.vmap(episode))(jax.random.split(key, episodes))
    first = jax.tree.map(lambda x: np.asarray(x[0, : int(lengths[0])]), traj)
    return np.asarray(scores), np.asarray(lengths), first


def main(argv: list[str] | None = None) -> dict:
    args = tyro.cli(Args, args=argv)
    try:
        check_count("--episodes", args.episodes, 1)
        check_count("--seed", args.seed, 0)
        config, _, actor_vars = load_run(args.run)
    except (FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2)
    scores, lengths, first = play(config, actor_vars, jax.random.PRNGKey(args.seed), args.episodes)
    gif = write_gif(render_frames(first), args.gif or Path(args.run) / "match.gif")
    summary = {"episodes": args.episodes, "mean_score": float(scores.mean()), "median_score": float(np.median(scores)),
               "mean_length": float(lengths.mean()), "gif": str(gif)}
    atomic_write(Path(args.run) / "evaluation.json", json.dumps(summary, indent=2) + "\n")
    print(f"{args.episodes} episodes without noise: mean score {scores.mean():.3f} "
          f"(median {np.median(scores):.3f}), mean length {lengths.mean():.1f} steps; GIF: {gif}")
    return summary


if __name__ == "__main__":
    main()
