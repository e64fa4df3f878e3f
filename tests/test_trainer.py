"""The DDPG pieces on their own, then the loop: seeds, chunks, compiling, CLI, learning."""
import json
import subprocess
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxddpg import noise, replay
from jaxddpg.config import Config
from jaxddpg.ddpg import Hyper, init_learner, soft_update, td_target, update
from jaxddpg.episodes import episodes, moving_average, solve_step, solved_episode
from jaxddpg.loop import make_chunks, make_train
from jaxddpg.runner import run

TINY = Config(total_steps=300, learning_starts=100, buffer_size=2048, batch_size=64, hidden=(16, 16), chunk_steps=100)


def _transitions(k, start=0):
    v = jnp.arange(start, start + k, dtype=jnp.float32)
    return replay.Transitions(
        obs=jnp.tile(v[:, None], (1, 24)), action=jnp.tile(v[:, None], (1, 2)), reward=v,
        next_obs=jnp.tile(v[:, None] + 0.5, (1, 24)), terminated=jnp.zeros(k), truncated=jnp.ones(k),
    )


def test_ring_buffer_wraps_around_and_samples_only_filled_slots():
    buf = replay.init(10)
    buf = replay.add(buf, _transitions(4))
    assert int(buf.size) == 4 and int(buf.insert) == 4
    drawn = replay.sample(buf, jax.random.PRNGKey(0), 1000)
    assert set(np.asarray(drawn.reward).tolist()) == {0.0, 1.0, 2.0, 3.0}  # never an empty slot
    chex.assert_trees_all_equal(drawn.next_obs[:, 0], drawn.reward + 0.5)  # rows stay together
    for start in (4, 8, 12):
        buf = replay.add(buf, _transitions(4, start))
    # 16 written into 10 slots: the oldest 6 were overwritten in place, modulo the capacity.
    assert int(buf.size) == 10 and int(buf.insert) == 16 % 10
    np.testing.assert_array_equal(buf.data.reward, [10, 11, 12, 13, 14, 15, 6, 7, 8, 9])
    np.testing.assert_array_equal(buf.data.truncated, 1.0)
    with pytest.raises(ValueError, match="capacity"):
        replay.add(buf, _transitions(11))


def test_ou_noise_reverts_to_the_mean_with_the_stationary_std():
    theta, sigma = 0.15, 0.2
    step = jax.jit(lambda x, k: noise.ou_step(x, k, theta, sigma))
    # Mean reversion: without the random kick, x shrinks by (1 - theta) each step.
    np.testing.assert_allclose(noise.ou_step(jnp.ones(3), jax.random.PRNGKey(0), theta, 0.0), 0.85)

    def run(x, k):
        return step(x, k), x

    _, xs = jax.lax.scan(run, jnp.zeros(4096), jax.random.split(jax.random.PRNGKey(1), 400))
    tail = np.asarray(xs[100:])  # past the transient
    exact = noise.stationary_std(theta, sigma)
    assert abs(tail.mean()) < 0.01
    assert tail.std() == pytest.approx(exact, rel=0.02)
    assert tail.std() == pytest.approx(sigma / np.sqrt(2 * theta), rel=0.06)
    lag1 = np.corrcoef(tail[:-1].ravel(), tail[1:].ravel())[0, 1]
    assert lag1 == pytest.approx(1 - theta, abs=0.02)  # temporally correlated, unlike Gaussian
    np.testing.assert_array_equal(noise.reset_where(jnp.ones((3, 2, 2)), jnp.array([0.0, 1.0, 0.0]))[:, 0, 0], [1, 0, 1])


def test_soft_update_arithmetic():
    target = {"w": jnp.array([0.0, 10.0])}
    online = {"w": jnp.array([1.0, 0.0])}
    np.testing.assert_allclose(soft_update(target, online, 0.01)["w"], [0.01, 9.9], rtol=1e-6)
    np.testing.assert_allclose(soft_update(target, online, 1.0)["w"], online["w"])


def test_td_target_masks_termination_but_bootstraps_through_truncation():
    r, q = jnp.array([0.1, 0.1, -0.01]), jnp.array([2.0, 2.0, 2.0])
    terminated = jnp.array([0.0, 1.0, 1.0])
    np.testing.assert_allclose(td_target(r, terminated, q, 0.99), [0.1 + 1.98, 0.1, -0.01], rtol=1e-6)
    # A time-limit transition (terminated 0, truncated 1) bootstraps like a mid-episode one.


def test_update_lowers_the_critic_loss_on_a_fixed_batch():
    c = Config(hidden=(32, 32))
    learner = init_learner(jax.random.PRNGKey(0), c)
    k = 256
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    batch = replay.Transitions(
        obs=jax.random.normal(keys[0], (k, 24)), action=jax.random.uniform(keys[1], (k, 2), minval=-1, maxval=1),
        reward=jax.random.choice(keys[2], jnp.array([0.0, 0.1, -0.01]), (k,)), next_obs=jax.random.normal(keys[0], (k, 24)) * 0.5,
        terminated=jnp.zeros(k), truncated=jnp.zeros(k),
    )
    step = jax.jit(lambda l: update(l, batch, Hyper.from_config(c), c))
    losses = []
    for _ in range(200):
        learner, m = step(learner)
        losses.append(float(m["critic_loss"]))
    assert losses[-1] < 0.5 * losses[0]


@pytest.mark.parametrize("norm", ["layer", "batch"])
def test_normalised_networks_train_and_stay_pure(norm):
    c = TINY.replace(norm=norm)
    carry, log = jax.jit(make_train(c))(jax.random.PRNGKey(0))
    assert np.all(np.isfinite(np.asarray(log.critic_loss)))
    if norm == "batch":  # running statistics live in the carry and are updated by training
        stats = carry.learner.critic["batch_stats"]
        assert float(jnp.abs(jax.tree.leaves(stats)[0]).sum()) > 0


def test_vmapped_seeds_differ_and_each_equals_its_own_run():
    train = make_train(TINY)
    keys = jax.random.split(jax.random.PRNGKey(7), 3)
    carry, log = jax.jit(jax.vmap(train))(keys)
    assert not np.allclose(log.critic_loss[0], log.critic_loss[1])
    assert not np.array_equal(carry.learner.actor["params"]["Dense_0"]["kernel"][0], carry.learner.actor["params"]["Dense_0"]["kernel"][2])
    single_carry, single_log = jax.jit(train)(keys[1])
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[1], log), single_log, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(log.done[1], single_log.done)


def test_chunked_run_equals_one_long_scan_and_compiles_once():
    chunks = make_chunks(TINY)
    traces = []

    def run(carry):
        traces.append(1)  # only while tracing
        return chunks.run(carry, None, 100)

    run = jax.jit(run)
    carry = chunks.init(jax.random.PRNGKey(3))
    logs = []
    for _ in range(3):
        carry, log = run(carry)
        logs.append(log)
    assert len(traces) == 1
    long_carry, long_log = jax.jit(make_train(TINY))(jax.random.PRNGKey(3))
    chunked = jax.tree.map(lambda *xs: jnp.concatenate(xs), *logs)
    chex.assert_trees_all_equal(chunked, long_log)
    chex.assert_trees_all_equal(carry.learner, long_carry.learner)


def test_episode_bookkeeping_matches_the_host_side_summary():
    c = TINY.replace(total_steps=2500, learning_starts=2500)  # random play: many short episodes
    carry, log = jax.jit(make_train(c))(jax.random.PRNGKey(0))
    scores, lengths = episodes(log.done, log.score, log.length)
    assert int(carry.episodes) == len(scores) >= 100
    np.testing.assert_allclose(log.avg100[-1], moving_average(scores)[-1], atol=1e-6)
    assert np.all(lengths >= 1) and np.all(scores >= 0)
    assert solved_episode(np.r_[np.zeros(50), np.full(100, 0.5)]) == 150
    assert solved_episode(np.full(99, 1.0)) is None  # needs a full 100-episode window
    two_envs = np.array([[0, 0], [1, 1], [0, 0], [0, 1]])  # episodes 1-2 end at step 2, 3 at step 4
    assert [solve_step(two_envs, e) for e in (1, 2, 3, None)] == [2, 2, 4, None]


@pytest.mark.parametrize(
    "change, field",
    [({"lr_actor": -1e-3}, "lr_actor"), ({"batch_size": 4096, "buffer_size": 1024}, "batch_size"),
     ({"norm": "group"}, "norm"), ({"noise": "pink"}, "noise"), ({"tau": 0.0}, "tau"),
     ({"hidden": (64, 0)}, "hidden"), ({"total_steps": 2.5}, "total_steps"), ({"gamma": 1.5}, "gamma")],
)
def test_bad_config_values_name_the_field(change, field):
    with pytest.raises(ValueError, match=rf"Config\.{field}="):
        Config(**change)


def test_train_cli_smoke_writes_every_file(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "jaxddpg.train", "--total-steps", "400", "--learning-starts", "200",
           "--buffer-size", "4096", "--batch-size", "64", "--chunk-steps", "200", "--hidden", "16", "16",
           "--no-progress", "--out", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    for name in ("results.json", "scores.csv", "scores.png", "actor.msgpack", "critic.msgpack"):
        assert (out / name).stat().st_size > 0, name
    results = json.loads((out / "results.json").read_text())
    for key in ("solved_episode", "episodes", "env_steps", "wall_seconds", "compile_seconds", "final_avg100", "max_avg100", "config", "seed"):
        assert key in results
    assert results["env_steps"] == 400 and results["config"]["hidden"] == [16, 16]
    rows = (out / "scores.csv").read_text().splitlines()
    assert rows[0] == "episode,score,avg100,length" and len(rows) == results["episodes"] + 1
    # The same --out again is refused: nothing a user saved is overwritten without --force.
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "--force" in again.stderr
    ev = subprocess.run([sys.executable, "-m", "jaxddpg.evaluate", "--run", str(out), "--episodes", "4"],
                        capture_output=True, text=True, timeout=300)
    assert ev.returncode == 0, ev.stderr
    assert (out / "match.gif").read_bytes()[:6] == b"GIF89a"
    assert json.loads((out / "evaluation.json").read_text())["episodes"] == 4


def test_default_config_learns_to_rally():
    """20k env steps (1k of them the random warm-up) of the default config, 2 seeds, one per
    CPU device.

    The random policy averages 0.0156 per episode in 15-20-step episodes (tests/test_env.py).
    A run that learned returns the ball: its last 100 episodes average several times that, in
    longer rallies, and its critic's Q-values have risen above zero.
    """
    c = Config(total_steps=20_000, buffer_size=20_000)
    r = run(c, jax.random.split(jax.random.PRNGKey(0), 2), progress=False, stop_when_solved=False)
    for i in range(2):
        scores, lens = episodes(r.log.done[i], r.log.score[i], r.log.length[i])
        q_end = float(r.log.q_mean[i][-1])
        print(f"seed {i}: last-100 average {scores[-100:].mean():.3f}, length {lens[-100:].mean():.1f}, final Q {q_end:.3f}")
        assert scores[-100:].mean() > 0.1
        assert lens[-100:].mean() > 30  # an untouched serve lasts 15 steps
        assert q_end > 0.05
