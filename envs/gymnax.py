"""A single-agent gymnax env (``gymnax.make(name)``) as one agent (``envs.one_agent``).

An action in [-1, 1]^A is mapped linearly onto the env's Box bounds (Pendulum-v1: a torque
in [-2, 2]). gymnax folds its time limit into ``done``; here gymnax's own limit is set past
``max_steps`` (its default ``max_steps_in_episode`` unless given), so its ``done`` is a true
termination and the adapter's step count is the truncation, which the learner bootstraps
through. Needs the ``gymnax`` extra (``pip install "jaxddpg[gymnax]"``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.one_agent import OneAgent
from envs.tennis import positive_steps


@struct.dataclass
class GymnaxState:
    env_state: object
    key: jax.Array


class Gymnax(OneAgent):
    """One gymnax env as one agent."""

    def __init__(self, name: str, max_steps: int | None = None):
        try:
            import gymnax
        except ImportError as e:
            raise ImportError(f"the gymnax/{name} env needs gymnax: pip install 'jaxddpg[gymnax]'") from e
        env, params = gymnax.make(name)
        self.max_steps = positive_steps(params.max_steps_in_episode if max_steps is None else max_steps)
        self._env, self._params = env, params.replace(max_steps_in_episode=self.max_steps + 1)  # the adapter truncates
        space = env.action_space(params)
        self._low, self._high = jnp.asarray(space.low, jnp.float32), jnp.asarray(space.high, jnp.float32)
        self._action_size = int(space.shape[0])
        self._obs_size = int(env.observation_space(params).shape[0])

    def _start(self, rng: jax.Array):
        k_reset, k_run = jax.random.split(rng)
        obs, env_state = self._env.reset_env(k_reset, self._params)
        return obs, GymnaxState(env_state, k_run)

    def _advance(self, inner: GymnaxState, a: jax.Array):
        a = self._low + (a + 1.0) / 2.0 * (self._high - self._low)
        key, k_step = jax.random.split(inner.key)
        obs, env_state, reward, terminated, _ = self._env.step_env(k_step, inner.env_state, a, self._params)
        return obs, GymnaxState(env_state, key), reward, terminated

    @property
    def backend(self) -> str:
        return "jax"
