"""Actor and critic MLPs (flax.linen).

Both take an optional normalisation after the first hidden layer. Batch norm keeps its
running statistics in a ``batch_stats`` collection that the training carry holds next to the
parameters, so the scan stays pure: updates run in training mode and return new statistics;
acting and targets use the running averages.
"""
from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


def _fan_in_uniform(key, shape, dtype=jnp.float32):
    """The Udacity DDPG template's hidden init: U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    lim = 1.0 / jnp.sqrt(shape[0])
    return jax.random.uniform(key, shape, dtype, -lim, lim)


def _small_uniform(key, shape, dtype=jnp.float32):
    return jax.random.uniform(key, shape, dtype, -3e-3, 3e-3)


class _Trunk(nn.Module):
    hidden: Sequence[int]
    norm: str

    @nn.compact
    def __call__(self, x, train: bool):
        for i, width in enumerate(self.hidden):
            x = nn.Dense(width, kernel_init=_fan_in_uniform)(x)
            if i == 0 and self.norm == "layer":
                x = nn.LayerNorm()(x)
            elif i == 0 and self.norm == "batch":
                x = nn.BatchNorm(use_running_average=not train, momentum=0.9)(x)
            x = nn.relu(x)
        return x


class Actor(nn.Module):
    """obs (..., 24) -> action (..., 2) in [-1, 1]."""

    hidden: Sequence[int] = (64, 64)
    norm: str = "none"
    action_size: int = 2

    @nn.compact
    def __call__(self, obs, train: bool = False):
        x = _Trunk(self.hidden, self.norm)(obs, train)
        return jnp.tanh(nn.Dense(self.action_size, kernel_init=_small_uniform)(x))


class Critic(nn.Module):
    """(obs (..., 24), action (..., 2)) -> Q (...,)."""

    hidden: Sequence[int] = (64, 64)
    norm: str = "none"

    @nn.compact
    def __call__(self, obs, action, train: bool = False):
        x = _Trunk(self.hidden, self.norm)(jnp.concatenate([obs, action], -1), train)
        return nn.Dense(1, kernel_init=_small_uniform)(x)[..., 0]
