"""Tennis through other libraries' interfaces, each checked by that library's own checker."""
import importlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import Tennis


def test_pettingzoo_parallel_env_passes_the_api_and_seed_tests():
    from pettingzoo.test import parallel_api_test, parallel_seed_test

    from envs.adapters import pettingzoo

    env = pettingzoo.parallel_env()
    parallel_api_test(env, num_cycles=300)
    parallel_seed_test(lambda: pettingzoo.parallel_env(max_steps=50), num_cycles=200)
    obs, infos = env.reset(seed=3)
    assert env.agents == ["player_0", "player_1"] and obs["player_0"].shape == (24,)
    with pytest.raises(ValueError, match="no action for"):
        env.step({"player_0": np.zeros(2)})


def test_gymnasium_joint_env_passes_check_env_and_is_registered():
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from envs.adapters.gymnasium import TennisJoint  # its import registers jaxddpg/Tennis-v0

    env = TennisJoint()
    check_env(env, skip_render_check=True)
    made = gymnasium.make("jaxddpg/Tennis-v0")
    obs, _ = made.reset(seed=0)
    assert obs.shape == (48,) and made.action_space.shape == (4,)
    # the joint view is Tennis: same serve, same step, the per-agent rewards summed
    direct, key = Tennis(), jax.random.split(jax.random.PRNGKey(0))[1]
    state = direct.reset(key)
    np.testing.assert_array_equal(env.reset(seed=0)[0], np.asarray(state.obs).reshape(-1))
    total, steps = 0.0, 0
    while True:
        action = np.tile([0.6, 0.0], 2).astype(np.float32)  # both run to the net
        obs, reward, terminated, truncated, info = env.step(action)
        state = direct.step(state, jnp.asarray(action).reshape(2, 2))
        np.testing.assert_array_equal(obs, np.asarray(state.obs).reshape(-1))
        assert reward == pytest.approx(float(state.reward.sum())) and info["rewards"].shape == (2,)
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            break
    assert info["udacity_score"] == pytest.approx(float(np.max(info["returns"]))) and terminated == bool(state.info["terminated"])


def test_gymnasium_vector_env_steps_all_envs_in_one_call_and_restarts_ended_ones():
    from envs.adapters.gymnasium import TennisVector

    env = TennisVector(6, max_steps=40)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (6, 48) and env.action_space.shape == (6, 4)
    ended = 0
    for _ in range(60):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs.shape == (6, 48) and reward.shape == (6,) and info["rewards"].shape == (6, 2)
        done = terminated | truncated
        np.testing.assert_array_equal(info["_final_obs"], done)
        ended += int(done.sum())
        if done.any():  # a new serve: the observation stack restarts from zeros
            assert np.all(obs[done][:, :16] == 0) and np.all(obs[done][:, 24:40] == 0)
    assert ended > 6  # with a 40-step limit every env ended at least once


def test_jaxmarl_view_rolls_out_under_jit_and_vmap():
    from envs.adapters.jaxmarl import Tennis as MarlTennis

    env = MarlTennis(max_steps=30)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)

    def rollout(key):
        obs, state = env.reset(key)

        def step(carry, k):
            obs, state = carry
            k_act, k_step = jax.random.split(k)
            acts = {a: jax.random.uniform(kk, (2,), minval=-1, maxval=1)
                    for a, kk in zip(env.agents, jax.random.split(k_act))}
            obs, state, rewards, dones, infos = env.step(k_step, state, acts)
            return (obs, state), (rewards["player_0"] + rewards["player_1"], dones["__all__"])

        return jax.lax.scan(step, (obs, state), jax.random.split(key, 80))[1]

    rewards, dones = jax.jit(jax.vmap(rollout))(keys)
    assert rewards.shape == dones.shape == (4, 80) and int(dones.sum()) >= 4  # 30-step limit: episodes end and restart
    assert env.observation_space("player_0").shape == (24,) and env.action_space("player_1").shape == (2,)


def test_brax_ppo_trains_through_the_joint_view():
    from brax.training.agents.ppo import train as ppo

    from envs.adapters.brax import TennisJoint, device_put_replicated_shim

    env = TennisJoint()
    assert env.observation_size == 48 and env.action_size == 4
    with device_put_replicated_shim():
        _, _, metrics = ppo.train(environment=env, num_timesteps=600, episode_length=100, num_envs=8, batch_size=8,
                                  num_minibatches=2, unroll_length=10, num_updates_per_batch=1, num_evals=2,
                                  num_eval_envs=4, seed=0)
    assert np.isfinite(float(metrics["eval/episode_reward"])) and metrics["eval/episode_reward"] > -1


def test_a_missing_library_names_the_extra_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pettingzoo", None)  # as if it were not installed
    monkeypatch.delitem(sys.modules, "envs.adapters.pettingzoo", raising=False)
    with pytest.raises(ImportError) as error:
        importlib.import_module("envs.adapters.pettingzoo")
    assert str(error.value) == "this adapter needs pettingzoo: pip install 'jaxddpg[pettingzoo]'"
