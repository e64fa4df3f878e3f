"""The DDPG learner: TD target, critic and actor updates, soft target updates.

Hyperparameters that change no array shape live in ``Hyper`` and are ordinary traced
scalars, so one compiled update serves a whole vmapped grid of learning rates, tau, gamma...
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxddpg.config import Config
from jaxddpg.networks import Actor, Critic
from jaxddpg.replay import Transitions


@struct.dataclass
class Hyper:
    """Traced (vmappable) hyperparameters, each a float32 scalar (or a (runs,) batch)."""

    gamma: jax.Array
    tau: jax.Array
    lr_actor: jax.Array
    lr_critic: jax.Array
    weight_decay: jax.Array
    grad_clip: jax.Array
    ou_theta: jax.Array
    ou_sigma: jax.Array
    noise_decay: jax.Array
    noise_min: jax.Array

    @classmethod
    def from_config(cls, c: Config) -> "Hyper":
        return cls(**{f: jnp.float32(getattr(c, f)) for f in cls.__dataclass_fields__})


@struct.dataclass
class Learner:
    """Flax variable dicts ({"params", and "batch_stats" with batch norm}) and Adam states."""

    actor: dict
    critic: dict
    actor_target: dict
    critic_target: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState


def networks(c: Config) -> tuple[Actor, Critic]:
    return Actor(hidden=c.hidden, norm=c.norm), Critic(hidden=c.hidden, norm=c.norm)


def init_learner(key: jax.Array, c: Config, obs_size: int = 24, action_size: int = 2) -> Learner:
    actor, critic = networks(c)
    k_a, k_c = jax.random.split(key)
    obs, act = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    a_vars = dict(actor.init(k_a, obs))
    c_vars = dict(critic.init(k_c, obs, act))
    adam = optax.scale_by_adam()
    return Learner(a_vars, c_vars, a_vars, c_vars, adam.init(a_vars["params"]), adam.init(c_vars["params"]))


def apply(module, variables: dict, *args, train: bool = False):
    """Runs a network; in training mode also returns its updated batch statistics."""
    if train and "batch_stats" in variables:
        out, updates = module.apply(variables, *args, train=True, mutable=["batch_stats"])
        return out, {**variables, **updates}
    return module.apply(variables, *args, train=train), variables


def td_target(reward, terminated, next_q, gamma):
    """y = r + gamma * (1 - terminated) * Q'(s', mu'(s')). Truncation still bootstraps."""
    return reward + gamma * (1.0 - terminated) * next_q


def soft_update(target, online, tau):
    """target <- tau * online + (1 - tau) * target, leaf by leaf."""
    return optax.incremental_update(online, target, tau)


def _adam_step(params, opt_state, grads, lr):
    updates, opt_state = optax.scale_by_adam().update(grads, opt_state, params)
    return optax.apply_updates(params, jax.tree.map(lambda u: -lr * u, updates)), opt_state


def update(learner: Learner, batch: Transitions, hyper: Hyper, c: Config):
    """One critic then one actor update on a minibatch, then both soft target updates.

    Returns (learner, metrics) with the critic and actor losses and Q statistics."""
    actor, critic = networks(c)
    next_action, _ = apply(actor, learner.actor_target, batch.next_obs)
    next_q, _ = apply(critic, learner.critic_target, batch.next_obs, next_action)
    y = jax.lax.stop_gradient(td_target(batch.reward, batch.terminated, next_q, hyper.gamma))

    def critic_loss(params):
        q, variables = apply(critic, {**learner.critic, "params": params}, batch.obs, batch.action, train=True)
        return jnp.mean((q - y) ** 2), (q, variables)

    (c_loss, (q, c_vars)), grads = jax.value_and_grad(critic_loss, has_aux=True)(learner.critic["params"])
    norm = optax.tree.norm(grads)
    shrink = jnp.where((hyper.grad_clip > 0) & (norm > hyper.grad_clip), hyper.grad_clip / norm, 1.0)
    grads = jax.tree.map(lambda g, p: g * shrink + hyper.weight_decay * p, grads, c_vars["params"])
    c_params, critic_opt = _adam_step(c_vars["params"], learner.critic_opt, grads, hyper.lr_critic)
    c_vars = {**c_vars, "params": c_params}

    def actor_loss(params):
        a, variables = apply(actor, {**learner.actor, "params": params}, batch.obs, train=True)
        q_pi, _ = apply(critic, c_vars, batch.obs, a)
        return -jnp.mean(q_pi), variables

    (a_loss, a_vars), grads = jax.value_and_grad(actor_loss, has_aux=True)(learner.actor["params"])
    a_params, actor_opt = _adam_step(a_vars["params"], learner.actor_opt, grads, hyper.lr_actor)
    a_vars = {**a_vars, "params": a_params}

    new = Learner(
        actor=a_vars,
        critic=c_vars,
        actor_target=soft_update(learner.actor_target, a_vars, hyper.tau),
        critic_target=soft_update(learner.critic_target, c_vars, hyper.tau),
        actor_opt=actor_opt,
        critic_opt=critic_opt,
    )
    metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "q_mean": jnp.mean(q), "q_max": jnp.max(q), "q_min": jnp.min(q)}
    return new, metrics


def act(learner: Learner, obs: jax.Array, c: Config) -> jax.Array:
    """The deterministic policy (running batch statistics): obs (..., 24) -> (..., 2)."""
    return apply(networks(c)[0], learner.actor, obs)[0]
