"""A single-agent Brax env (``brax.envs.get_environment(name, backend="mjx")``) through the
multi-agent Env contract of ``envs.registry``, as one agent: ``obs`` (1, O), ``action``
(1, A), ``reward`` (1,).

Brax's own envs, on its MuJoCo XLA backend (``mjx``: pure JAX, so it runs on CPU; brax's
``generalized``, ``positional`` and ``spring`` backends read MuJoCo fields that MuJoCo 4
removed). Brax's actions are already in [-1, 1] (each actuator's control range). Brax's
``done`` is a termination (inverted_double_pendulum: the tip fell below 1 m; reacher and
halfcheetah never terminate); the time limit is the adapter's, a truncation the learner
bootstraps through.
"""
from __future__ import annotations

import contextlib
import functools
import io
import warnings

import jax
import jax.numpy as jnp
from flax import struct

from envs.tennis import Env, State

BACKEND = "mjx"


@struct.dataclass
class BraxState:
    inner: object


@contextlib.contextmanager
def _mujoco_warnings_as_python_warnings():
    """MuJoCo's own warnings (brax's XMLs use deprecated attributes) go to Python's warnings
    while a model loads, instead of a MUJOCO_LOG.TXT written in the working directory."""
    import mujoco

    before = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: warnings.warn(f"MuJoCo: {message}", stacklevel=2))
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(before)


@functools.cache
def _load(name: str):
    """Brax's env ``name``, its reset and step jitted (so each is traced once per process,
    however many programs step it) and its observation size (Brax's ``observation_size``
    runs a reset eagerly each time it is read)."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            from brax import envs
    except ImportError as e:  # brax is a dependency; its MuJoCo may still be missing or broken
        raise ImportError(f"the brax/{name} env needs brax with mujoco-mjx: pip install brax ({e})") from e
    with _mujoco_warnings_as_python_warnings():
        env = envs.get_environment(name, backend=BACKEND)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    return env, reset, step, int(jax.eval_shape(reset, jax.random.PRNGKey(0)).obs.shape[-1])


class Brax(Env):
    """One Brax env as one agent, truncated after ``max_steps``."""

    num_agents = 1

    def __init__(self, name: str, max_steps: int):
        if not isinstance(max_steps, int) or isinstance(max_steps, bool) or max_steps < 1:
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        self.max_steps = max_steps
        self._env, self._reset, self._step, self._obs_size = _load(name)
        self._action_size = int(self._env.action_size)

    def reset(self, rng: jax.Array) -> State:
        inner = self._reset(rng)
        zero = jnp.float32(0.0)
        info = {"terminated": zero, "truncation": zero, "returns": jnp.zeros((1,), jnp.float32), "steps": jnp.int32(0)}
        return State(pipeline_state=BraxState(inner), obs=inner.obs.astype(jnp.float32)[None],
                     reward=jnp.zeros((1,), jnp.float32), done=zero, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (1, self.action_size):
            raise ValueError(f"action must have shape (1, {self.action_size}) per env, got {action.shape}")
        a = jnp.clip(jnp.where(jnp.isnan(action[0]), 0.0, action[0]), -1.0, 1.0)
        inner = self._step(state.pipeline_state.inner, a)
        reward = jnp.reshape(inner.reward, (1,)).astype(jnp.float32)
        steps = state.info["steps"] + 1
        terminated = inner.done.astype(jnp.float32)
        truncation = (steps >= self.max_steps).astype(jnp.float32) * (1.0 - terminated)
        info = dict(state.info)
        info.update(terminated=terminated, truncation=truncation, returns=state.info["returns"] + reward, steps=steps)
        return state.replace(pipeline_state=BraxState(inner), obs=inner.obs.astype(jnp.float32)[None], reward=reward,
                             done=jnp.maximum(terminated, truncation), info=info)

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._action_size

    @property
    def backend(self) -> str:
        return BACKEND
