"""A single-agent Brax env (``brax.envs.get_environment(name, backend="mjx")``) as one agent
(``envs.one_agent``).

Brax's own envs, on its MuJoCo XLA backend (``mjx``: pure JAX, so it runs on CPU; brax's
``generalized``, ``positional`` and ``spring`` backends read MuJoCo fields that MuJoCo 4
removed). Brax's actions are already in [-1, 1] (each actuator's control range). Brax's
``done`` is a termination: inverted_double_pendulum's tip fell below 1 m; reacher and
halfcheetah never terminate.
"""
from __future__ import annotations

import contextlib
import functools
import io
import warnings

import jax

from envs.one_agent import OneAgent
from envs.tennis import positive_steps

BACKEND = "mjx"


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


class Brax(OneAgent):
    """One Brax env as one agent, truncated after ``max_steps``."""

    def __init__(self, name: str, max_steps: int):
        self.max_steps = positive_steps(max_steps)
        self._env, self._reset, self._step, self._obs_size = _load(name)
        self._action_size = int(self._env.action_size)

    def _start(self, rng: jax.Array):
        inner = self._reset(rng)
        return inner.obs, inner

    def _advance(self, inner, a: jax.Array):
        inner = self._step(inner, a)
        return inner.obs, inner, inner.reward, inner.done

    @property
    def backend(self) -> str:
        return BACKEND
