"""Exploration noise whose state lives in the agent's state (one per agent, per env).

Ornstein-Uhlenbeck as the write-up used it (unit time step): ``x <- x + theta * (mu - x) +
sigma * N(0, 1)``, with mu = 0. Its stationary std is ``sigma / sqrt(2 theta - theta^2)``
(about ``sigma / sqrt(2 theta)`` for small theta). The state is reset to 0 when an episode
ends, so every rally starts with fresh, uncorrelated noise.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


def ou_step(x: jax.Array, key: jax.Array, theta, sigma) -> jax.Array:
    """One OU step for a state x of any shape (e.g. (num_envs, 2 agents, 2 actions))."""
    return x - theta * x + sigma * jax.random.normal(key, x.shape, x.dtype)


def gaussian(x: jax.Array, key: jax.Array, theta, sigma) -> jax.Array:
    """Uncorrelated N(0, sigma^2) noise; same signature as ``ou_step`` (theta unused)."""
    del theta
    return sigma * jax.random.normal(key, x.shape, x.dtype)


def reset_where(x: jax.Array, done: jax.Array) -> jax.Array:
    """Zeroes the noise of envs whose episode ended; done: (num_envs,)."""
    return jnp.where(done.reshape(done.shape + (1,) * (x.ndim - done.ndim)) > 0, 0.0, x)


def scale(step, decay, floor) -> jax.Array:
    """Noise multiplier after ``step`` env steps: decay**step, never below floor."""
    return jnp.maximum(jnp.power(decay, step.astype(jnp.float32)), floor)


def stationary_std(theta: float, sigma: float) -> float:
    return sigma / (2.0 * theta - theta**2) ** 0.5


PROCESSES = {"ou": ou_step, "gaussian": gaussian}


@struct.dataclass
class Exploration:
    """noise: (num_envs, agents, action_size) the process's state; step: int32, actions taken
    (the decay's clock)."""

    noise: jax.Array
    step: jax.Array


def init(num_envs: int, agents: int, action_size: int) -> Exploration:
    return Exploration(noise=jnp.zeros((num_envs, agents, action_size), jnp.float32), step=jnp.int32(0))


def explore(e: Exploration, action: jax.Array, first: jax.Array, key: jax.Array, hyper, kind: str):
    """The noisy action, clipped to [-1, 1], and the advanced noise state.

    action: (num_envs, agents, action_size) the deterministic policy's; first: (num_envs,)
    True where the observation starts an episode, which restarts that env's noise from 0.
    hyper: reads ou_theta, ou_sigma, noise_decay and noise_min."""
    x = reset_where(e.noise, first)
    x = PROCESSES[kind](x, key, hyper.ou_theta, hyper.ou_sigma * scale(e.step, hyper.noise_decay, hyper.noise_min))
    return jnp.clip(action + x, -1.0, 1.0), Exploration(noise=x, step=e.step + 1)
