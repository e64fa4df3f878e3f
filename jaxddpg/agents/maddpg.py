"""MADDPG (Lowe et al. 2017): decentralised actors, centralised critics.

Agent i's actor acts on its own observation; its critic Q_i reads every agent's observation
and action of the same env step (a joint replay row). The TD target takes the next actions
from all agents' target actors; actor i ascends Q_i with its own action replaced by its
policy's and the other agents' actions as stored. With prioritised replay a row's error is
the largest of the agents' critics' |TD error| on it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxddpg import replay
from jaxddpg.agents import ddpg
from jaxddpg.agents.base import (Agent, Spec, apply, ascend_actor, each, make_agent, per_agent_policy, q_stats, regress_critic,
                                 soft_update, td_target)

if TYPE_CHECKING:  # the config imports the agents' registry, not the other way round
    from jaxddpg.config import Config


def make(c: Config, spec: Spec) -> Agent:
    n, obs_size, action_size = spec.num_agents, spec.obs_size, spec.action_size
    actor, critic = ddpg.networks(c, action_size)
    policy = per_agent_policy(lambda v, obs: apply(actor, v, obs)[0])

    def init_learner(key):
        one = lambda k: ddpg.init_learner(k, c, obs_size, action_size, critic_inputs=(n * obs_size, n * action_size))
        return jax.vmap(one)(jax.random.split(key, n))

    def update(learner: ddpg.Learner, batch: replay.Transitions, weight, key, hyper):
        joint = lambda x: x.reshape(x.shape[0], -1)  # (B, N, k) -> (B, N * k)
        obs, next_obs = joint(batch.obs), joint(batch.next_obs)
        next_action = joint(policy(learner.actor_target, batch.next_obs))

        def one(i, l: ddpg.Learner):
            next_q, _ = apply(critic, l.critic_target, next_obs, next_action)
            y = jax.lax.stop_gradient(td_target(batch.reward[:, i], batch.terminated, next_q, hyper.gamma))
            c_vars, critic_opt, c_loss, q = regress_critic(critic, l.critic, l.critic_opt, (obs, joint(batch.action)), y, hyper,
                                                           weight)
            mine = (jnp.arange(n) == i)[None, :, None]

            def q_of(a):  # a: (B, A), agent i's action from its current policy
                return apply(critic, c_vars, obs, joint(jnp.where(mine, a[:, None], batch.action)))[0]

            a_vars, actor_opt, a_loss = ascend_actor(actor, l.actor, l.actor_opt, batch.obs[:, i], q_of, hyper)
            new = ddpg.Learner(actor=a_vars, critic=c_vars, actor_target=soft_update(l.actor_target, a_vars, hyper.tau),
                               critic_target=soft_update(l.critic_target, c_vars, hyper.tau), actor_opt=actor_opt,
                               critic_opt=critic_opt)
            return new, q_stats(c_loss, a_loss, q), q - y

        learner, metrics, td_error = each(one, jnp.arange(n), learner)
        return learner, metrics, jnp.max(jnp.abs(td_error), axis=0)

    return make_agent(spec, init_learner, update, policy=policy, actor_of=lambda l: l.actor,
                      export=lambda l: {"actor": l.actor, "critic": l.critic}, unit="row", noise_kind=c.noise)
