"""Fidelity statistics of the Tennis env: the random policy, how often the near-net cases of
docs/fidelity.md arise, and the best score of a scripted full-state controller.

* Random policy: uniform actions in --envs auto-resetting envs for --steps env steps: mean
  episode score (max over agents), share of episodes scoring > 0, mean length; the share of
  racket sub-steps whose integrated pose lies past the court-half limit (x > -1, toward the
  net); and, counted sub-step
  by sub-step, the cases docs/fidelity.md decides: a net contact while the ball overlaps the
  over-net trigger (by the sub-step it falls on), an over-net exit in the same sub-step as a
  racket's first touch, and a racket impulse that leaves the ball faster than 9 m/s.
* Scripted controller: each racket runs to where the ball will fall to a height ``hit_y``
  (full state: true ball position and velocity), plus an offset, and jumps when the ball is
  within ``jump_dx`` and falling; a grid of its 4 parameters, each setting over 32 serves of
  one 1000-step episode. Reports the best setting's mean and max score.

Writes benchmarks/results/fidelity.json.

    python -m benchmarks.fidelity [--envs 512] [--steps 400]
"""
from __future__ import annotations

import argparse
import itertools

from jaxddpg.devices import use_cpu_lowerings

use_cpu_lowerings()  # as the command lines run

import jax  # noqa: E402
import jax.numpy as jnp
import numpy as np

from benchmarks.common import count, table, write
from envs import Tennis, make_vec_env
from envs import tennis as T


def random_policy(envs: int, steps: int, key: jax.Array) -> dict:
    vec = make_vec_env(envs)

    def body(s, k):
        s = vec.step(s, jax.random.uniform(k, (envs, 2, 2), minval=-1, maxval=1))
        return s, (s.done, s.info["final_returns"].max(-1), s.info["final_steps"])

    k_reset, k_act = jax.random.split(key)
    done, score, length = jax.tree.map(np.asarray, jax.jit(lambda: jax.lax.scan(body, vec.reset(k_reset), jax.random.split(k_act, steps))[1])())
    done = done > 0
    return {"episodes": int(done.sum()), "mean_score": float(score[done].mean()), "share_scoring": float(np.mean(score[done] > 0)),
            "mean_length": float(length[done].mean())}


def substep_events(envs: int, steps: int, key: jax.Array) -> dict:
    """Counts, sub-step by sub-step under uniform random actions, the near-net cases."""

    def one_env(k):
        def step(carry, k):
            bodies, alive = carry
            k_act, k_serve = jax.random.split(k)
            action = jax.random.uniform(k_act, (2, 2), minval=-1, maxval=1)

            def sub(c, i):
                b, alive = c
                new, _, terminal, _ = T._substep(b, action)
                first_touch = jnp.stack(new.touching) & ~jnp.stack(b.touching)
                left = b.in_plane & ~new.in_plane
                speed = jnp.maximum(jnp.abs(new.bvx), jnp.abs(new.bvy))
                ev = {
                    "past_limit": alive * jnp.sum(jnp.stack(new.u) > T.HALF_COURT_LIMIT),
                    "net_in_trigger": alive & terminal & new.in_plane,
                    "net_in_trigger_last_substep": alive & terminal & new.in_plane & (i == T.SUBSTEPS - 1),
                    "exit_with_touch": alive & left & jnp.any(first_touch),
                    "fast_after_impulse": alive & jnp.any(first_touch) & (speed > T.BALL_SPEED_CLIP),
                    "terminal": alive & terminal,
                }
                b = jax.tree.map(lambda n, o: jnp.where(alive, n, o), new, b)
                return (b, alive & ~terminal), ev

            (b, alive_after), ev = jax.lax.scan(sub, (bodies, alive), jnp.arange(T.SUBSTEPS))
            ev = jax.tree.map(lambda x: jnp.sum(x.astype(jnp.int32)), ev)
            restart = ~alive_after
            b = jax.tree.map(lambda f, o: jnp.where(restart, f, o), T._unpack(T.serve(k_serve)), b)
            return (b, jnp.bool_(True)), ev

        k0, k_run = jax.random.split(k)
        _, ev = jax.lax.scan(step, (T._unpack(T.serve(k0)), jnp.bool_(True)), jax.random.split(k_run, steps))
        return jax.tree.map(jnp.sum, ev)

    ev = jax.tree.map(lambda x: int(np.sum(np.asarray(x))), jax.jit(jax.vmap(one_env))(jax.random.split(key, envs)))
    racket_substeps = 2 * T.SUBSTEPS * envs * steps  # an upper bound: sub-steps after a terminal one are not run
    return {**ev, "racket_substeps": racket_substeps, "episodes": ev["terminal"]}


def _controller(ps, params):
    offset, hit_y, jump_dx, gain = params
    m = jnp.array([1.0, -1.0])
    u, bu, by = m * ps.racket_pos[:, 0], m * ps.ball_pos[0], ps.ball_pos[1]
    bvu, bvy = m * jnp.clip(ps.ball_vel[0], -9, 9), jnp.clip(ps.ball_vel[1], -9, 9)
    t = (bvy + jnp.sqrt(bvy**2 + 2 * 9.81 * jnp.maximum(by - hit_y, 0.0))) / 9.81  # until it falls to hit_y
    land = bu + bvu * t
    mine = land < 0  # it comes down on this racket's side
    move = jnp.where(mine, jnp.clip(gain * (land + offset - u), -1, 1), jnp.clip(gain * (-6.0 - u), -1, 1))
    jump = jnp.where(mine & (jnp.abs(bu - u) < jump_dx) & (by < hit_y + 1.5) & (bvy < 0), 1.0, -1.0)
    return jnp.stack([move, jump], -1)


def scripted(key: jax.Array) -> dict:
    env = Tennis()

    def episode(k, params):
        def body(s, _):
            nxt = env.step(s, _controller(s.pipeline_state, params))
            return jax.tree.map(lambda n, o: jnp.where(s.done > 0, o, n), nxt, s), None

        final, _ = jax.lax.scan(body, env.reset(k), None, length=T.MAX_STEPS)
        return final.info["returns"].max(), final.info["steps"]

    grid = np.array(list(itertools.product([-1.5, -1.0, -0.5, 0.0, 0.5], [-1.5, -0.5, 0.5], [0.5, 1.0, 2.0], [0.5, 1.0, 3.0])),
                    np.float32)
    play = jax.jit(jax.vmap(jax.vmap(episode, in_axes=(0, None)), in_axes=(None, 0)))
    scores, lengths = map(np.asarray, play(jax.random.split(key, 32), jnp.asarray(grid)))
    best = int(np.argmax(scores.mean(1)))
    return {"best_params": dict(zip(("offset", "hit_y", "jump_dx", "gain"), grid[best].tolist())),
            "mean_score": float(scores[best].mean()), "max_score": float(scores.max()),
            "mean_length": float(lengths[best].mean()), "serves": 32, "settings": len(grid)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=count, default=512)
    parser.add_argument("--steps", type=count, default=400)
    args = parser.parse_args()
    key = jax.random.PRNGKey(2024)
    rand = random_policy(args.envs, args.steps, key)
    events = substep_events(args.envs, args.steps, key)
    best = scripted(key)
    write("fidelity", {"random_policy": rand, "substep_events": events, "scripted": best})
    print(table(["random policy", "value"], [[k, f"{v:.4f}" if isinstance(v, float) else v] for k, v in rand.items()]))
    print(table(["sub-step events (random policy)", "count"], [[k, v] for k, v in events.items()]))
    print(best)


if __name__ == "__main__":
    main()
