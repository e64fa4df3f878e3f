"""CrossQ (Bhatt et al. 2024, "CrossQ: Batch Normalization in Deep Reinforcement Learning
for Greater Sample Efficiency and Simplicity"), shared like ``sac``: SAC without target
networks, whose critics and actor batch-renormalise their input and every hidden layer.

The critics take (s, a) and (s', a') in one batch in training mode, so the renorm
statistics cover both the states they are fitted on and the states they bootstrap from;
the target r + gamma * (min_k Q_k(s', a') - alpha * log pi(a'|s')) comes from that same pass,
without a gradient. The actor and the temperature step every ``policy_delay``-th update (the
paper: 3) on the critics' running statistics; Adam runs with the paper's first-moment decay
0.5. The network widths are the config's ``hidden`` for both (the paper: 256 for the actor,
2048 for the critics).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxddpg import replay
from jaxddpg.agents import sac
from jaxddpg.agents.base import (Agent, Spec, adam_step, apply, clip_and_decay, each, flag_nonfinite, make_agent,
                                 q_stats, td_target)
from jaxddpg.networks import Critic, GaussianActor

if TYPE_CHECKING:  # the config imports the agents' registry, not the other way round
    from jaxddpg.config import Config

POLICY_DELAY = 3
ADAM_B1 = 0.5


@struct.dataclass
class Learner:
    """actor, critic (twins stacked on a leading axis of 2): Flax variable dicts with their
    renorm statistics; log_alpha: as ``sac``'s; *_opt: Adam states; updates: int32, critic
    updates so far (the delay's clock)."""

    actor: dict
    critic: dict
    log_alpha: jax.Array
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    alpha_opt: optax.OptState
    updates: jax.Array


def networks(c: Config, action_size: int) -> tuple[GaussianActor, Critic]:
    return GaussianActor(hidden=c.hidden, norm="renorm", action_size=action_size), Critic(hidden=c.hidden, norm="renorm")


def fit_critics(critic: Critic, variables: dict, opt_state, batch: replay.Transitions, next_action, next_log_prob, alpha, hyper,
                weight=None):
    """One Adam step of the twin critics (variables stacked on a leading axis of 2) on the
    joint batch [(s, a); (s', a')] of 2B rows; each sample's squared error is scaled by
    ``weight`` (B,) when given. Returns (variables, opt_state, loss, q (2, B), y (B,))."""
    b = batch.obs.shape[0]
    obs, action = jnp.concatenate([batch.obs, batch.next_obs]), jnp.concatenate([batch.action, next_action])

    def loss(params):
        q_both, new_vars = each(lambda v: apply(critic, v, obs, action, train=True), {**variables, "params": params})
        q, next_q = q_both[:, :b], q_both[:, b:]
        y = jax.lax.stop_gradient(td_target(batch.reward, batch.terminated, next_q.min(0) - alpha * next_log_prob, hyper.gamma))
        err = jnp.mean((q - y) ** 2 if weight is None else weight * (q - y) ** 2, axis=1)
        return jnp.sum(err), (q, y, new_vars)

    (value, (q, y, new_vars)), grads = jax.value_and_grad(loss, has_aux=True)(variables["params"])
    grads, norm = clip_and_decay(grads, new_vars["params"], hyper)
    params, opt_state = adam_step(new_vars["params"], opt_state, grads, hyper.lr_critic, ADAM_B1)
    return {**new_vars, "params": params}, opt_state, flag_nonfinite(value / 2, norm), q, y


def make(c: Config, spec: Spec) -> Agent:
    actor, critic = networks(c, spec.action_size)
    a_size, delay = spec.action_size, c.policy_delay or POLICY_DELAY

    def init_learner(key):
        k_a, k_c = jax.random.split(key)
        a_vars = dict(actor.init(k_a, jnp.zeros((1, spec.obs_size))))
        init_critic = lambda k: dict(critic.init(k, jnp.zeros((1, spec.obs_size)), jnp.zeros((1, a_size))))
        c_vars = jax.vmap(init_critic)(jax.random.split(k_c, 2))
        adam = optax.scale_by_adam(b1=ADAM_B1)
        log_alpha = jnp.float32(0.0)
        return Learner(a_vars, c_vars, log_alpha, adam.init(a_vars["params"]), adam.init(c_vars["params"]),  # one step of both twins
                       optax.scale_by_adam().init(log_alpha), jnp.int32(0))

    def update(l: Learner, batch: replay.Transitions, weight, key, hyper):
        k_next, k_actor = jax.random.split(key)
        alpha = sac.temperature(l.log_alpha, hyper)
        next_action, next_log_prob = sac.draw(actor, l.actor, batch.next_obs, k_next)
        c_vars, critic_opt, c_loss, q, y = fit_critics(critic, l.critic, l.critic_opt, batch, next_action, next_log_prob, alpha, hyper,
                                                       weight)

        def actor_and_temperature(_):
            return sac.improve_policy(actor, critic, l, c_vars, k_actor, alpha, hyper, obs=batch.obs, actor_obs=batch.obs,
                                      with_action=lambda a: a, action_size=a_size, b1=ADAM_B1)[:5]

        def hold(_):
            return l.actor, l.actor_opt, l.log_alpha, l.alpha_opt, jnp.float32(0.0)

        delayed = l.updates % delay == delay - 1
        a_vars, actor_opt, log_alpha, alpha_opt, a_loss = jax.lax.cond(delayed, actor_and_temperature, hold, None)
        new = Learner(a_vars, c_vars, log_alpha, actor_opt, critic_opt, alpha_opt, l.updates + 1)
        metrics = q_stats(c_loss, a_loss, q[0]) | {"alpha": alpha}
        return new, metrics, jnp.max(jnp.abs(q - y), axis=0)

    return make_agent(spec, init_learner, update, policy=lambda v, obs: sac.greedy(actor, v, obs), actor_of=lambda l: l.actor,
                      export=lambda l: {"actor": l.actor, "critic": l.critic}, unit="agent",
                      sample=lambda v, obs, key: sac.draw(actor, v, obs, key)[0])
