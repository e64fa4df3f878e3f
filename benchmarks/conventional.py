"""A conventional JAX DDPG, as CleanRL's ``ddpg_continuous_action_jax.py`` is built: the
baseline ``benchmarks.train_throughput`` times jaxddpg against.

A Python loop steps the env, keeps the replay buffer in numpy, samples a batch there and
calls a jitted update: flax ``nn.Dense`` MLPs, ``optax.adam``, soft target updates with
``optax.incremental_update``, the batch copied to the device every step. It trains shared
DDPG on the same JAX Tennis with the same sizes as ``jaxddpg.Config`` (batch, widths, gamma,
tau, learning rates, Gaussian exploration), without batch norm, as CleanRL's has none.
"""
from __future__ import annotations

import time

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from envs import make_vec_env
from jaxddpg.config import Config


class _Actor(nn.Module):
    hidden: tuple
    action_size: int

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return jnp.tanh(nn.Dense(self.action_size)(x))


class _Critic(nn.Module):
    hidden: tuple

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], -1)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(1)(x)[..., 0]


def steps_per_second(c: Config, steps: int, seed: int = 0) -> float:
    """Env steps/s of ``steps`` env steps, each followed by one update, after a warm-up
    that fills the buffer (and compiles) untimed."""
    env = make_vec_env(1)
    agents, obs_size, act_size = env.num_agents, env.observation_size, env.action_size
    actor, critic = _Actor(c.hidden, act_size), _Critic(c.hidden)
    key = jax.random.PRNGKey(seed)
    k_a, k_c, key = jax.random.split(key, 3)
    a_params = actor.init(k_a, jnp.zeros((1, obs_size)))
    q_params = critic.init(k_c, jnp.zeros((1, obs_size)), jnp.zeros((1, act_size)))
    a_opt, q_opt = optax.adam(c.lr_actor), optax.adam(c.lr_critic)
    state = (a_params, q_params, a_params, q_params, a_opt.init(a_params), q_opt.init(q_params))

    @jax.jit
    def update(state, obs, action, reward, next_obs, terminated):
        a_p, q_p, a_t, q_t, a_s, q_s = state
        next_q = critic.apply(q_t, next_obs, actor.apply(a_t, next_obs))
        y = reward + c.gamma * (1.0 - terminated) * next_q

        q_loss, q_grad = jax.value_and_grad(lambda p: jnp.mean((critic.apply(p, obs, action) - y) ** 2))(q_p)
        q_up, q_s = q_opt.update(q_grad, q_s)
        q_p = optax.apply_updates(q_p, q_up)
        a_loss, a_grad = jax.value_and_grad(lambda p: -jnp.mean(critic.apply(q_p, obs, actor.apply(p, obs))))(a_p)
        a_up, a_s = a_opt.update(a_grad, a_s)
        a_p = optax.apply_updates(a_p, a_up)
        soft = lambda t, o: optax.incremental_update(o, t, c.tau)
        return (a_p, q_p, soft(a_t, a_p), soft(q_t, q_p), a_s, q_s), q_loss

    @jax.jit
    def act(a_params, obs, key):
        action = actor.apply(a_params, obs)
        return jnp.clip(action + c.ou_sigma * jax.random.normal(key, action.shape), -1.0, 1.0)

    env_step, reset = jax.jit(env.step), jax.jit(env.reset)
    rows = c.buffer_size // agents
    buf = {"obs": np.zeros((rows, agents, obs_size), np.float32), "action": np.zeros((rows, agents, act_size), np.float32),
           "reward": np.zeros((rows, agents), np.float32), "next_obs": np.zeros((rows, agents, obs_size), np.float32),
           "terminated": np.zeros((rows,), np.float32)}
    rng = np.random.default_rng(seed)
    env_state = reset(key)
    warm_up = max(c.batch_size, 1_000)
    for t in range(warm_up + steps):
        if t == warm_up:
            start = time.perf_counter()
        key, k_act = jax.random.split(key)
        action = act(state[0], env_state.obs, k_act)
        nxt = env_step(env_state, action)
        i = t % rows
        buf["obs"][i], buf["action"][i] = np.asarray(env_state.obs[0]), np.asarray(action[0])
        buf["reward"][i], buf["next_obs"][i] = np.asarray(nxt.reward[0]), np.asarray(nxt.info["final_obs"][0])
        buf["terminated"][i] = float(nxt.info["terminated"][0])
        env_state = nxt
        flat = rng.integers(0, min(t + 1, rows) * agents, c.batch_size)  # (row, agent) pairs, as shared DDPG samples
        row, agent = flat // agents, flat % agents
        state, loss = update(state, buf["obs"][row, agent], buf["action"][row, agent], buf["reward"][row, agent],
                             buf["next_obs"][row, agent], buf["terminated"][row])
    jax.block_until_ready(loss)
    return steps / (time.perf_counter() - start)
