"""Other projects' envs through the multi-agent Env contract (JaxMARL's MPE simple_spread,
gymnax's Pendulum-v1 as one agent) and the registry's own options per env. Every algorithm
trains on MPE in tests/test_prioritized.py and tests/test_agents.py; here each one's
training step is traced on every env's shapes."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import make_vec_env
from envs.gymnax import Gymnax
from envs.mpe import SimpleSpread
from envs import registry
from envs.registry import ENVS
from jaxddpg.agents import AGENTS
from jaxddpg.config import Config
from jaxddpg.loop import make_train
from shared import TINY


def test_each_env_takes_its_own_options_and_an_old_name_names_its_new_one():
    assert registry.taking("ball_velocity_bug") == ("tennis",)
    assert registry.make("tennis", 50, ball_velocity_bug=False).max_steps == 50
    with pytest.raises(ValueError, match=r"env 'jaxmarl/MPE_simple_spread_v3' takes no option 'ball_velocity_bug' \(its options: none\)"):
        registry.make("jaxmarl/MPE_simple_spread_v3", ball_velocity_bug=True)
    for refuse in (lambda: registry.make("mpe-spread"), lambda: Config(env="mpe-spread")):
        with pytest.raises(ValueError, match="env 'mpe-spread' is now called 'jaxmarl/MPE_simple_spread_v3'"):
            refuse()


def test_the_adapter_follows_the_multi_agent_env_contract():
    env = SimpleSpread()
    assert (env.num_agents, env.observation_size, env.action_size, env.max_steps) == (3, 18, 5, 25)
    assert ENVS["jaxmarl/MPE_simple_spread_v3"].num_agents == 3 and ENVS["jaxmarl/MPE_simple_spread_v3"].task.target is None
    vec = make_vec_env(8, env)
    step = jax.jit(vec.step)
    state = vec.reset(jax.random.PRNGKey(0))
    assert state.obs.shape == (8, 3, 18) and state.obs.dtype == jnp.float32
    key = jax.random.PRNGKey(1)
    for t in range(25):
        key, sub = jax.random.split(key)
        before = state
        state = step(state, jax.random.uniform(sub, (8, 3, 5), minval=-1, maxval=1))
        assert state.reward.shape == (8, 3) and np.all(np.isfinite(np.asarray(state.reward)))
        assert np.all(np.asarray(state.reward) <= 0)  # distances and collisions only cost
    # every env truncates at its 25th step (a time limit, never a termination) and restarts
    assert np.all(np.asarray(state.done) == 1) and np.all(np.asarray(state.info["truncation"]) == 1)
    assert np.all(np.asarray(state.info["terminated"]) == 0) and np.all(np.asarray(state.info["steps"]) == 0)
    assert not np.allclose(state.obs, before.obs)  # new random positions
    with pytest.raises(ValueError, match=r"shape \(3, 5\)"):
        env.step(env.reset(jax.random.PRNGKey(0)), jnp.zeros((2, 5)))


def test_actions_move_the_agents_the_way_jaxmarl_decodes_them():
    env = SimpleSpread()
    s = env.reset(jax.random.PRNGKey(3))
    right = jnp.tile(jnp.array([-1.0, -1.0, 1.0, -1.0, -1.0]), (3, 1))  # (a+1)/2 = one-hot "right"
    moved = jax.jit(env.step)(s, right)
    vx = np.asarray(moved.obs[:, 0])  # own velocity x comes first in each observation
    assert np.all(vx > 0) and np.allclose(np.asarray(moved.obs[:, 1]), 0.0, atol=1e-6)


def test_pendulum_is_one_agent_whose_action_spans_the_torque_and_which_truncates():
    env = Gymnax("Pendulum-v1")
    assert (env.num_agents, env.observation_size, env.action_size, env.max_steps) == (1, 3, 1, 200)
    assert ENVS["gymnax/Pendulum-v1"].num_agents == 1 and ENVS["gymnax/Pendulum-v1"].task.marks == (-200.0,)
    s = env.reset(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    for a, torque in ((1.0, 2.0), (-1.0, -2.0), (0.0, 0.0)):  # [-1, 1] onto the Box [-2, 2]
        theta_dot = float(s.pipeline_state.env_state.theta_dot)
        moved = step(s, jnp.full((1, 1), a))
        # Gymnasium's Pendulum: theta_dot += (3 g / (2 l) sin(theta) + 3 / (m l^2) u) dt, then clipped to 8
        th = float(s.pipeline_state.env_state.theta)
        want = np.clip(theta_dot + (3 * 10.0 / 2 * np.sin(th) + 3.0 * torque) * 0.05, -8, 8)
        assert float(moved.pipeline_state.env_state.theta_dot) == pytest.approx(want, rel=1e-5, abs=1e-6)
    for _ in range(199):
        s = step(s, jnp.zeros((1, 1)))
        assert not s.done
    s = step(s, jnp.zeros((1, 1)))  # step 200: the time limit, a truncation
    assert float(s.done) == float(s.info["truncation"]) == 1 and float(s.info["terminated"]) == 0
    assert s.obs.shape == (1, 3) and s.reward.shape == (1,)
    with pytest.raises(ValueError, match=r"shape \(1, 1\)"):
        env.step(s, jnp.zeros((2, 1)))


@pytest.mark.parametrize("env_name", [name for name in ENVS if name != "tennis"])
@pytest.mark.parametrize("algorithm", list(AGENTS))
def test_every_algorithms_training_traces_on_every_envs_shapes(algorithm, env_name):
    """The whole training program, traced (not compiled) for each algorithm on each env: one
    agent or three, other observation and action sizes than Tennis's."""
    c = TINY.for_algorithm(algorithm).replace(env=env_name)
    spec = registry.make(env_name)
    carry, log = jax.eval_shape(make_train(c), jax.random.PRNGKey(0))
    assert carry.replay.data.obs.shape[1:] == (spec.num_agents, spec.observation_size)
    assert log.score.shape == (c.total_steps, c.num_envs) and log.metrics["critic_loss"].shape[0] == c.total_steps
