"""Actor and critic MLPs (flax.linen).

Both take an optional normalisation after the first hidden layer. Inside, activations are
feature-major, (features, batch), for the speed of the weight gradients (``Dense``); inputs
and outputs are batch-major as usual. Batch norm keeps its
running statistics in a ``batch_stats`` collection that the training carry holds next to the
parameters, so the scan stays pure: updates run in training mode and return new statistics;
acting and targets use the running averages.
"""
from __future__ import annotations

from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp


def _fan_in_uniform(key, shape, dtype=jnp.float32):
    """The Udacity DDPG template's hidden init: U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    lim = 1.0 / jnp.sqrt(shape[0])
    return jax.random.uniform(key, shape, dtype, -lim, lim)


def _small_uniform(key, shape, dtype=jnp.float32):
    return jax.random.uniform(key, shape, dtype, -3e-3, 3e-3)


class Dense(nn.Module):
    """A dense layer on feature-major activations: x (in, B) -> kernel x + bias, (out, B).

    kernel is (out, in), as in ``torch.nn.Linear``. Laid out this way every product of the
    forward and backward pass is one XLA:CPU runs at full speed; the batch-major layer's
    weight gradient contracts over the batch as the major axis of both operands, which ran
    2-7x slower (benchmarks/results/train_throughput.json)."""

    features: int
    kernel_init: Callable = _fan_in_uniform

    @nn.compact
    def __call__(self, x):
        """x: (in, B), or a tuple of parts (in_i, B) that the layer reads as their concatenation."""
        parts = x if isinstance(x, tuple) else (x,)
        init = lambda key, shape: self.kernel_init(key, shape[::-1]).T  # the (in, out) init, transposed
        kernel = self.param("kernel", init, (self.features, sum(p.shape[0] for p in parts)))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        return (_product(kernel, *parts) if len(parts) > 1 else kernel @ x) + bias[:, None]


@jax.custom_vjp
def _product(kernel, *parts):
    """kernel @ concatenate(parts): the same product, with a backward pass that gives each
    part's gradient from its own kernel columns. Autodiff would form the gradient of the
    whole input and slice it, so the actor's step, which needs the critic's gradient for the
    2 action rows only, paid for all 26 (a slow, badly shaped product on XLA:CPU)."""
    return kernel @ jnp.concatenate(parts, 0)


def _product_fwd(kernel, *parts):
    x = jnp.concatenate(parts, 0)
    return kernel @ x, (kernel, x, tuple(p.shape[0] for p in parts))


def _product_bwd(res, g):
    kernel, x, sizes = res
    d_kernel = jax.vjp(lambda k: k @ x, kernel)[1](g)[0]  # what autodiff gives for the kernel
    starts = [sum(sizes[:i]) for i in range(len(sizes))]
    return (d_kernel, *(kernel[:, s:s + n].T @ g for s, n in zip(starts, sizes)))


_product.defvjp(_product_fwd, _product_bwd)


class _Trunk(nn.Module):
    hidden: Sequence[int]
    norm: str

    @nn.compact
    def __call__(self, x, train: bool):
        for i, width in enumerate(self.hidden):
            x = Dense(width)(x)
            if i == 0 and self.norm == "layer":
                x = nn.LayerNorm(reduction_axes=0, feature_axes=0)(x)
            elif i == 0 and self.norm == "batch":
                x = nn.BatchNorm(use_running_average=not train, momentum=0.9, axis=0)(x)
            x = nn.relu(x)
        return x


def _feature_major(x):
    """(..., F) -> (F, prod(...)), and the function that undoes it for an output."""
    lead = x.shape[:-1]
    return x.reshape(-1, x.shape[-1]).T, lambda y: y.T.reshape(*lead, y.shape[0])


class Actor(nn.Module):
    """obs (..., 24) -> action (..., 2) in [-1, 1]."""

    hidden: Sequence[int] = (64, 64)
    norm: str = "none"
    action_size: int = 2

    @nn.compact
    def __call__(self, obs, train: bool = False):
        x, back = _feature_major(obs)
        x = _Trunk(self.hidden, self.norm)(x, train)
        return back(jnp.tanh(Dense(self.action_size, kernel_init=_small_uniform)(x)))


class Critic(nn.Module):
    """(obs (..., 24), action (..., 2)) -> Q (...,)."""

    hidden: Sequence[int] = (64, 64)
    norm: str = "none"

    @nn.compact
    def __call__(self, obs, action, train: bool = False):
        x, back = _feature_major(obs)
        x = _Trunk(self.hidden, self.norm)((x, _feature_major(action)[0]), train)
        return back(Dense(1, kernel_init=_small_uniform)(x))[..., 0]
