"""Tennis as Gymnasium envs: ``TennisJoint`` (one env, registered as ``jaxddpg/Tennis-v0``)
and ``TennisVector`` (N envs stepped in one jitted call). Needs the ``gymnasium`` extra.

Both are the joint view of ``envs.adapters.brax``: one policy for both rackets, observation
(48,) (racket A's 24 values, then B's), action (4,) in [-1, 1] (A's move and jump, then
B's), reward the sum over the rackets. ``terminated``: the ball is down or out;
``truncated``: the 1000-step limit of the Udacity notebooks (``max_steps``). ``info`` holds
``rewards`` (2,) this step per racket, ``returns`` (2,) the episode so far, and
``udacity_score``, the max of the two returns (the score the 0.5 solve line is about).
"""
from __future__ import annotations

import numpy as np

from envs.adapters import require

gym = require("gymnasium", "gymnasium")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from gymnasium import spaces  # noqa: E402

from envs.tennis import MAX_STEPS, Tennis  # noqa: E402
from envs.wrappers import make_vec_env  # noqa: E402

OBS = spaces.Box(-np.inf, np.inf, (48,), np.float32)
ACTION = spaces.Box(-1.0, 1.0, (4,), np.float32)


def _info(rewards, returns) -> dict:
    returns = np.asarray(returns, np.float32)
    return {"rewards": np.asarray(rewards, np.float32), "returns": returns, "udacity_score": returns.max(-1)}


class TennisJoint(gym.Env):
    """One Tennis env; ``reset(seed=s)`` draws its serve from ``PRNGKey(s)``."""

    metadata = {"render_modes": []}

    def __init__(self, ball_velocity_bug: bool = True, max_steps: int = MAX_STEPS):
        self._tennis = Tennis(ball_velocity_bug=ball_velocity_bug, max_steps=max_steps)
        self.observation_space, self.action_space = OBS, ACTION
        self._reset, self._step = jax.jit(self._tennis.reset), jax.jit(self._tennis.step)
        self._state, self._key = None, None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None or self._key is None:
            self._key = jax.random.PRNGKey(self.np_random.integers(2**31) if seed is None else seed)
        self._key, key = jax.random.split(self._key)
        self._state = self._reset(key)
        return np.asarray(self._state.obs).reshape(-1), _info(np.zeros(2), np.zeros(2))

    def step(self, action):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, np.float32)
        if action.shape != (4,):
            raise ValueError(f"action must have shape (4,) (A's move and jump, then B's), got {action.shape}")
        s = self._step(self._state, jnp.asarray(action).reshape(2, 2))
        self._state = s
        reward = np.asarray(s.reward)
        return (np.asarray(s.obs).reshape(-1), float(reward.sum()), bool(s.info["terminated"] > 0),
                bool(s.info["truncation"] > 0), _info(reward, s.info["returns"]))


class TennisVector(gym.vector.VectorEnv):
    """``num_envs`` Tennis envs stepped together under one ``jit(vmap)``. An env whose episode
    ends starts the next one (a fresh serve) in the same step (``AutoresetMode.SAME_STEP``):
    ``info["final_obs"]`` holds the ended episode's last observation (its entries masked by
    ``info["_final_obs"]``), and ``returns``/``udacity_score`` the ended episode's."""

    metadata = {"render_modes": [], "autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, ball_velocity_bug: bool = True, max_steps: int = MAX_STEPS):
        self._vec = make_vec_env(num_envs, Tennis(ball_velocity_bug=ball_velocity_bug, max_steps=max_steps))
        self.num_envs = num_envs
        self.single_observation_space, self.single_action_space = OBS, ACTION
        self.observation_space = gym.vector.utils.batch_space(OBS, num_envs)
        self.action_space = gym.vector.utils.batch_space(ACTION, num_envs)
        self._reset, self._step = jax.jit(self._vec.reset), jax.jit(self._vec.step)
        self._state = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        key = jax.random.PRNGKey(self.np_random.integers(2**31) if seed is None else seed)
        self._state = self._reset(key)
        n = self.num_envs
        return np.asarray(self._state.obs).reshape(n, -1), _info(np.zeros((n, 2)), np.zeros((n, 2)))

    def step(self, actions):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        actions = np.asarray(actions, np.float32)
        if actions.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4), got {actions.shape}")
        s = self._step(self._state, jnp.asarray(actions).reshape(self.num_envs, 2, 2))
        self._state = s
        n, done = self.num_envs, np.asarray(s.done) > 0
        reward = np.asarray(s.reward)
        info = _info(reward, s.info["final_returns"])
        info |= {"final_obs": np.asarray(s.info["final_obs"]).reshape(n, -1), "_final_obs": done}
        return (np.asarray(s.obs).reshape(n, -1), reward.sum(-1), np.asarray(s.info["terminated"]) > 0,
                np.asarray(s.info["truncation"]) > 0, info)


def register() -> None:
    """``gymnasium.make("jaxddpg/Tennis-v0")``: the adapter's own import calls this."""
    if "jaxddpg/Tennis-v0" not in gym.registry:
        gym.register("jaxddpg/Tennis-v0", entry_point="envs.adapters.gymnasium:TennisJoint", max_episode_steps=None)


register()
