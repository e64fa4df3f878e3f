"""Replay ring buffer of joint transitions, as pure functions over a typed state.

One row per env step of one env holds every agent's observation, action and reward, so a
centralised critic sees the other agents' observations and actions from the same step.
Inserts write at a modulo index (O(rows added), never O(capacity)). ``next_obs`` is stored
(an auto-reset env's next observation is the new episode's), and ``terminated`` and
``truncated`` are kept apart so the learner bootstraps through a time limit but not through
a lost ball.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transitions:
    """K joint rows: obs, next_obs (K, agents, obs_size); action (K, agents, action_size);
    reward (K, agents); terminated, truncated (K,). ``sample_agents`` returns the same fields
    without the agents axis: one agent's transition per row."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array


@struct.dataclass
class Replay:
    """``data`` holds (capacity, ...) arrays; ``insert`` the next row; ``size`` the filled rows."""

    data: Transitions
    insert: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.data.terminated.shape[0]


def init(capacity: int, agents: int, obs_size: int, action_size: int) -> Replay:
    """An empty buffer of ``capacity`` joint rows."""
    if capacity < 1:
        raise ValueError(f"replay capacity must be >= 1 row, got {capacity}")
    z = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)
    data = Transitions(z(agents, obs_size), z(agents, action_size), z(agents), z(agents, obs_size), z(), z())
    return Replay(data=data, insert=jnp.int32(0), size=jnp.int32(0))


def add(replay: Replay, batch: Transitions) -> Replay:
    """Writes K rows at the next K slots, wrapping around; K must be <= capacity."""
    k = batch.terminated.shape[0]
    if k > replay.capacity:
        raise ValueError(f"cannot add {k} rows to a buffer of capacity {replay.capacity}")
    idx = (replay.insert + jnp.arange(k)) % replay.capacity
    data = jax.tree.map(lambda store, x: store.at[idx].set(x.astype(store.dtype)), replay.data, batch)
    return Replay(
        data=data,
        insert=(replay.insert + k) % replay.capacity,
        size=jnp.minimum(replay.size + k, replay.capacity),
    )


def sample(replay: Replay, key: jax.Array, batch_size: int) -> Transitions:
    """``batch_size`` joint rows, uniform over the filled rows (with replacement)."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size, 1))
    return jax.tree.map(lambda store: store[idx], replay.data)


def sample_agents(replay: Replay, key: jax.Array, batch_size: int) -> Transitions:
    """``batch_size`` single-agent transitions, uniform over (filled row, agent) pairs: what a
    learner shared by all agents trains on. Row flags are repeated for the agent drawn."""
    agents = replay.data.reward.shape[1]
    flat = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size * agents, 1))
    row, agent = flat // agents, flat % agents
    d = replay.data
    return Transitions(obs=d.obs[row, agent], action=d.action[row, agent], reward=d.reward[row, agent],
                       next_obs=d.next_obs[row, agent], terminated=d.terminated[row], truncated=d.truncated[row])
