"""TD3 (Fujimoto et al. 2018), shared like ``ddpg``: DDPG plus twin critics whose minimum
makes the TD target, target policy smoothing (clipped Gaussian noise on the target action),
and actor and target updates delayed to every ``policy_delay``-th critic update.

With prioritised replay a sample's error is the larger of the twin critics' |Q_k - y|, as in
Fujimoto et al. 2020 (LAP): a transition either critic fits badly is replayed more.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
from flax import struct

from jaxddpg import replay
from jaxddpg.agents import ddpg
from jaxddpg.agents.base import Agent, Spec, apply, ascend_actor, each, make_agent, q_stats, regress_critic, soft_update, td_target

if TYPE_CHECKING:  # the config imports the agents' registry, not the other way round
    from jaxddpg.config import Config


@struct.dataclass
class Learner:
    """nets: DDPG's learner with the critics' variables and Adam states stacked on a leading
    axis of 2; updates: int32, critic updates so far (the delay's clock)."""

    nets: ddpg.Learner
    updates: jax.Array


POLICY_DELAY = 2  # Fujimoto et al. 2018


def make(c: Config, spec: Spec) -> Agent:
    actor, critic = ddpg.networks(c, spec.action_size)
    delay = c.policy_delay or POLICY_DELAY

    def init_learner(key):
        k_one, k_twins = jax.random.split(key)
        one = ddpg.init_learner(k_one, c, spec.obs_size, spec.action_size)
        twins = jax.vmap(lambda k: ddpg.init_learner(k, c, spec.obs_size, spec.action_size))(jax.random.split(k_twins, 2))
        nets = one.replace(critic=twins.critic, critic_target=twins.critic, critic_opt=twins.critic_opt)
        return Learner(nets=nets, updates=jnp.int32(0))

    def update(learner: Learner, batch: replay.Transitions, weight, key, hyper):
        l = learner.nets
        next_action, _ = apply(actor, l.actor_target, batch.next_obs)
        smooth = jnp.clip(hyper.target_noise * jax.random.normal(key, next_action.shape), -hyper.target_noise_clip,
                          hyper.target_noise_clip)
        next_action = jnp.clip(next_action + smooth, -1.0, 1.0)
        next_q = each(lambda v: apply(critic, v, batch.next_obs, next_action)[0], l.critic_target).min(0)
        y = jax.lax.stop_gradient(td_target(batch.reward, batch.terminated, next_q, hyper.gamma))
        regress = lambda v, opt: regress_critic(critic, v, opt, (batch.obs, batch.action), y, hyper, weight)
        c_vars, critic_opt, c_loss, q = each(regress, l.critic, l.critic_opt)

        def actor_and_targets(_):
            first = jax.tree.map(lambda x: x[0], c_vars)
            q_of = lambda a: apply(critic, first, batch.obs, a)[0]
            a_vars, actor_opt, a_loss = ascend_actor(actor, l.actor, l.actor_opt, batch.obs, q_of, hyper)
            return (a_vars, actor_opt, soft_update(l.actor_target, a_vars, hyper.tau),
                    soft_update(l.critic_target, c_vars, hyper.tau), a_loss)

        def hold(_):
            return l.actor, l.actor_opt, l.actor_target, l.critic_target, jnp.float32(0.0)

        delayed = learner.updates % delay == delay - 1  # after the d-th critic update
        a_vars, actor_opt, actor_target, critic_target, a_loss = jax.lax.cond(delayed, actor_and_targets, hold, None)
        nets = ddpg.Learner(actor=a_vars, critic=c_vars, actor_target=actor_target, critic_target=critic_target,
                            actor_opt=actor_opt, critic_opt=critic_opt)
        td_error = jnp.max(jnp.abs(q - y), axis=0)
        return Learner(nets=nets, updates=learner.updates + 1), q_stats(jnp.mean(c_loss), a_loss, q[0]), td_error

    return make_agent(spec, init_learner, update, policy=lambda v, obs: apply(actor, v, obs)[0],
                      actor_of=lambda l: l.nets.actor, export=lambda l: {"actor": l.nets.actor, "critic": l.nets.critic},
                      unit="agent", noise_kind=c.noise)
