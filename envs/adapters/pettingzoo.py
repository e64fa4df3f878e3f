"""Tennis as a PettingZoo ``ParallelEnv``: ``parallel_env(**tennis_kwargs)``. Needs the
``pettingzoo`` extra.

Agents ``player_0`` (racket A) and ``player_1`` (racket B) each observe their own 24 values
(``Box(-inf, inf, (24,))``) and act with (move, jump) in ``Box(-1, 1, (2,))``; each gets its
own reward. Both terminate when the ball is down or out and are truncated together at the
time limit (1000 steps, ``max_steps``), after which ``agents`` is empty until ``reset``.
``infos`` carry each agent's ``return`` so far and the ``udacity_score`` (the max over both).
"""
from __future__ import annotations

import functools

import numpy as np

from envs.adapters import AGENTS, require

require("pettingzoo", "pettingzoo")
require("gymnasium", "gymnasium")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from gymnasium import spaces  # noqa: E402
from pettingzoo import ParallelEnv  # noqa: E402

from envs.tennis import MAX_STEPS, Tennis  # noqa: E402


def parallel_env(**tennis_kwargs) -> "TennisParallel":
    """``envs.Tennis(**tennis_kwargs)`` (``ball_velocity_bug``, ``max_steps``) as a ParallelEnv."""
    return TennisParallel(**tennis_kwargs)


class TennisParallel(ParallelEnv):
    metadata = {"name": "jaxddpg_tennis_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, ball_velocity_bug: bool = True, max_steps: int = MAX_STEPS):
        self._tennis = Tennis(ball_velocity_bug=ball_velocity_bug, max_steps=max_steps)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self.render_mode = None
        self._reset, self._step = jax.jit(self._tennis.reset), jax.jit(self._tennis.step)
        self._state, self._rng = None, np.random.default_rng()

    @functools.lru_cache(maxsize=None)  # the same space object every call, as PettingZoo expects
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (self._tennis.observation_size,), np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, (self._tennis.action_size,), np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._state = self._reset(jax.random.PRNGKey(self._rng.integers(2**31)))
        self.agents = list(self.possible_agents)
        obs = np.asarray(self._state.obs)
        return {a: obs[i] for i, a in enumerate(AGENTS)}, {a: {"return": 0.0, "udacity_score": 0.0} for a in AGENTS}

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError("the episode has ended (or reset() was never called): call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for {missing}; every live agent acts each step")
        action = np.stack([np.asarray(actions[a], np.float32).reshape(-1) for a in AGENTS])
        if action.shape != (2, self._tennis.action_size):
            raise ValueError(f"each action must have {self._tennis.action_size} entries (move, jump), got {action.shape[1:]}")
        s = self._step(self._state, jnp.asarray(action))
        self._state = s
        obs, reward, returns = np.asarray(s.obs), np.asarray(s.reward), np.asarray(s.info["returns"])
        terminated, truncated = bool(s.info["terminated"] > 0), bool(s.info["truncation"] > 0)
        score = float(returns.max())
        out = ({a: obs[i] for i, a in enumerate(AGENTS)}, {a: float(reward[i]) for i, a in enumerate(AGENTS)},
               {a: terminated for a in AGENTS}, {a: truncated for a in AGENTS},
               {a: {"return": float(returns[i]), "udacity_score": score} for i, a in enumerate(AGENTS)})
        if terminated or truncated:
            self.agents = []
        return out
