"""MASAC: SAC with decentralised actors and centralised critics, as MADDPG is to DDPG.

Agent i has its own tanh-Gaussian actor on its own observation, its own temperature, and
twin critics that read every agent's observation and action of the same env step (a joint
replay row). The TD target takes the next actions from every agent's current policy, and
subtracts agent i's own alpha * log pi; actor i's draw replaces its own action in the
stored joint action. With prioritised replay a row's error is the largest over agents.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxddpg import replay
from jaxddpg.agents import sac
from jaxddpg.agents.base import Agent, Spec, each, make_agent, per_agent_policy

if TYPE_CHECKING:  # the config imports the agents' registry, not the other way round
    from jaxddpg.config import Config


def make(c: Config, spec: Spec) -> Agent:
    n, obs_size, action_size = spec.num_agents, spec.obs_size, spec.action_size
    actor = sac.networks(c, action_size)[0]
    draw = lambda v, obs, key: sac.draw(actor, v, obs, key)

    def init_learner(key):
        one = lambda k: sac.init_learner(k, c, obs_size, action_size, critic_inputs=(n * obs_size, n * action_size))
        return jax.vmap(one)(jax.random.split(key, n))

    def update(learner: sac.Learner, batch: replay.Transitions, weight, key, hyper):
        joint = lambda x: x.reshape(x.shape[0], -1)  # (B, N, k) -> (B, N * k)
        k_next, k_agents = jax.random.split(key)
        next_action, next_log_prob = each(draw, learner.actor, jnp.moveaxis(batch.next_obs, 1, 0), jax.random.split(k_next, n))
        next_action = joint(jnp.moveaxis(next_action, 0, 1))  # (N, B, A) -> (B, N * A)

        def one(i, l: sac.Learner, k):
            mine = (jnp.arange(n) == i)[None, :, None]
            return sac.update(l, c, action_size, hyper, k, obs=joint(batch.obs), action=joint(batch.action), reward=batch.reward[:, i],
                              next_obs=joint(batch.next_obs), terminated=batch.terminated, actor_obs=batch.obs[:, i],
                              next_action=next_action, next_log_prob=next_log_prob[i],
                              with_action=lambda a: joint(jnp.where(mine, a[:, None], batch.action)), weight=weight)

        learner, metrics, td_error = each(one, jnp.arange(n), learner, jax.random.split(k_agents, n))
        return learner, metrics, jnp.max(td_error, axis=0)

    return make_agent(spec, init_learner, update, policy=per_agent_policy(lambda v, obs: sac.greedy(actor, v, obs)),
                      actor_of=lambda l: l.actor, export=lambda l: {"actor": l.actor, "critic": l.critic}, unit="row",
                      sample=lambda v, obs, key: per_agent_policy(lambda *a: draw(*a)[0])(v, obs, jax.random.split(key, n)))
