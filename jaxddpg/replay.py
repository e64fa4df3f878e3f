"""Replay ring buffer as pure functions over a typed state.

Inserts write at a modulo index (O(batch), never O(capacity)), so a full buffer costs the
same per step as an empty one.  ``next_obs`` is stored (an auto-reset env's next observation
is the new episode's), and ``terminated`` and ``truncated`` are kept apart so the learner
bootstraps through a time limit but not through a lost ball.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transitions:
    """A batch of K transitions: obs, next_obs (K, 24); action (K, 2); reward, terminated,
    truncated (K,)."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array


@struct.dataclass
class Replay:
    """``data`` holds (capacity, ...) arrays; ``insert`` the next slot; ``size`` the filled count."""

    data: Transitions
    insert: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init(capacity: int, obs_size: int = 24, action_size: int = 2) -> Replay:
    if capacity < 1:
        raise ValueError(f"replay capacity must be >= 1, got {capacity}")
    z = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)
    data = Transitions(z(obs_size), z(action_size), z(), z(obs_size), z(), z())
    return Replay(data=data, insert=jnp.int32(0), size=jnp.int32(0))


def add(replay: Replay, batch: Transitions) -> Replay:
    """Writes K transitions at the next K slots, wrapping around; K must be <= capacity."""
    k = batch.reward.shape[0]
    if k > replay.capacity:
        raise ValueError(f"cannot add {k} transitions to a buffer of capacity {replay.capacity}")
    idx = (replay.insert + jnp.arange(k)) % replay.capacity
    data = jax.tree.map(lambda store, x: store.at[idx].set(x.astype(store.dtype)), replay.data, batch)
    return Replay(
        data=data,
        insert=(replay.insert + k) % replay.capacity,
        size=jnp.minimum(replay.size + k, replay.capacity),
    )


def sample(replay: Replay, key: jax.Array, batch_size: int) -> Transitions:
    """Uniform over the filled slots only (with replacement). Needs ``size >= 1``."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size, 1))
    return jax.tree.map(lambda store: store[idx], replay.data)
