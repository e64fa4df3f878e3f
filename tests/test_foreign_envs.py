"""Other projects' envs through the multi-agent Env contract (JaxMARL's MPE scenarios,
gymnax's Pendulum-v1 and Brax's MuJoCo envs as one agent, evojax's Slime Volleyball) and the registry's own options per
env. Every algorithm trains on MPE in tests/test_guarantees.py; here each one's training
program is traced on a one-agent and a three-agent env, and every env's with the default
algorithm."""
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import make_vec_env
from envs.brax import Brax
from envs.gymnax import Gymnax
from envs.mpe import MPE
from envs.slimevolley import SlimeVolley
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
    env = MPE("MPE_simple_spread_v3")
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


def test_simple_reference_moves_and_talks_and_an_mpe_of_unequal_actions_is_refused():
    env = registry.make("jaxmarl/MPE_simple_reference_v3")
    assert (env.num_agents, env.observation_size, env.action_size, env.max_steps) == (2, 21, 15, 25)
    assert ENVS["jaxmarl/MPE_simple_reference_v3"].num_agents == 2
    s = env.reset(jax.random.PRNGKey(0))
    talk = jnp.zeros((2, 15)).at[:, 5].set(1.0)  # channel 0 at its top, every force at its middle
    s = env.step(s, talk)
    assert s.obs.shape == (2, 21) and s.reward.shape == (2,) and np.all(np.asarray(s.reward) <= 0)
    assert np.all(np.asarray(s.pipeline_state.world.c)[:, 0] > np.asarray(s.pipeline_state.world.c)[:, 1])  # (a+1)/2: 1 > 0.5
    with pytest.raises(ValueError, match=r"jaxmarl/MPE_simple_speaker_listener_v4: its agents act with different sizes \[\(3,\), \(5,\)\]"):
        MPE("MPE_simple_speaker_listener_v4")


@pytest.mark.parametrize("name, sizes", [("MPE_simple_tag_v3", (16, 16, 16, 14)), ("MPE_simple_adversary_v3", (8, 10, 10))])
def test_competitive_mpe_pads_the_shorter_observations_and_scores_jaxmarls_teams_apart(name, sizes):
    env, task = registry.make(f"jaxmarl/{name}"), ENVS[f"jaxmarl/{name}"].task
    inner = env._env
    assert [list(agents) for _, agents in task.teams] == [[inner.agents.index(a) for a in side]
                                                          for side in (inner.adversaries, inner.good_agents)]
    s = env.reset(jax.random.PRNGKey(0))
    own, _ = inner.reset(jax.random.split(jax.random.PRNGKey(0))[0])
    assert s.obs.shape == (len(sizes), max(sizes))
    for i, (a, n) in enumerate(zip(inner.agents, sizes)):
        np.testing.assert_array_equal(np.asarray(s.obs[i, :n]), np.asarray(own[a]))
        assert np.all(np.asarray(s.obs[i, n:]) == 0)
    returns = np.array([[1.0, 2.0, 3.0, 10.0][:len(sizes)]])
    first = [returns[0, i] for i in task.teams[0][1]]
    assert float(task.episode_score(jnp.asarray(returns))[0]) == pytest.approx(np.mean(first))  # the first team's score
    assert {k: v.tolist() for k, v in task.team_scores(returns).items()} == {
        team: [float(np.mean(returns[0, list(agents)]))] for team, agents in task.teams}


def test_simple_tag_pays_every_chaser_for_a_catch_and_charges_the_runner():
    env = registry.make("jaxmarl/MPE_simple_tag_v3")
    s = env.reset(jax.random.PRNGKey(0))
    world = s.pipeline_state.world
    caught = world.replace(p_pos=world.p_pos.at[0].set(world.p_pos[3]))  # adversary_0 on the runner
    s = env.step(s.replace(pipeline_state=s.pipeline_state.replace(world=caught)), -jnp.ones((4, 5)))  # no forces
    np.testing.assert_array_equal(np.asarray(s.reward)[:3], 10.0)  # JaxMARL's shared chasers' reward
    assert float(s.reward[3]) <= -10.0


def test_actions_move_the_agents_the_way_jaxmarl_decodes_them():
    env = MPE("MPE_simple_spread_v3")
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


def _rollout(env, key, actions):
    """``env`` reset with ``key`` and stepped through ``actions`` ((T, 1, A)), in one program:
    the last state and every step's."""
    def step(state, a):
        state = env.step(state, a)
        return state, state

    return jax.jit(lambda k, a: jax.lax.scan(step, env.reset(k), a))(key, actions)


def test_brax_envs_are_one_agent_with_brax_rewards_terminations_and_the_adapters_time_limit():
    """Brax's reacher (never terminates: truncated at Gymnasium's 50 steps) and
    inverted_double_pendulum (terminates once the tip falls), stepped through the adapter
    with Brax's [-1, 1] actions passed through unscaled."""
    sizes = {name: (ENVS[name].num_agents, (e := registry.make(name)).observation_size, e.action_size, e.max_steps)
             for name in ("brax/reacher", "brax/inverted_double_pendulum", "brax/halfcheetah")}
    assert sizes == {"brax/reacher": (1, 11, 2, 50), "brax/inverted_double_pendulum": (1, 8, 1, 1000),
                     "brax/halfcheetah": (1, 17, 6, 1000)}
    assert ENVS["brax/reacher"].task.marks == (-3.75,) and ENVS["brax/inverted_double_pendulum"].task.target == 9100.0
    env = Brax("reacher", 50)
    actions = jax.random.uniform(jax.random.PRNGKey(0), (50, 1, 2), minval=-1.5, maxval=1.5)  # outside [-1, 1]: clipped
    s, steps = _rollout(env, jax.random.PRNGKey(0), actions)
    clipped = np.clip(np.asarray(actions[:, 0]), -1, 1)
    # Brax's reacher: minus the fingertip-to-target distance (the last 3 observations), minus |a|^2
    want = -np.linalg.norm(np.asarray(steps.obs[:, 0, -3:]), axis=-1) - np.sum(clipped ** 2, axis=-1)
    np.testing.assert_allclose(steps.reward[:, 0], want, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(steps.info["terminated"], 0)
    np.testing.assert_array_equal(steps.done, np.arange(50) == 49)
    assert float(s.info["truncation"]) == 1 and float(s.info["returns"][0]) == pytest.approx(float(np.sum(steps.reward)), rel=1e-5)
    with pytest.raises(ValueError, match=r"shape \(1, 2\)"):
        env.step(s, jnp.zeros((2, 2)))
    env = Brax("inverted_double_pendulum", 1000)
    _, steps = _rollout(env, jax.random.PRNGKey(1), jnp.ones((100, 1, 1)))  # full push one way: the poles fall
    done = np.flatnonzero(np.asarray(steps.done))
    assert done.size, "still up after 100 steps"
    t = done[0]
    assert float(steps.info["terminated"][t]) == 1 and float(steps.info["truncation"][t]) == 0
    assert float(steps.reward[t, 0]) < 0  # the falling step pays no alive bonus, only the penalties
    with pytest.raises(ValueError, match="max_steps must be a positive int"):
        Brax("reacher", 0)


def test_slimevolley_steps_as_evojaxs_own_task_and_scores_a_random_policy_as_slimevolleygym_does():
    """Against the built-in policy, step for step and bit for bit evojax's ``SlimeVolley``
    (test=True: a game ends when a side has lost 5 points), and a random policy's score over
    1000 games, slimevolleygym's random row: -4.866 +- 0.372 (its README; the two means'
    95% interval is about +-0.03)."""
    from evojax.task.slimevolley import SlimeVolley as Evojax

    env, theirs = SlimeVolley(1), Evojax(max_steps=3000, test=True)
    assert (env.num_agents, env.observation_size, env.action_size, env.max_steps) == (1, 12, 3, 3000)
    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    ours, state = jax.jit(jax.vmap(env.reset))(keys), theirs.reset(keys)
    step = jax.jit(jax.vmap(env.step))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (400, 8, 1, 3), minval=-1, maxval=1)
    for t in range(400):
        np.testing.assert_array_equal(ours.obs[:, 0], state.obs)
        ours, (state, reward, done) = step(ours, actions[t]), theirs.step(state, actions[t, :, 0])
        np.testing.assert_array_equal(ours.reward[:, 0], reward)
        np.testing.assert_array_equal(np.asarray(ours.done, bool), done)
        if done.any():
            break
    assert 0 < t < 399 and np.all(np.asarray(ours.info["terminated"])[done] == 1)
    assert np.all(np.abs(np.asarray(ours.info["returns"])[done, 0]) <= 5)

    def game(key):
        """One game of uniformly random buttons: (return, finished)."""
        k_reset, k_act = jax.random.split(key)

        def play(carry, k):
            s, over = carry
            s = jax.tree.map(lambda new, old: jnp.where(over, old, new), env.step(s, jax.random.uniform(k, (1, 3), minval=-1)), s)
            return (s, over | (s.done > 0)), None

        (s, over), _ = jax.lax.scan(play, (env.reset(k_reset), False), jax.random.split(k_act, env.max_steps))
        return s.info["returns"][0], over

    returns, over = jax.jit(jax.vmap(game))(jax.random.split(jax.random.PRNGKey(2), 1000))
    assert bool(over.all())
    assert float(returns.mean()) == pytest.approx(-4.866, abs=0.05) and float(returns.std()) == pytest.approx(0.372, abs=0.05)


def test_slimevolley_for_two_is_zero_sum_and_each_seat_sees_the_game_from_its_side():
    """With ``seats=2`` the left seat is the learner's agent 1: pressing the same buttons as
    the right seat, it moves as the right seat's mirror image, so each sees its own slime
    where the other sees its own; each point pays the winner what it takes from the loser;
    ``seat_builtin`` hands a seat to the built-in policy."""
    env = SlimeVolley(2)
    assert ENVS["evojax/slimevolley-2p"].task.teams == (("right", (0,)), ("left", (1,)))
    s, step = env.reset(jax.random.PRNGKey(0)), jax.jit(env.step)
    start = np.asarray(s.obs[:, :4])
    buttons = jax.random.uniform(jax.random.PRNGKey(1), (200, 1, 3), minval=-1, maxval=1)
    points = 0
    for t in range(200):
        s = step(s, jnp.tile(buttons[t], (2, 1)))
        np.testing.assert_allclose(s.obs[0, :4], s.obs[1, :4], atol=1e-5)  # own x, y, vx, vy
        assert float(s.reward.sum()) == 0.0
        points += int(s.reward[0] != 0)
    assert not np.allclose(np.asarray(s.obs[:, :4]), start) and points > 0
    assert float(s.info["returns"][0]) == -float(s.info["returns"][1])
    # the left seat handed to the built-in policy: the one-seat game, whatever agent 1 asks for
    alone, step_alone = SlimeVolley(1), jax.jit(SlimeVolley(1).step)
    a, s = alone.reset(jax.random.PRNGKey(5)), env.seat_builtin(env.reset(jax.random.PRNGKey(5)), jnp.array([False, True]))
    for t in range(200):
        a, s = step_alone(a, buttons[t]), step(s, jnp.concatenate([buttons[t], -buttons[t]]))
        np.testing.assert_array_equal(s.obs[0], a.obs[0])
        assert float(s.reward[0]) == float(a.reward[0])
    with pytest.raises(ValueError, match="seats must be 1"):
        SlimeVolley(3)


def test_a_missing_evojax_names_the_extra(monkeypatch):
    import sys

    for module in ("evojax", "evojax.task", "evojax.task.slimevolley"):  # as where it is not installed
        monkeypatch.setitem(sys.modules, module, None)
    with pytest.raises(ImportError, match=r"pip install 'jaxddpg\[evojax\]'"):
        registry.make("evojax/slimevolley")


PAIRS = [(algorithm, env) for algorithm in AGENTS for env in ("jaxmarl/MPE_simple_spread_v3", "gymnax/Pendulum-v1")]
PAIRS += [(TINY.algorithm, env) for env in ENVS if env not in ("tennis", "jaxmarl/MPE_simple_spread_v3", "gymnax/Pendulum-v1")]


@pytest.mark.parametrize("algorithm, env_name", PAIRS)
def test_every_algorithms_training_traces_on_one_and_three_agents_and_every_envs_with_the_default(algorithm, env_name):
    """The whole training program, traced (not compiled): every algorithm on one agent and on
    three, with other observation and action sizes than Tennis's, and every env with the
    default algorithm (an agent sees an env only through its sizes)."""
    c = TINY.for_algorithm(algorithm).replace(env=env_name)
    spec = registry.make(env_name)
    carry, log = jax.eval_shape(make_train(c), jax.random.PRNGKey(0))
    assert carry.replay.data.obs.shape[1:] == (spec.num_agents, spec.observation_size)
    assert log.score.shape == (c.total_steps, c.num_envs) and log.metrics["critic_loss"].shape[0] == c.total_steps


def test_a_competitive_runs_summary_scores_csv_and_aggregate_keep_each_teams_average(tmp_path):
    from types import SimpleNamespace

    from jaxddpg import report
    from jaxddpg.artifacts import write_scores_csv
    from jaxddpg.episodes import summarise

    task = dataclasses.replace(ENVS["jaxmarl/MPE_simple_tag_v3"].task, window=2)
    done = np.zeros((9, 1), bool)
    done[2::3] = True  # 3 episodes, (steps, envs)
    returns = np.zeros((9, 1, 4), np.float32)
    returns[2::3, 0] = [[10, 10, 10, -10], [0, 0, 0, -1], [20, 20, 20, -25]]  # the chasers share one reward
    log = SimpleNamespace(done=done, score=np.asarray(task.episode_score(jnp.asarray(returns))), length=np.full((9, 1), 3),
                          returns=returns, updated=np.zeros(9, bool), metrics={})
    summary, scores, lengths = summarise(log, task, 9, 1.0, 0.0, lambda s: s)
    np.testing.assert_array_equal(scores, [10, 0, 20])  # the episode score is the first team's
    assert (summary["final_avg100"], summary["final_avg100_adversaries"], summary["final_avg100_agents"]) == (10.0, 10.0, -13.0)
    assert (summary["max_avg100_adversaries"], summary["max_avg100_agents"]) == (10.0, -5.5)
    write_scores_csv(tmp_path / "scores.csv", scores, lengths, returns[done], task)
    rows = (tmp_path / "scores.csv").read_text().splitlines()
    assert rows[0] == "episode,score,avg100,score_max,score_mean,score_adversaries,score_agents,length"
    assert rows[3] == "3,20.0000,10.0000,20.0000,8.7500,20.0000,-25.0000,3"
    agg, = report.aggregate([dict(summary, setting="a", seed=i, diverged_step=None) for i in range(3)], ["setting"])
    assert agg["iqm_final_avg100_agents"] == -13.0 and agg["iqm_final_avg100_adversaries"] == 10.0
