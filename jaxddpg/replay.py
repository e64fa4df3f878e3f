"""Replay ring buffer of joint transitions, as pure functions over a typed state.

One row per env step of one env holds every agent's observation, action and reward, so a
centralised critic sees the other agents' observations and actions from the same step.
Inserts write at a modulo index (O(rows added), never O(capacity)). ``next_obs`` is stored
(an auto-reset env's next observation is the new episode's), and ``terminated`` and
``truncated`` are kept apart so the learner bootstraps through a time limit but not through
a lost ball.

A learner samples units: ``"agent"`` (a learner shared by all agents trains on one agent's
transition of a row: rows x agents units) or ``"row"`` (joint rows). Sampling is uniform over
the filled units, or, with ``priorities``, proportional to them (Schaul et al. 2016,
proportional variant: ``jaxddpg.sumtree`` holds ``p ** alpha`` per unit).
"""
from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
from flax import struct

from jaxddpg import sumtree

UNITS = ("agent", "row")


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
class Priorities:
    """tree: a sum tree of ``p ** alpha`` over the units (row-major: unit ``row * per_row +
    agent``); top: the largest ``p ** alpha`` so far, which new units enter with (1 at first)."""

    tree: jax.Array
    top: jax.Array


@struct.dataclass
class Replay:
    """``data`` holds (capacity, ...) arrays; ``insert`` the next row; ``size`` the filled rows;
    ``priorities``: None for uniform sampling; ``unit``: what a sample is, "row" or "agent"
    (static: with one agent both are one per row, but an agent's transition drops the agents
    axis)."""

    data: Transitions
    insert: jax.Array
    size: jax.Array
    priorities: Priorities | None = None
    unit: str = struct.field(pytree_node=False, default="row")

    @property
    def capacity(self) -> int:
        return self.data.terminated.shape[0]

    @property
    def per_row(self) -> int:
        """Units per row."""
        return units_per_row(self.unit, self.data.reward.shape[1])


def units_per_row(unit: str, agents: int) -> int:
    if unit not in UNITS:
        raise ValueError(f"unknown replay unit {unit!r}; expected one of {UNITS}")
    return agents if unit == "agent" else 1


def init(capacity: int, agents: int, obs_size: int, action_size: int, unit: str = "agent", prioritized: bool = False) -> Replay:
    """An empty buffer of ``capacity`` joint rows, sampled by ``unit``, with a priority tree
    over its units when ``prioritized``."""
    if capacity < 1:
        raise ValueError(f"replay capacity must be >= 1 row, got {capacity}")
    z = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)
    data = Transitions(z(agents, obs_size), z(agents, action_size), z(agents), z(agents, obs_size), z(), z())
    per_row = units_per_row(unit, agents)
    priorities = Priorities(sumtree.init(capacity * per_row), jnp.float32(1.0)) if prioritized else None
    return Replay(data=data, insert=jnp.int32(0), size=jnp.int32(0), priorities=priorities, unit=unit)


def add(replay: Replay, batch: Transitions, keep: jax.Array | None = None) -> Replay:
    """Writes K rows at the next K slots, wrapping around; K must be <= capacity. With
    ``keep`` (K,) bool, only the kept rows are written, at the next slots in their order;
    the first row must be kept (a row left out is written as a copy of it, at its slot)."""
    k = batch.terminated.shape[0]
    chex.assert_tree_shape_prefix(batch, (k,), custom_message="replay.add: every field needs the same rows")
    chex.assert_equal_shape_suffix([batch.obs, replay.data.obs], 2, custom_message="replay.add: obs (rows, agents, obs_size)")
    if k > replay.capacity:
        raise ValueError(f"cannot add {k} rows to a buffer of capacity {replay.capacity}")
    if keep is None:
        idx, added = (replay.insert + jnp.arange(k)) % replay.capacity, k
    else:
        order = jnp.cumsum(keep.astype(jnp.int32)) - 1
        idx = (replay.insert + jnp.where(keep, order, 0)) % replay.capacity
        batch = jax.tree.map(lambda x: x[jnp.where(keep, jnp.arange(k), 0)], batch)
        added = order[-1] + 1
    data = jax.tree.map(lambda store, x: store.at[idx].set(x.astype(store.dtype)), replay.data, batch)
    priorities = replay.priorities
    if priorities is not None:  # new units enter at the largest priority so far
        units = (idx[:, None] * replay.per_row + jnp.arange(replay.per_row)).reshape(-1)
        priorities = priorities.replace(tree=sumtree.write(priorities.tree, units, jnp.full(units.shape, priorities.top)))
    return replay.replace(data=data, insert=(replay.insert + added) % replay.capacity,
                          size=jnp.minimum(replay.size + added, replay.capacity), priorities=priorities)


def draw(replay: Replay, key: jax.Array, batch_size: int, beta=None) -> tuple[jax.Array, jax.Array | None]:
    """``batch_size`` unit indices and their importance weights (None when uniform).

    Uniform: with replacement over the filled units. Prioritised: unit ``j`` with probability
    ``P(j) = p_j ** alpha / sum``, stratified (``sumtree.sample``), weighted by
    ``(filled * P(j)) ** -beta`` divided by the batch's largest weight, so weights only scale
    updates down (Schaul et al. 2016, Algorithm 1). That ratio is ``(p_j / min p) ** -beta``
    over the batch's priorities: computed so, with neither the filled count nor the total, it
    rounds the same whatever the device layout (the quotient of the two did not)."""
    filled = replay.size * replay.per_row
    if replay.priorities is None:
        return jax.random.randint(key, (batch_size,), 0, jnp.maximum(filled, 1)), None
    tree = replay.priorities.tree
    index = sumtree.sample(tree, key, batch_size)
    p = sumtree.get(tree, index)
    return index, _power(p / jnp.min(p), -beta)


def _power(x, exponent):
    """x ** exponent (x > 0) as exp(exponent * log x), which XLA:CPU evaluates the same
    whatever the device layout (a traced-exponent ``pow`` it does not)."""
    return jnp.exp(exponent * jnp.log(x))


def gather(replay: Replay, index: jax.Array) -> Transitions:
    """The transitions of units ``index`` (B,): joint rows, or single-agent transitions
    (obs (B, O)...) with the row's flags when units are (row, agent) pairs."""
    d = replay.data
    if replay.unit == "row":
        return jax.tree.map(lambda store: store[index], d)
    row, agent = index // replay.per_row, index % replay.per_row
    return Transitions(obs=d.obs[row, agent], action=d.action[row, agent], reward=d.reward[row, agent],
                       next_obs=d.next_obs[row, agent], terminated=d.terminated[row], truncated=d.truncated[row])


def reprioritise(replay: Replay, index: jax.Array, td_error: jax.Array, alpha, eps, where=True) -> Replay:
    """Sets the priorities of units ``index`` to ``(|td_error| + eps) ** alpha``, after the
    update that sampled them; where ``where`` is False (no update ran) each unit's priority is
    written back unchanged, which leaves the tree bit for bit as it was (every internal node is
    the float32 sum of its children). A non-finite error (an update that diverged: the run
    stops learning) leaves the unit at the largest priority rather than poisoning the tree."""
    p = _power(jnp.abs(td_error) + eps, alpha)
    p = jnp.where(jnp.isfinite(p), p, replay.priorities.top)
    p = jnp.where(where, p, sumtree.get(replay.priorities.tree, index))
    tree = sumtree.write(replay.priorities.tree, index, p)
    return replay.replace(priorities=Priorities(tree=tree, top=jnp.maximum(replay.priorities.top, jnp.max(p))))


def sample(replay: Replay, key: jax.Array, batch_size: int) -> Transitions:
    """``batch_size`` units (uniform, or by priority without the weights): what tests and
    probes use; the loop calls ``draw`` and ``gather`` to keep the indices and weights."""
    return gather(replay, draw(replay, key, batch_size, beta=1.0)[0])
