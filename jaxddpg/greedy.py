"""Noise-free episodes of a policy: the greedy evaluation during training and of saved runs.

Every episode starts from its own reset and ends at the env's done (its time limit at the
latest); an ended episode holds its final state while the others play on.
"""
from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from envs.registry import Task


def _step(env, policy: Callable):
    """One env step of the batch (episodes, ...) under ``policy``, holding ended episodes."""
    def step(states):
        nxt = jax.vmap(env.step)(states, policy(states.obs))
        ended = states.done > 0
        return jax.tree.map(lambda n, o: jnp.where(ended.reshape(ended.shape + (1,) * (n.ndim - 1)), o, n), nxt, states)
    return step


def play(env, task: Task, policy: Callable, keys: jax.Array, start: Callable | None = None) -> tuple[jax.Array, jax.Array]:
    """Scores (the task's episode score) and lengths, (episodes,), of one episode per key.

    policy: obs (episodes, agents, obs) -> action (episodes, agents, action), deterministic;
    start, where given, maps the reset states (episodes, ...) before the first step (a league
    seats the built-in policy so). A while loop stops as soon as every episode has ended, so
    short episodes cost little."""
    step = _step(env, policy)
    states = jax.vmap(env.reset)(keys)
    states = states if start is None else start(states)

    def running(carry):
        t, s = carry
        return (t < env.max_steps) & ~jnp.all(s.done > 0)

    _, final = jax.lax.while_loop(running, lambda carry: (carry[0] + 1, step(carry[1])), (jnp.int32(0), states))
    return task.episode_score(final.info["returns"]), final.info["steps"]


def trajectory(env, policy: Callable, key: jax.Array, start: Callable | None = None):
    """The pipeline states (env.max_steps, ...) of the episode ``play`` plays for ``key``
    with the same ``start`` (after its end, the final state repeats), for rendering."""
    step = _step(env, policy)
    first = jax.tree.map(lambda x: x[None], env.reset(key))
    first = first if start is None else start(first)

    def body(s, _):
        nxt = step(s)
        return nxt, jax.tree.map(lambda x: x[0], nxt.pipeline_state)

    return jax.lax.scan(body, first, None, length=env.max_steps)[1]
