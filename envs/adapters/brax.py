"""Tennis as a single-agent Brax ``Env``: one policy drives both rackets.

``obs`` (48,): racket A's 24 observations, then B's; ``action`` (4,): A's (move, jump), then
B's; ``reward``: the sum of the two rackets' rewards, with each racket's in
``info["rewards"]`` (2,). ``done`` is the end of the rally. The time limit is left to Brax's
training wrappers (``episode_length``; 1000 matches the Udacity notebooks): they count steps,
flag truncation and reset. Brax's ``AutoResetWrapper`` restores each env's first state, so an
env replays its first serve; ``brax.training`` runs many envs, each with its own serve.
``brax.training.agents.ppo.train`` and ``sac.train`` accept it unchanged.
"""
from __future__ import annotations

import contextlib

import jax
import jax.numpy as jnp
import numpy as np

from envs.tennis import Env, State, Tennis

NEVER = 2**30  # Tennis's own time limit, out of the way of Brax's


class TennisJoint(Env):
    def __init__(self, ball_velocity_bug: bool = True):
        self._tennis = Tennis(ball_velocity_bug=ball_velocity_bug, max_steps=NEVER)

    def reset(self, rng: jax.Array) -> State:
        return self._joint(self._tennis.reset(rng))

    def step(self, state: State, action: jax.Array) -> State:
        fresh = self._tennis.init_state(state.pipeline_state)  # the counters Brax's wrappers keep instead
        inner = fresh.replace(obs=state.obs.reshape(2, -1))
        return self._joint(self._tennis.step(inner, jnp.reshape(action, (2, -1))), state)

    @staticmethod
    def _joint(s: State, previous: State | None = None) -> State:
        """The joint state of Tennis state ``s``, keeping what wrappers put in ``previous``."""
        info = {} if previous is None else dict(previous.info)
        info["rewards"] = s.reward
        return State(pipeline_state=s.pipeline_state, obs=s.obs.reshape(-1), reward=jnp.sum(s.reward), done=s.done,
                     metrics={} if previous is None else previous.metrics, info=info)

    @property
    def observation_size(self) -> int:
        return 2 * self._tennis.observation_size

    @property
    def action_size(self) -> int:
        return 2 * self._tennis.action_size

    @property
    def backend(self) -> str:
        return "jax"


@contextlib.contextmanager
def device_put_replicated_shim():
    """brax 0.14's trainers (``ppo.train``, ``sac.train``) call ``jax.device_put_replicated``,
    which JAX 0.10 removed. Inside this block it exists again, as it was: a copy of each leaf
    per device, stacked on a new leading axis sharded over the devices."""
    if hasattr(jax, "device_put_replicated"):
        yield
        return
    def replicated(x, devices):
        along = jax.sharding.NamedSharding(jax.sharding.Mesh(np.array(devices), ("devices",)),
                                           jax.sharding.PartitionSpec("devices"))
        return jax.tree.map(lambda a: jax.device_put(jnp.stack([jnp.asarray(a)] * len(devices)), along), x)

    jax.device_put_replicated = replicated
    try:
        yield
    finally:
        del jax.device_put_replicated
