"""Shared DDPG (Lillicrap et al. 2016), as in the write-up: one actor and one critic drive
every agent, each acting on its own observation, and learn from all agents' transitions.

The learner's functions are also the per-agent learner of ``ddpg-independent``.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxddpg import replay
from jaxddpg.agents.base import Agent, Spec, apply, ascend_actor, make_agent, q_stats, regress_critic, soft_update, td_target
from jaxddpg.networks import Actor, Critic

if TYPE_CHECKING:  # the config imports the agents' registry, not the other way round
    from jaxddpg.config import Config


@struct.dataclass
class Learner:
    """Flax variable dicts ({"params", and "batch_stats" with batch norm}) and Adam states."""

    actor: dict
    critic: dict
    actor_target: dict
    critic_target: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState


def networks(c: Config, action_size: int) -> tuple[Actor, Critic]:
    return Actor(hidden=c.hidden, norm=c.norm, action_size=action_size), Critic(hidden=c.hidden, norm=c.norm)


def init_learner(key: jax.Array, c: Config, obs_size: int, action_size: int, critic_inputs: tuple[int, int] | None = None) -> Learner:
    """critic_inputs: (obs, action) widths the critic reads (default: one agent's)."""
    actor, critic = networks(c, action_size)
    k_a, k_c = jax.random.split(key)
    c_obs, c_act = critic_inputs or (obs_size, action_size)
    a_vars = dict(actor.init(k_a, jnp.zeros((1, obs_size))))
    c_vars = dict(critic.init(k_c, jnp.zeros((1, c_obs)), jnp.zeros((1, c_act))))
    adam = optax.scale_by_adam()
    return Learner(a_vars, c_vars, a_vars, c_vars, adam.init(a_vars["params"]), adam.init(c_vars["params"]))


def update(learner: Learner, batch: replay.Transitions, hyper, c: Config, action_size: int, weight=None):
    """One critic then one actor update on single-agent transitions (obs (B, O)), then both
    soft target updates; ``weight`` (B,) scales each sample's critic loss (None: 1).
    Returns (learner, metrics, TD error (B,) of the critic before its step)."""
    actor, critic = networks(c, action_size)
    next_action, _ = apply(actor, learner.actor_target, batch.next_obs)
    next_q, _ = apply(critic, learner.critic_target, batch.next_obs, next_action)
    y = jax.lax.stop_gradient(td_target(batch.reward, batch.terminated, next_q, hyper.gamma))
    c_vars, critic_opt, c_loss, q = regress_critic(critic, learner.critic, learner.critic_opt, (batch.obs, batch.action), y, hyper,
                                                   weight)
    q_of = lambda a: apply(critic, c_vars, batch.obs, a)[0]
    a_vars, actor_opt, a_loss = ascend_actor(actor, learner.actor, learner.actor_opt, batch.obs, q_of, hyper)
    new = Learner(
        actor=a_vars,
        critic=c_vars,
        actor_target=soft_update(learner.actor_target, a_vars, hyper.tau),
        critic_target=soft_update(learner.critic_target, c_vars, hyper.tau),
        actor_opt=actor_opt,
        critic_opt=critic_opt,
    )
    return new, q_stats(c_loss, a_loss, q), q - y


def make(c: Config, spec: Spec) -> Agent:
    actor = networks(c, spec.action_size)[0]
    return make_agent(
        spec,
        init_learner=lambda key: init_learner(key, c, spec.obs_size, spec.action_size),
        update=lambda learner, batch, weight, key, hyper: update(learner, batch, hyper, c, spec.action_size, weight),
        policy=lambda actor_vars, obs: apply(actor, actor_vars, obs)[0],
        actor_of=lambda learner: learner.actor,
        export=lambda learner: {"actor": learner.actor, "critic": learner.critic},
        unit="agent",
        noise_kind=c.noise,
    )
