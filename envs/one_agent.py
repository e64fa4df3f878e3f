"""A single-agent env as one agent of the multi-agent Env contract of ``envs.registry``:
``obs`` (1, O), ``action`` (1, A) in [-1, 1], ``reward`` (1,).

The wrapped library's ``done`` is a termination; the time limit is this class's (after
``max_steps``), a truncation the learner bootstraps through. An adapter gives the sizes and
two functions over the library's own state."""
from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.tennis import Env, State


class OneAgent(Env):
    """Subclasses set ``max_steps``, ``_obs_size`` and ``_action_size``, and define
    ``_start(key) -> (obs (O,), inner)`` and ``_advance(inner, a) -> (obs (O,), inner, reward,
    terminated)``, with ``a`` (A,) the action clipped to [-1, 1] (a NaN read as 0)."""

    num_agents = 1

    def reset(self, rng: jax.Array) -> State:
        obs, inner = self._start(rng)
        zero = jnp.float32(0.0)
        info = {"terminated": zero, "truncation": zero, "returns": jnp.zeros((1,), jnp.float32), "steps": jnp.int32(0)}
        return State(pipeline_state=inner, obs=obs.astype(jnp.float32)[None], reward=jnp.zeros((1,), jnp.float32), done=zero,
                     info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (1, self.action_size):
            raise ValueError(f"action must have shape (1, {self.action_size}) per env, got {action.shape}")
        a = jnp.clip(jnp.where(jnp.isnan(action[0]), 0.0, action[0]), -1.0, 1.0)
        obs, inner, reward, terminated = self._advance(state.pipeline_state, a)
        reward = jnp.reshape(reward, (1,)).astype(jnp.float32)
        steps = state.info["steps"] + 1
        terminated = jnp.asarray(terminated).astype(jnp.float32)
        truncation = (steps >= self.max_steps).astype(jnp.float32) * (1.0 - terminated)
        info = dict(state.info)
        info.update(terminated=terminated, truncation=truncation, returns=state.info["returns"] + reward, steps=steps)
        return state.replace(pipeline_state=inner, obs=obs.astype(jnp.float32)[None], reward=reward,
                             done=jnp.maximum(terminated, truncation), info=info)

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._action_size
