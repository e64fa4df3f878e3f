"""What an algorithm is to the training loop, and the pieces the actor-critic learners share.

An algorithm is an ``Agent``: a record of pure functions closed over its static config.
``loop.py`` knows nothing else about it. The exploration noise lives in the agent's state,
since it is part of the algorithm.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxddpg import noise


class Spec(NamedTuple):
    """The shapes an agent is built for, read off the env."""

    num_agents: int
    obs_size: int
    action_size: int
    num_envs: int


class Agent(NamedTuple):
    """An algorithm as pure functions (``hyper`` is ``Config.hyper()``, traced):

    init(key) -> state;
    act(state, obs (E, N, O), first (E,), key, hyper, explore: bool) -> (action (E, N, A) in
      [-1, 1], state), where ``first`` marks observations that start an episode;
    unit: what it learns from, "agent" (one agent's transitions: obs (B, O)) or "row" (joint
      rows: obs (B, N, O)); the replay samples B of them (``jaxddpg.replay``);
    update(state, batch, weight, key, hyper) -> (state, metrics: dict of arrays, td_error (B,)):
      weight is None (uniform replay) or the (B,) importance weights of prioritised replay,
      which scale each sample's critic loss; td_error is the critic's error on each sample,
      which prioritised replay makes its new priority. A metric must read NaN or Inf when the
      update was not finite (the loop then keeps the state from before it and flags the run
      as diverged);
    export(state) -> {"actor": variables, "critic": variables}, what a run saves;
    policy(actor variables, obs (..., N, O)) -> action (..., N, A), deterministic, for playing
      a saved run.
    """

    init: Callable[[jax.Array], Any]
    act: Callable
    update: Callable
    unit: str
    export: Callable[[Any], dict]
    policy: Callable


@struct.dataclass
class AgentState:
    """learner: the algorithm's networks and optimiser states; exploration: its noise (None
    where it acts by sampling its policy)."""

    learner: Any
    exploration: noise.Exploration | None


def make_agent(spec: Spec, init_learner, update, policy, actor_of, export, unit: str, noise_kind: str | None = None,
               sample=None) -> Agent:
    """Assembles an Agent from a learner (init_learner(key), update(learner, batch, weight, key, hyper),
    actor_of(learner) -> actor variables, export) and a deterministic policy. Acting explores
    one of two ways: the policy's action plus exploration noise of ``noise_kind`` (the DDPG
    family), or ``sample(actor variables, obs, key) -> action``, a draw from a stochastic
    policy (SAC), with no noise state."""
    if (noise_kind is None) == (sample is None):
        raise ValueError("make_agent: give exactly one of noise_kind and sample")

    def init(key):
        e = None if sample else noise.init(spec.num_envs, spec.num_agents, spec.action_size)
        return AgentState(init_learner(key), e)

    def act(state, obs, first, key, hyper, explore: bool):
        actor = actor_of(state.learner)
        if not explore:
            return policy(actor, obs), state
        if sample:
            return sample(actor, obs, key), state
        action, e = noise.explore(state.exploration, policy(actor, obs), first, key, hyper, noise_kind)
        return action, state.replace(exploration=e)

    def learn(state, batch, weight, key, hyper):
        learner, metrics, td_error = update(state.learner, batch, weight, key, hyper)
        return state.replace(learner=learner), metrics, td_error

    return Agent(init=init, act=act, update=learn, unit=unit, export=lambda s: export(s.learner), policy=policy)


# --- pieces shared by the actor-critic learners ----------------------------------------------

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
    """target <- tau * online + (1 - tau) * target, leaf by leaf; a count (batch renorm's
    calls) is the online one's."""
    move = lambda t, o: tau * o + (1.0 - tau) * t if jnp.issubdtype(t.dtype, jnp.floating) else o
    return jax.tree.map(move, target, online)


def adam_step(params, opt_state, grads, lr, b1: float = 0.9):
    updates, opt_state = optax.scale_by_adam(b1=b1).update(grads, opt_state, params)
    return optax.apply_updates(params, jax.tree.map(lambda u: -lr * u, updates)), opt_state


def clip_and_decay(grads, params, hyper):
    """The critic's gradient: clipped to global norm ``grad_clip`` (0: off), plus L2 weight
    decay added as torch Adam's ``weight_decay`` does. Returns (gradient, its norm before)."""
    norm = optax.tree.norm(grads)
    shrink = jnp.where((hyper.grad_clip > 0) & (norm > hyper.grad_clip), hyper.grad_clip / norm, 1.0)
    return jax.tree.map(lambda g, p: g * shrink + hyper.weight_decay * p, grads, params), norm


def flag_nonfinite(loss, grad_norm):
    """The loss, or NaN where the gradient is not finite: the loop checks only the metrics
    for divergence (cheaper than every parameter), and finite parameters and gradients
    give finite Adam and soft updates."""
    return jnp.where(jnp.isfinite(grad_norm), loss, jnp.nan)


def regress_critic(critic, variables: dict, opt_state, inputs: tuple, y, hyper, weight=None):
    """One Adam step of a critic towards the TD target ``y`` on ``inputs``, each sample's
    squared error scaled by ``weight`` (B,) when given (prioritised replay's importance weights).

    Returns (variables, opt_state, loss, q), q (B,) from before the step (q - y: the TD error)."""

    def loss(params):
        q, new_vars = apply(critic, {**variables, "params": params}, *inputs, train=True)
        err = (q - y) ** 2
        return jnp.mean(err if weight is None else weight * err), (q, new_vars)

    (value, (q, new_vars)), grads = jax.value_and_grad(loss, has_aux=True)(variables["params"])
    grads, norm = clip_and_decay(grads, new_vars["params"], hyper)
    params, opt_state = adam_step(new_vars["params"], opt_state, grads, hyper.lr_critic)
    return {**new_vars, "params": params}, opt_state, flag_nonfinite(value, norm), q


def ascend_actor(actor, variables: dict, opt_state, obs, q_of_action, hyper, b1: float = 0.9):
    """One Adam step (first-moment decay ``b1``) of an actor up ``q_of_action(actor output)``
    averaged over the batch.

    Returns (variables, opt_state, loss)."""

    def loss(params):
        a, new_vars = apply(actor, {**variables, "params": params}, obs, train=True)
        return -jnp.mean(q_of_action(a)), new_vars

    (value, new_vars), grads = jax.value_and_grad(loss, has_aux=True)(variables["params"])
    params, opt_state = adam_step(new_vars["params"], opt_state, grads, hyper.lr_actor, b1)
    return {**new_vars, "params": params}, opt_state, flag_nonfinite(value, optax.tree.norm(grads))


def q_stats(critic_loss, actor_loss, q) -> dict:
    return {"critic_loss": critic_loss, "actor_loss": actor_loss, "q_mean": jnp.mean(q), "q_max": jnp.max(q),
            "q_min": jnp.min(q)}


def each(fn, *stacked):
    """``fn`` over the leading axis of ``stacked`` (per-agent learners, twin critics), as a loop.

    Not ``vmap``: vmapped matrix products become batched dot_generals, whose rounding on
    XLA:CPU changes with how many runs share a device; one by one, a run's numbers stay the
    same on every device layout (tests/test_agents.py checks it)."""
    return jax.lax.map(lambda args: fn(*args), stacked)


def per_agent_policy(policy):
    """The policy of stacked per-agent actors. ``policy(one actor's variables, obs (..., O),
    *args) -> action (..., A)`` becomes ``(actor variables with a leading agents axis, obs
    (..., N, O), *args with a leading agents axis) -> action (..., N, A)``, agent i acting
    with actor i (and args[...][i], such as its own key)."""

    def stacked(actor_vars, obs, *args):
        return jnp.moveaxis(each(policy, actor_vars, jnp.moveaxis(obs, -2, 0), *args), 0, -2)

    return stacked
