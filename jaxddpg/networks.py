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


class BatchRenorm(nn.Module):
    """Batch renormalisation (Ioffe 2017) of feature-major x (F, B), as CrossQ uses it.

    Training normalises by the batch's statistics, corrected towards the running ones by
    r = std_B / std_run (clipped to [1/R_MAX, R_MAX]) and d = (mean_B - mean_run) / std_run
    (clipped to [-D_MAX, D_MAX]) once ``warmup`` training calls have passed (plain batch norm
    before), and updates the running averages; evaluation uses the running averages."""

    momentum: float = 0.99
    warmup: int = 100_000
    epsilon: float = 1e-3

    @nn.compact
    def __call__(self, x, train: bool):
        f = x.shape[0]
        run_mean = self.variable("batch_stats", "mean", lambda: jnp.zeros(f))
        run_var = self.variable("batch_stats", "var", lambda: jnp.ones(f))
        calls = self.variable("batch_stats", "calls", lambda: jnp.int32(0))
        scale, bias = self.param("scale", nn.initializers.ones, (f,)), self.param("bias", nn.initializers.zeros, (f,))
        if train and not self.is_initializing():
            mean = jnp.mean(x, axis=1)
            var = jnp.maximum(jnp.mean(x * x, axis=1) - mean * mean, 0.0)  # as flax's BatchNorm computes it
            inv, run_inv = jax.lax.rsqrt(var + self.epsilon), jax.lax.rsqrt(run_var.value + self.epsilon)
            r = jax.lax.stop_gradient(jnp.clip(run_inv / inv, 1 / R_MAX, R_MAX))
            d = jax.lax.stop_gradient(jnp.clip((mean - run_mean.value) * run_inv, -D_MAX, D_MAX))
            warm = calls.value >= self.warmup
            y = (x - mean[:, None]) * inv[:, None]
            y = jnp.where(warm, y * r[:, None] + d[:, None], y)
            run_mean.value = self.momentum * run_mean.value + (1 - self.momentum) * mean
            run_var.value = self.momentum * run_var.value + (1 - self.momentum) * var
            calls.value = calls.value + 1
        else:
            y = (x - run_mean.value[:, None]) * jax.lax.rsqrt(run_var.value + self.epsilon)[:, None]
        return y * scale[:, None] + bias[:, None]


R_MAX, D_MAX = 3.0, 5.0  # the renorm clips of CrossQ's implementations


class _Trunk(nn.Module):
    """The hidden layers. norm "layer" or "batch": after the first layer's product; "renorm":
    batch renormalisation of the input and after every hidden layer's activation (CrossQ's
    placement, and its running-average momentum 0.99)."""

    hidden: Sequence[int]
    norm: str

    @nn.compact
    def __call__(self, x, train: bool):
        if self.norm == "renorm":  # per feature, so each input part on its own is the concatenation's
            x = tuple(BatchRenorm()(p, train) for p in x) if isinstance(x, tuple) else BatchRenorm()(x, train)
        for i, width in enumerate(self.hidden):
            x = Dense(width)(x)
            if i == 0 and self.norm == "layer":
                x = nn.LayerNorm(reduction_axes=0, feature_axes=0)(x)
            elif i == 0 and self.norm == "batch":
                x = nn.BatchNorm(use_running_average=not train, momentum=0.9, axis=0)(x)
            x = nn.relu(x)
            if self.norm == "renorm":
                x = BatchRenorm()(x, train)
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


class GaussianActor(Actor):
    """obs (..., O) -> (mean, log_std), each (..., A): the Gaussian whose sample's tanh is the
    action (SAC). log_std is squashed into [LOG_STD_MIN, LOG_STD_MAX], as in CleanRL's SAC,
    so an early step cannot make the policy a point or flat."""

    @nn.compact
    def __call__(self, obs, train: bool = False):
        x, back = _feature_major(obs)
        x = _Trunk(self.hidden, self.norm)(x, train)
        mean, log_std = jnp.split(back(Dense(2 * self.action_size, kernel_init=_small_uniform)(x)), 2, axis=-1)
        return mean, LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(log_std) + 1.0)


LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class Critic(nn.Module):
    """(obs (..., 24), action (..., 2)) -> Q (...,)."""

    hidden: Sequence[int] = (64, 64)
    norm: str = "none"

    @nn.compact
    def __call__(self, obs, action, train: bool = False):
        x, back = _feature_major(obs)
        x = _Trunk(self.hidden, self.norm)((x, _feature_major(action)[0]), train)
        return back(Dense(1, kernel_init=_small_uniform)(x))[..., 0]
