"""Independent DDPG: one actor, one critic and one optimiser per agent, each learning from its
own observations, actions and rewards only, as if the other agents were part of the env.

It is shared DDPG's learner over a leading agents axis: the agents never share parameters,
gradients or statistics. It samples joint rows; with prioritised replay a row's error is the
largest of the agents' critics' |TD error| on it.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from jaxddpg import replay
from jaxddpg.agents import ddpg
from jaxddpg.agents.base import Agent, Spec, apply, each, make_agent, per_agent_policy

if TYPE_CHECKING:  # the config imports the agents' registry, not the other way round
    from jaxddpg.config import Config


def make(c: Config, spec: Spec) -> Agent:
    actor = ddpg.networks(c, spec.action_size)[0]

    def init_learner(key):
        one = lambda k: ddpg.init_learner(k, c, spec.obs_size, spec.action_size)
        return jax.vmap(one)(jax.random.split(key, spec.num_agents))

    def update(learner, batch: replay.Transitions, weight, key, hyper):
        # agent i's learner sees column i of the per-agent fields, and the shared flags
        columns = [jnp.moveaxis(x, 1, 0) for x in (batch.obs, batch.action, batch.reward, batch.next_obs)]

        def one(l, obs, action, reward, next_obs):
            b = batch.replace(obs=obs, action=action, reward=reward, next_obs=next_obs)
            return ddpg.update(l, b, hyper, c, spec.action_size, weight)

        learner, metrics, td_error = each(one, learner, *columns)
        return learner, metrics, jnp.max(jnp.abs(td_error), axis=0)

    return make_agent(spec, init_learner, update, policy=per_agent_policy(lambda v, obs: apply(actor, v, obs)[0]),
                      actor_of=lambda l: l.actor, export=lambda l: {"actor": l.actor, "critic": l.critic}, unit="row",
                      noise_kind=c.noise)
