"""Tennis as a JaxMARL ``MultiAgentEnv``: per-agent dicts, jittable and vmappable, for
JaxMARL's algorithms (IPPO, MAPPO, ...). Needs the ``jaxmarl`` extra.

``reset(key) -> (obs, state)``; ``step(key, state, actions) -> (obs, state, rewards, dones,
infos)`` with agents ``player_0`` (racket A) and ``player_1`` (racket B): obs (24,) each,
actions (2,) each in [-1, 1], rewards each racket's own, ``dones`` per agent and
``"__all__"``. JaxMARL's ``step`` starts a fresh episode (a new serve) when one ends;
``infos`` hold ``returns`` (2,) of the episode so far and ``terminated``/``truncation``.
"""
from __future__ import annotations

import contextlib
import io

from envs.adapters import AGENTS, require

with contextlib.redirect_stdout(io.StringIO()):  # JaxMARL prints about its optional submodules
    require("jaxmarl", "jaxmarl")
    from jaxmarl.environments.multi_agent_env import MultiAgentEnv
    from jaxmarl.environments.spaces import Box

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from envs.tennis import MAX_STEPS, State, Tennis as _Tennis  # noqa: E402


class Tennis(MultiAgentEnv):
    def __init__(self, ball_velocity_bug: bool = True, max_steps: int = MAX_STEPS):
        super().__init__(num_agents=2)
        self._tennis = _Tennis(ball_velocity_bug=ball_velocity_bug, max_steps=max_steps)
        self.agents = list(AGENTS)
        obs, act = self._tennis.observation_size, self._tennis.action_size
        self.observation_spaces = {a: Box(-jnp.inf, jnp.inf, (obs,)) for a in AGENTS}
        self.action_spaces = {a: Box(-1.0, 1.0, (act,)) for a in AGENTS}

    def reset(self, key: jax.Array) -> tuple[dict, State]:
        state = self._tennis.reset(key)
        return self.get_obs(state), state

    def step_env(self, key: jax.Array, state: State, actions: dict):
        del key  # Tennis's dynamics are deterministic; a new serve comes from reset's key
        s = self._tennis.step(state, jnp.stack([actions[a] for a in AGENTS]))
        done = s.done > 0
        rewards = {a: s.reward[i] for i, a in enumerate(AGENTS)}
        dones = {a: done for a in AGENTS} | {"__all__": done}
        infos = {"returns": s.info["returns"], "terminated": s.info["terminated"], "truncation": s.info["truncation"]}
        return self.get_obs(s), s, rewards, dones, infos

    def get_obs(self, state: State) -> dict:
        return {a: state.obs[i] for i, a in enumerate(AGENTS)}

    @property
    def name(self) -> str:
        return "jaxddpg-tennis"

    @property
    def agent_classes(self) -> dict:
        return {"player": list(AGENTS)}
