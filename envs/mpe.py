"""JaxMARL's MPE scenarios (Lowe et al. 2017; continuous actions) through the multi-agent Env
contract of ``envs.registry``.

Cooperative: ``simple_spread``, three agents cover three landmarks without colliding;
``simple_reference``, two agents each guide the other to a landmark only it knows, over a
communication channel. Competitive (their tasks score the teams apart): ``simple_tag``, three
slow adversaries chase one fast agent; ``simple_adversary``, two agents cover the target
landmark while an adversary, who does not know which it is, tries to reach it too.
The adapter is thin: JaxMARL's own scenario (``jaxmarl.make``) steps the world; here its
per-agent dicts become (agents, ...) arrays, an agent whose observation is shorter than the
longest (simple_tag's runner, simple_adversary's adversary) gets zeros after its own, and an
action in [-1, 1]^A is mapped to JaxMARL's [0, 1]^A (the no-op, left, right, down and up
forces, then any communication channels) by (a + 1) / 2. Episodes are truncated after
``max_steps`` (25, JaxMARL's default) and never terminate, so the learner always
bootstraps. Needs the ``jaxmarl`` extra (``pip install "jaxddpg[jaxmarl]"``).
"""
from __future__ import annotations

import contextlib
import io

import jax
import jax.numpy as jnp
from flax import struct

from envs.tennis import Env, State, positive_steps


@struct.dataclass
class MPEState:
    world: object
    key: jax.Array


class MPE(Env):
    """JaxMARL's ``name`` (e.g. ``MPE_simple_spread_v3``), whose agents act with the same sizes
    (simple_spread: ``obs`` (3, 18), own velocity and position, landmarks and other agents
    relative to it; ``action`` (3, 5))."""

    def __init__(self, name: str, max_steps: int = 25):
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # JaxMARL prints about its optional submodules
                import jaxmarl
                from jaxmarl.environments.mpe.default_params import CONTINUOUS_ACT
        except ImportError as e:
            raise ImportError(f"the jaxmarl/{name} env needs JaxMARL: pip install 'jaxddpg[jaxmarl]'") from e
        self.max_steps = positive_steps(max_steps)
        # JaxMARL's own limit is set past ours: the adapter truncates.
        self._env = jaxmarl.make(name, action_type=CONTINUOUS_ACT, max_steps=max_steps + 1)
        self.num_agents = self._env.num_agents
        sizes = {self._env.action_space(a).shape for a in self._env.agents}
        if len(sizes) != 1:
            raise ValueError(f"jaxmarl/{name}: its agents act with different sizes {sorted(sizes)}")
        self._obs_sizes = [self._env.observation_space(a).shape[0] for a in self._env.agents]

    def _obs(self, obs: dict) -> jax.Array:
        """(agents, the longest observation), each agent's padded with zeros."""
        width = self.observation_size
        return jnp.stack([jnp.pad(obs[a], (0, width - n)) for a, n in zip(self._env.agents, self._obs_sizes)]).astype(jnp.float32)

    def reset(self, rng: jax.Array) -> State:
        k_reset, k_run = jax.random.split(rng)
        obs, world = self._env.reset(k_reset)
        zero = jnp.float32(0.0)
        info = {"terminated": zero, "truncation": zero, "returns": jnp.zeros((self.num_agents,), jnp.float32),
                "steps": jnp.int32(0)}
        return State(pipeline_state=MPEState(world, k_run), obs=self._obs(obs),
                     reward=jnp.zeros((self.num_agents,), jnp.float32), done=zero, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (self.num_agents, self.action_size):
            raise ValueError(f"action must have shape ({self.num_agents}, {self.action_size}) per env, got {action.shape}")
        action = (jnp.clip(jnp.where(jnp.isnan(action), 0.0, action), -1.0, 1.0) + 1.0) / 2.0
        key, k_step = jax.random.split(state.pipeline_state.key)
        actions = {a: action[i] for i, a in enumerate(self._env.agents)}
        obs, world, reward, _, _ = self._env.step_env(k_step, state.pipeline_state.world, actions)
        reward = jnp.stack([reward[a] for a in self._env.agents]).astype(jnp.float32)
        steps = state.info["steps"] + 1
        truncation = (steps >= self.max_steps).astype(jnp.float32)
        info = dict(state.info)
        info.update(terminated=jnp.float32(0.0), truncation=truncation, returns=state.info["returns"] + reward, steps=steps)
        return state.replace(pipeline_state=MPEState(world, key), obs=self._obs(obs), reward=reward, done=truncation, info=info)

    @property
    def observation_size(self) -> int:
        return max(self._obs_sizes)

    @property
    def action_size(self) -> int:
        return self._env.action_space(self._env.agents[0]).shape[0]

    @property
    def backend(self) -> str:
        return "jax"
