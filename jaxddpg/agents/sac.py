"""SAC (Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications"), shared like
``ddpg``: one tanh-Gaussian actor and twin critics drive every agent and learn from all
agents' transitions.

The critics regress to r + gamma * (min_k Q'_k(s', a') - alpha * log pi(a'|s')), a' drawn
from the current policy; the actor minimises alpha * log pi(a|s) - min_k Q_k(s, a) through
the reparameterised draw; the temperature alpha, from ``alpha_init``, follows its gradient
towards the target entropy -|A| (|A| the action dimensions of one agent). Acting draws from
the policy: there is no exploration noise. One step of each per update, the temperature's
at the critic's learning rate (as CleanRL's). With prioritised replay a sample's error is
the larger of the twin critics' |Q_k - y|, as in ``td3``.

The learner's functions are also the per-agent learner of ``masac``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxddpg import replay
from jaxddpg.agents.base import (Agent, Spec, adam_step, apply, ascend_actor, each, make_agent, q_stats, regress_critic, soft_update,
                                 td_target)
from jaxddpg.networks import Critic, GaussianActor

if TYPE_CHECKING:  # the config imports the agents' registry, not the other way round
    from jaxddpg.config import Config


@struct.dataclass
class Learner:
    """actor, critic (twins stacked on a leading axis of 2) and critic_target: Flax variable
    dicts; log_alpha: () log(alpha / alpha_init), the learned part of the temperature (so
    alpha_init is traced: its gradient is that of log alpha); *_opt: their Adam states."""

    actor: dict
    critic: dict
    critic_target: dict
    log_alpha: jax.Array
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState


def networks(c: Config, action_size: int) -> tuple[GaussianActor, Critic]:
    return GaussianActor(hidden=c.hidden, norm=c.norm, action_size=action_size), Critic(hidden=c.hidden, norm=c.norm)


def squash(out, eps):
    """The tanh-Gaussian draw u = mean + std * eps, a = tanh(u), and log pi(a) summed over the
    action's last axis (the Gaussian's density with tanh's change of variables, log(1 - tanh(u)^2)
    written stably as 2 (log 2 - u - softplus(-2u)))."""
    mean, log_std = out
    u = mean + jnp.exp(log_std) * eps
    log_prob = -0.5 * eps ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi) - 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.tanh(u), jnp.sum(log_prob, axis=-1)


def draw(actor: GaussianActor, actor_vars: dict, obs, key):
    """A sampled action (..., A) of the policy at obs (..., O), and its log-probability (...)."""
    out, _ = apply(actor, actor_vars, obs)
    return squash(out, jax.random.normal(key, out[0].shape))


def greedy(actor: GaussianActor, actor_vars: dict, obs):
    """The deterministic action tanh(mean), for evaluation and a saved policy."""
    return jnp.tanh(apply(actor, actor_vars, obs)[0][0])


def temperature(log_alpha, hyper):
    return hyper.alpha_init * jnp.exp(log_alpha)


def temperature_step(log_alpha, opt_state, log_prob, action_size: int, hyper):
    """One Adam step (the critic's learning rate, as CleanRL) of log_alpha down the loss
    -log_alpha * (log pi + target entropy), target entropy -|A|: alpha falls while the
    policy is wider than the target and rises once narrower. log_prob: (B,) of draws from
    the policy. Returns (log_alpha, opt_state, the gradient)."""
    grad = -jnp.mean(jax.lax.stop_gradient(log_prob) - action_size)
    log_alpha, opt_state = adam_step(log_alpha, opt_state, grad, hyper.lr_critic)
    return log_alpha, opt_state, grad


def improve_policy(actor, critic, l, critics: dict, key, alpha, hyper, *, obs, actor_obs, with_action, action_size: int,
                   b1: float = 0.9):
    """One Adam step of the actor down alpha log pi(a|s) - min_k Q_k(s, a) through the
    reparameterised draw (``critics``: the twins' variables, read on their running
    statistics), then the temperature's step on that draw's log-probability. ``l``: a learner
    with actor, actor_opt, log_alpha and alpha_opt; obs, actor_obs, with_action as for
    ``update``. Returns (actor variables, actor_opt, log_alpha, alpha_opt, actor loss, the
    temperature's gradient)."""
    eps = jax.random.normal(key, (actor_obs.shape[0], action_size))

    def soft_q(out):  # min_k Q_k(s, a) - alpha log pi(a|s), a the reparameterised draw
        a, log_prob = squash(out, eps)
        return each(lambda v: apply(critic, v, obs, with_action(a))[0], critics).min(0) - alpha * log_prob

    a_vars, actor_opt, a_loss = ascend_actor(actor, l.actor, l.actor_opt, actor_obs, soft_q, hyper, b1)
    log_prob = squash(apply(actor, l.actor, actor_obs)[0], eps)[1]  # the draw the actor's step was taken on
    log_alpha, alpha_opt, alpha_grad = temperature_step(l.log_alpha, l.alpha_opt, log_prob, action_size, hyper)
    return a_vars, actor_opt, log_alpha, alpha_opt, a_loss, alpha_grad


def init_learner(key: jax.Array, c: Config, obs_size: int, action_size: int, critic_inputs: tuple[int, int] | None = None) -> Learner:
    """critic_inputs: (obs, action) widths the critics read (default: one agent's)."""
    actor, critic = networks(c, action_size)
    k_a, k_c = jax.random.split(key)
    c_obs, c_act = critic_inputs or (obs_size, action_size)
    a_vars = dict(actor.init(k_a, jnp.zeros((1, obs_size))))
    c_vars = jax.vmap(lambda k: dict(critic.init(k, jnp.zeros((1, c_obs)), jnp.zeros((1, c_act)))))(jax.random.split(k_c, 2))
    adam = optax.scale_by_adam()
    log_alpha = jnp.float32(0.0)  # alpha starts at alpha_init
    return Learner(a_vars, c_vars, c_vars, log_alpha, adam.init(a_vars["params"]), jax.vmap(adam.init)(c_vars["params"]),
                   adam.init(log_alpha))


def update(l: Learner, c: Config, action_size: int, hyper, key, *, obs, action, reward, next_obs, terminated, actor_obs,
           next_action, next_log_prob, with_action: Callable, weight=None):
    """One critic, actor and temperature step of one learner, then the critics' soft target
    update. Shapes, with B samples:

    obs, action, next_obs: (B, ...) what the critics read at s (the stored action) and s';
    next_action (B, ...), next_log_prob (B,): the policy's draw at s' in the critics' action
    layout, and this learner's own log-probability of it; reward, terminated: (B,);
    actor_obs (B, O): what this learner's actor acts on; with_action(a (B, A)) -> the critics'
    action input with this learner's action replaced by ``a`` (shared SAC: ``a`` itself).

    Returns (learner, metrics, td_error (B,): the larger of the twins' |Q_k - y|)."""
    actor, critic = networks(c, action_size)
    alpha = temperature(l.log_alpha, hyper)
    next_q = each(lambda v: apply(critic, v, next_obs, next_action)[0], l.critic_target).min(0)
    y = jax.lax.stop_gradient(td_target(reward, terminated, next_q - alpha * next_log_prob, hyper.gamma))
    regress = lambda v, opt: regress_critic(critic, v, opt, (obs, action), y, hyper, weight)
    c_vars, critic_opt, c_loss, q = each(regress, l.critic, l.critic_opt)

    a_vars, actor_opt, log_alpha, alpha_opt, a_loss, alpha_grad = improve_policy(
        actor, critic, l, c_vars, key, alpha, hyper, obs=obs, actor_obs=actor_obs, with_action=with_action, action_size=action_size)
    new = Learner(actor=a_vars, critic=c_vars, critic_target=soft_update(l.critic_target, c_vars, hyper.tau), log_alpha=log_alpha,
                  actor_opt=actor_opt, critic_opt=critic_opt, alpha_opt=alpha_opt)
    metrics = q_stats(jnp.mean(c_loss), a_loss, q[0]) | {"alpha": jnp.where(jnp.isfinite(alpha_grad), alpha, jnp.nan)}
    return new, metrics, jnp.max(jnp.abs(q - y), axis=0)


def make(c: Config, spec: Spec) -> Agent:
    actor = networks(c, spec.action_size)[0]

    def learn(l: Learner, batch: replay.Transitions, weight, key, hyper):
        k_next, k_actor = jax.random.split(key)
        next_action, next_log_prob = draw(actor, l.actor, batch.next_obs, k_next)
        return update(l, c, spec.action_size, hyper, k_actor, obs=batch.obs, action=batch.action, reward=batch.reward,
                      next_obs=batch.next_obs, terminated=batch.terminated, actor_obs=batch.obs, next_action=next_action,
                      next_log_prob=next_log_prob, with_action=lambda a: a, weight=weight)

    return make_agent(spec, lambda key: init_learner(key, c, spec.obs_size, spec.action_size), learn,
                      policy=lambda v, obs: greedy(actor, v, obs), actor_of=lambda l: l.actor,
                      export=lambda l: {"actor": l.actor, "critic": l.critic}, unit="agent",
                      sample=lambda v, obs, key: draw(actor, v, obs, key)[0])
