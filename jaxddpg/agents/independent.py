"""Independent DDPG: one actor, one critic and one optimiser per agent, each learning from its
own observations, actions and rewards only, as if the other agents were part of the env.

It is shared DDPG's learner vmapped over a leading agents axis: the agents never share
parameters, gradients or statistics.
"""
from __future__ import annotations

import jax

from jaxddpg import replay
from jaxddpg.agents import ddpg
from jaxddpg.agents.base import Agent, Spec, make_agent, per_agent_policy
from jaxddpg.config import Config

# A joint batch, split so that agent i's learner sees column i of the per-agent fields.
_PER_AGENT = replay.Transitions(obs=1, action=1, reward=1, next_obs=1, terminated=None, truncated=None)


def make(c: Config, spec: Spec) -> Agent:
    actor = ddpg.networks(c, spec.action_size)[0]

    def init_learner(key):
        one = lambda k: ddpg.init_learner(k, c, spec.obs_size, spec.action_size)
        return jax.vmap(one)(jax.random.split(key, spec.num_agents))

    def update(learner, batch, key, hyper):
        one = lambda l, b: ddpg.update(l, b, hyper, c, spec.action_size)
        return jax.vmap(one, in_axes=(0, _PER_AGENT))(learner, batch)

    return make_agent(spec, c.noise, init_learner, update, policy=per_agent_policy(actor), actor_of=lambda l: l.actor,
                      export=lambda l: {"actor": l.actor, "critic": l.critic}, sample=replay.sample)
