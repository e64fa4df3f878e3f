"""Auto-reset with a fresh serve, and a batch of envs.

Brax's ``AutoResetWrapper`` restores the episode's *first* state, so every episode of an env
would replay the same serve; here each reset draws a new one from a key carried in
``state.info["rng"]``.  The real last observation of the finished episode is kept in
``info["final_obs"]`` so a learner can bootstrap through a time-limit truncation.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.tennis import Env, State, Tennis, Wrapper, VmapWrapper


class AutoReset(Wrapper):
    """Starts a new random episode (for Tennis, a new serve) whenever an episode ends.

    After a step with ``done == 1``: ``obs``, ``pipeline_state``, ``info["returns"]`` and
    ``info["steps"]`` belong to the new episode; ``reward``, ``done``, ``info["terminated"]`` and
    ``info["truncation"]`` describe the finished transition; ``info["final_obs"]`` (agents,
    obs_size), ``info["final_returns"]`` (agents,) and ``info["final_steps"]`` hold the finished episode's
    last observation, return and length (on steps that end nothing they equal the live ones).
    """

    def reset(self, rng: jax.Array) -> State:
        rng, sub = jax.random.split(rng)
        state = self.env.reset(sub)
        return self._with_finals(state, state, rng)

    def step(self, state: State, action: jax.Array) -> State:
        rng, sub = jax.random.split(state.info["rng"])
        stepped = self.env.step(state, action)
        fresh = self.env.reset(sub)
        if hasattr(self.env, "carry_over"):  # what of a finished episode the next one inherits
            fresh = self.env.carry_over(stepped, fresh)
        done = stepped.done > 0
        pick = lambda new, old: jnp.where(done, new, old)
        info = dict(stepped.info)
        for key in ("returns", "steps"):
            info[key] = pick(fresh.info[key], stepped.info[key])
        restarted = stepped.replace(
            pipeline_state=jax.tree.map(pick, fresh.pipeline_state, stepped.pipeline_state),
            obs=pick(fresh.obs, stepped.obs),
            info=info,
        )
        return self._with_finals(restarted, stepped, rng)

    @staticmethod
    def _with_finals(state: State, finished: State, rng: jax.Array) -> State:
        info = dict(state.info)
        info.update(
            rng=rng,
            final_obs=finished.obs,
            final_returns=finished.info["returns"],
            final_steps=finished.info["steps"],
        )
        return state.replace(info=info)


def make_vec_env(num_envs: int, env: Env | None = None, **tennis_kwargs) -> Env:
    """``num_envs`` auto-resetting copies of ``env`` (default ``Tennis(**tennis_kwargs)``)
    stepped as one: obs (num_envs, agents, obs_size).

    ``reset(key)`` splits one key into ``num_envs``; ``step(state, action)`` takes actions of
    shape (num_envs, agents, action_size).
    """
    if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
    if env is not None and tennis_kwargs:
        raise ValueError(f"Tennis options {sorted(tennis_kwargs)} given with an env")
    return VmapWrapper(AutoReset(env if env is not None else Tennis(**tennis_kwargs)), batch_size=num_envs)
