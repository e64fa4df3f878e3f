"""Self-play against a pool of past selves, inside the compiled loop (``Config.opponent``).

On a two-seat game the learner always plays seat 0. With ``opponent="pool"`` each env's
seat 1 is played, episode by episode, by the latest learner (with probability
``pool_latest``) or by one of up to ``pool_window`` snapshots of its actor, drawn uniformly;
an env draws again at the first episode start ``pool_swap_every`` env steps after its last
draw, and the learner's actor is copied into the pool every ``pool_save_every`` env steps,
over the oldest snapshot once the pool is full (ML-Agents' self-play knobs). Snapshots are
arrays in the run's carry, the draws come from the run's key, and saving is an indexed
write, so a self-play run is as deterministic, resumable and shardable as any other.

A snapshot plays its actor's deterministic action. The learner learns from its own seat's
transitions, and from seat 1's while seat 1 is the learner itself (it then plays both sides
of one game); a snapshot's moves are never learned from. With ``opponent="builtin"`` the
env's built-in policy holds seat 1 and the learner learns from seat 0 only.

The learner's Elo against the pool (K = 16, from 1200, as ML-Agents rates it) moves at every
finished episode against a snapshot, by the summed changes where several end at once; each
snapshot keeps the rating the learner had when it was taken.
"""
from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxddpg.replay import Transitions

ELO_K = 16.0
ELO_START = 1200.0
LATEST = -1
"""``Pool.opponent`` of an env whose seat 1 is the latest learner."""


@struct.dataclass
class Pool:
    """actors: the snapshots' actor variables, (window, ...) each; elo: (window,) the learner's
    rating when each was saved; size: the filled slots; next: the slot the next snapshot
    takes; opponent: (envs,) each env's seat-1 player, LATEST or a slot; drawn_at: (envs,)
    the env step of each env's last draw; rating: the learner's Elo."""

    actors: Any
    elo: jax.Array
    size: jax.Array
    next: jax.Array
    opponent: jax.Array
    drawn_at: jax.Array
    rating: jax.Array


def init(actor, window: int, num_envs: int) -> Pool:
    """A pool holding the untrained ``actor`` in slot 0; every env starts against the latest
    learner and draws at its first episode start."""
    actors = jax.tree.map(lambda x: jnp.zeros((window,) + jnp.shape(x), jnp.asarray(x).dtype).at[0].set(x), actor)
    return Pool(actors=actors, elo=jnp.full((window,), ELO_START, jnp.float32), size=jnp.int32(1), next=jnp.int32(1 % window),
                opponent=jnp.full((num_envs,), LATEST, jnp.int32), drawn_at=jnp.full((num_envs,), -(2**30), jnp.int32),
                rating=jnp.float32(ELO_START))


def draw(pool: Pool, first: jax.Array, step: jax.Array, key: jax.Array, hyper) -> Pool:
    """Each env starting an episode (``first`` (envs,)) at least ``pool_swap_every`` env steps
    after its last draw draws its next opponent."""
    k_latest, k_slot = jax.random.split(key)
    n = first.shape[0]
    latest = jax.random.uniform(k_latest, (n,)) < hyper.pool_latest
    slot = jax.random.randint(k_slot, (n,), 0, pool.size)
    due = first & (step - pool.drawn_at >= hyper.pool_swap_every.astype(jnp.int32))
    return pool.replace(opponent=jnp.where(due, jnp.where(latest, LATEST, slot), pool.opponent),
                        drawn_at=jnp.where(due, step, pool.drawn_at))


def seat_actions(pool: Pool, policy, obs: jax.Array, actions: jax.Array) -> jax.Array:
    """``actions`` (envs, 2, A) with seat 1 of each env whose opponent is a snapshot replaced
    by that snapshot's deterministic action; policy(actor, obs (1, 2, O)) -> (1, 2, A)."""
    def snapshot(slot, o):
        return policy(jax.tree.map(lambda x: x[slot], pool.actors), o[None])[0, 1]

    theirs = jax.vmap(snapshot)(jnp.maximum(pool.opponent, 0), obs)
    return actions.at[:, 1].set(jnp.where((pool.opponent >= 0)[:, None], theirs, actions[:, 1]))


def seat_rows(rows: Transitions) -> Transitions:
    """Joint rows of E envs (E, 2, ...) as 2E one-agent rows (2E, 1, ...), seat 0's first:
    the replay of a run whose seat 1 is not always the learner keeps the seats apart."""
    seats = lambda x: jnp.concatenate([x[:, 0], x[:, 1]])[:, None]
    flags = lambda x: jnp.concatenate([x, x])
    return Transitions(seats(rows.obs), seats(rows.action), seats(rows.reward), seats(rows.next_obs), flags(rows.terminated),
                       flags(rows.truncated))


def after_step(pool: Pool, actor, step: jax.Array, done: jax.Array, returns: jax.Array, hyper) -> Pool:
    """The Elo of the episodes that ended (done (envs,), returns (envs, 2)) against a snapshot,
    then, after every ``pool_save_every``-th env step, a snapshot of ``actor``."""
    vs = (done > 0) & (pool.opponent >= 0)
    result = jnp.sign(returns[:, 0] - returns[:, 1]) * 0.5 + 0.5  # 1 won, 0.5 level, 0 lost
    expected = 1.0 / (1.0 + 10.0 ** ((pool.elo[jnp.maximum(pool.opponent, 0)] - pool.rating) / 400.0))
    rating = pool.rating + ELO_K * jnp.sum(jnp.where(vs, result - expected, 0.0))
    save = (step + 1) % hyper.pool_save_every.astype(jnp.int32) == 0
    window = pool.elo.shape[0]
    put = lambda store, x: jnp.where(save, store.at[pool.next].set(x), store)
    return pool.replace(actors=jax.tree.map(put, pool.actors, actor), elo=put(pool.elo, rating),
                        size=jnp.where(save, jnp.minimum(pool.size + 1, window), pool.size),
                        next=jnp.where(save, (pool.next + 1) % window, pool.next), rating=rating)
