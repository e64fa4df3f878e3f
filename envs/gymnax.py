"""A single-agent gymnax env (``gymnax.make(name)``) through the multi-agent Env contract of
``envs.registry``, as one agent: ``obs`` (1, O), ``action`` (1, A), ``reward`` (1,).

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

from envs.tennis import Env, State


@struct.dataclass
class GymnaxState:
    env_state: object
    key: jax.Array


class Gymnax(Env):
    """One gymnax env as one agent."""

    num_agents = 1

    def __init__(self, name: str, max_steps: int | None = None):
        try:
            import gymnax
        except ImportError as e:
            raise ImportError(f"the gymnax/{name} env needs gymnax: pip install 'jaxddpg[gymnax]'") from e
        env, params = gymnax.make(name)
        max_steps = params.max_steps_in_episode if max_steps is None else max_steps
        if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        self.max_steps = max_steps
        self._env, self._params = env, params.replace(max_steps_in_episode=max_steps + 1)  # the adapter truncates
        space = env.action_space(params)
        self._low, self._high = jnp.asarray(space.low, jnp.float32), jnp.asarray(space.high, jnp.float32)
        self._action_size = int(space.shape[0])
        self._obs_size = int(env.observation_space(params).shape[0])

    def reset(self, rng: jax.Array) -> State:
        k_reset, k_run = jax.random.split(rng)
        obs, env_state = self._env.reset_env(k_reset, self._params)
        zero = jnp.float32(0.0)
        info = {"terminated": zero, "truncation": zero, "returns": jnp.zeros((1,), jnp.float32), "steps": jnp.int32(0)}
        return State(pipeline_state=GymnaxState(env_state, k_run), obs=obs.astype(jnp.float32)[None],
                     reward=jnp.zeros((1,), jnp.float32), done=zero, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (1, self.action_size):
            raise ValueError(f"action must have shape (1, {self.action_size}) per env, got {action.shape}")
        a = jnp.clip(jnp.where(jnp.isnan(action[0]), 0.0, action[0]), -1.0, 1.0)
        a = self._low + (a + 1.0) / 2.0 * (self._high - self._low)
        key, k_step = jax.random.split(state.pipeline_state.key)
        obs, env_state, reward, terminated, _ = self._env.step_env(k_step, state.pipeline_state.env_state, a, self._params)
        reward = jnp.reshape(reward, (1,)).astype(jnp.float32)
        steps = state.info["steps"] + 1
        terminated = terminated.astype(jnp.float32)
        truncation = (steps >= self.max_steps).astype(jnp.float32) * (1.0 - terminated)
        info = dict(state.info)
        info.update(terminated=terminated, truncation=truncation, returns=state.info["returns"] + reward, steps=steps)
        return state.replace(pipeline_state=GymnaxState(env_state, key), obs=obs.astype(jnp.float32)[None], reward=reward,
                             done=jnp.maximum(terminated, truncation), info=info)

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._action_size

    @property
    def backend(self) -> str:
        return "jax"
