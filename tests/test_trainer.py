"""The shared pieces on their own (replay, noise, targets), then the loop: seeds, chunks,
compiling, CLI, learning."""
import json
import subprocess
import sys

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxddpg import noise, replay
from jaxddpg import train as train_cli
from jaxddpg.config import Config
from jaxddpg.agents import ddpg
from jaxddpg.agents.base import soft_update, td_target
from jaxddpg.episodes import episodes, moving_average, solve_step, solved_episode
from jaxddpg.loop import make_train
from jaxddpg.runner import run
from shared import TINY, refused


def _rows(k, start=0, agents=2):
    v = jnp.arange(start, start + k, dtype=jnp.float32)
    per_agent = v[:, None] + jnp.arange(agents) / 10  # agent j of row v holds v + j/10
    return replay.Transitions(
        obs=jnp.tile(per_agent[..., None], (1, 1, 24)), action=jnp.tile(per_agent[..., None], (1, 1, 2)), reward=per_agent,
        next_obs=jnp.tile(per_agent[..., None] + 0.5, (1, 1, 24)), terminated=jnp.zeros(k), truncated=jnp.ones(k),
    )


def test_ring_buffer_wraps_around_and_samples_only_filled_slots():
    buf = replay.init(10, 2, 24, 2, "row")
    buf = replay.add(buf, _rows(4))
    assert int(buf.size) == 4 and int(buf.insert) == 4
    drawn = replay.sample(buf, jax.random.PRNGKey(0), 1000)
    assert drawn.obs.shape == (1000, 2, 24) and drawn.terminated.shape == (1000,)
    assert set(np.asarray(drawn.reward[:, 0]).tolist()) == {0.0, 1.0, 2.0, 3.0}  # never an empty slot
    chex.assert_trees_all_equal(drawn.next_obs[:, :, 0], drawn.reward + 0.5)  # rows stay together
    chex.assert_trees_all_equal(drawn.reward[:, 1], drawn.reward[:, 0] + 0.1)  # and so do the agents of a row
    flat = replay.sample(replay.add(replay.init(10, 2, 24, 2, "agent"), _rows(4)), jax.random.PRNGKey(1), 4000)
    assert flat.obs.shape == (4000, 24) and flat.action.shape == (4000, 2)
    values = np.round(np.asarray(flat.reward, np.float64), 3)
    assert set(values.tolist()) == {0.0, 0.1, 1.0, 1.1, 2.0, 2.1, 3.0, 3.1}  # both agents of every filled row
    np.testing.assert_allclose(flat.obs[:, 0], flat.reward)
    alone = replay.sample(replay.add(replay.init(10, 1, 24, 2, "agent"), _rows(4, agents=1)), jax.random.PRNGKey(2), 8)
    assert alone.obs.shape == (8, 24) and alone.reward.shape == (8,)  # one agent: still its transitions, not rows
    for start in (4, 8, 12):
        buf = replay.add(buf, _rows(4, start))
    # 16 rows written into 10 slots: the oldest 6 were overwritten in place, modulo the capacity.
    assert int(buf.size) == 10 and int(buf.insert) == 16 % 10
    np.testing.assert_array_equal(buf.data.reward[:, 0], [10, 11, 12, 13, 14, 15, 6, 7, 8, 9])
    np.testing.assert_array_equal(buf.data.truncated, 1.0)
    with pytest.raises(ValueError, match="capacity"):
        replay.add(buf, _rows(11))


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
    learner = ddpg.init_learner(jax.random.PRNGKey(0), c, 24, 2)
    k = 256
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    batch = replay.Transitions(
        obs=jax.random.normal(keys[0], (k, 24)), action=jax.random.uniform(keys[1], (k, 2), minval=-1, maxval=1),
        reward=jax.random.choice(keys[2], jnp.array([0.0, 0.1, -0.01]), (k,)), next_obs=jax.random.normal(keys[0], (k, 24)) * 0.5,
        terminated=jnp.zeros(k), truncated=jnp.zeros(k),
    )
    step = jax.jit(lambda l: ddpg.update(l, batch, c.hyper(), c, 2)[:2])
    losses = []
    for _ in range(200):
        learner, m = step(learner)
        losses.append(float(m["critic_loss"]))
    assert losses[-1] < 0.5 * losses[0]


@pytest.mark.parametrize("norm", ["layer", "batch"])
def test_normalised_networks_train_and_stay_pure(norm):
    c = TINY.replace(norm=norm)
    carry, log = jax.jit(make_train(c))(jax.random.PRNGKey(0))
    assert np.all(np.isfinite(np.asarray(log.metrics["critic_loss"])))
    if norm == "batch":  # running statistics live in the carry and are updated by training
        stats = carry.agent.learner.critic["batch_stats"]
        assert float(jnp.abs(jax.tree.leaves(stats)[0]).sum()) > 0


def test_vmapped_seeds_differ_and_each_equals_its_own_run():
    train = make_train(TINY)
    keys = jax.random.split(jax.random.PRNGKey(7), 3)
    carry, log = jax.jit(jax.vmap(train))(keys)
    assert not np.allclose(log.metrics["critic_loss"][0], log.metrics["critic_loss"][1])
    kernel = carry.agent.learner.actor["params"]["Dense_0"]["kernel"]
    assert not np.array_equal(kernel[0], kernel[2])
    single_carry, single_log = jax.jit(train)(keys[1], TINY.hyper())  # hyper as an argument: the tau test's program
    chex.assert_trees_all_close(jax.tree.map(lambda x: x[1], log), single_log, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(log.done[1], single_log.done)


def test_the_runner_vmaps_a_devices_runs_as_on_accelerators():
    """vmap_width 2 (5 runs on 2 devices: two slots of 2 runs per device, padded) and None
    (one slot of all a device's runs, here 2: the same program) give every run its one-by-one
    numbers, up to rounding.

    Vmapped and lone programs round differently, and where a ReLU's input sits within that
    rounding of zero the two take gradient steps a learning rate apart, which training then
    amplifies on some CPUs past any rounding tolerance. Small rates keep such a step a
    rounding difference, while a run in the wrong slot, or with the wrong key or order,
    still differs from its lone self entirely."""
    c = TINY.replace(lr_actor=1e-4, lr_critic=1e-4)
    for width, runs, slots in ((2, 5, 2), (None, 4, 1)):
        keys = jax.random.split(jax.random.PRNGKey(3), runs)
        one = run(c, keys, progress=False, stop_when_solved=False)
        vmapped = run(c, keys, progress=False, stop_when_solved=False, vmap_width=width)
        assert (vmapped.layout.width, vmapped.layout.slots) == (2, slots) and one.layout.width == 1
        np.testing.assert_array_equal(vmapped.run_steps, one.run_steps)
        np.testing.assert_allclose(vmapped.log.metrics["critic_loss"], one.log.metrics["critic_loss"], rtol=1e-3, atol=1e-6)
        assert not np.allclose(one.log.metrics["critic_loss"][0], one.log.metrics["critic_loss"][-1])  # distinct runs, in order


def test_episode_bookkeeping_matches_the_host_side_summary_under_the_mean_solve_metric():
    """Random play (many short episodes), scored by the mean over agents: every episode is
    counted, its score is its agents' mean return, and the 100-episode average is the host's."""
    c = TINY.replace(total_steps=2500, learning_starts=2500, solve_metric="mean")
    carry, log = jax.jit(make_train(c))(jax.random.PRNGKey(0))
    scores, lengths = episodes(log.done, log.score, log.length)
    assert int(carry.episodes) == len(scores) >= 100 and np.all(lengths >= 1)
    done = np.asarray(log.done)
    returns = np.asarray(log.returns)[done]
    np.testing.assert_array_equal(scores, returns.mean(-1).astype(np.float32))
    np.testing.assert_allclose(log.avg100[-1], moving_average(scores)[-1], atol=1e-6)
    assert np.all(returns.max(-1) >= 0) and np.any(returns.max(-1) > returns.mean(-1))  # the max rule: >= 0, and another score
    assert solved_episode(np.r_[np.zeros(50), np.full(100, 0.5)]) == 150
    assert solved_episode(np.full(99, 1.0)) is None  # needs a full 100-episode window
    two_envs = np.array([[0, 0], [1, 1], [0, 0], [0, 1]])  # episodes 1-2 end at step 2, 3 at step 4
    assert [solve_step(two_envs, e) for e in (1, 2, 3, None)] == [2, 2, 4, None]


def test_the_tau_schedule_applies_its_early_tau_only_below_its_average():
    c = TINY.replace(tau=1e-3, tau_early=1.0)  # tau 1: the targets copy the online networks
    train = jax.jit(make_train(c))
    learner = lambda below: train(jax.random.PRNGKey(0), c.hyper()._replace(tau_early_below=np.float32(below)))[0].agent.learner
    always = learner(100.0)  # every average is below 100
    chex.assert_trees_all_equal(always.critic_target, always.critic)
    never = learner(-1.0)  # no Tennis average is below -1: tau stays 1e-3
    assert not np.array_equal(never.critic_target["params"]["Dense_0"]["kernel"], never.critic["params"]["Dense_0"]["kernel"])


@pytest.mark.parametrize(
    "change, field",
    [({"lr_actor": -1e-3}, "lr_actor"), ({"batch_size": 4096, "buffer_size": 1024}, "batch_size"),
     ({"norm": "group"}, "norm"), ({"noise": "pink"}, "noise"), ({"tau": 0.0}, "tau"),
     ({"hidden": (64, 0)}, "hidden"), ({"total_steps": 2.5}, "total_steps"), ({"gamma": 1.5}, "gamma"),
     ({"replay": "rank"}, "replay"), ({"solve_metric": "min"}, "solve_metric"), ({"per_eps": 0.0}, "per_eps"),
     ({"per_beta": 1.5}, "per_beta"), ({"tau_early": 2.0}, "tau_early"),
     ({"lr_actor": 1e300}, "lr_actor"), ({"replay": "prioritized", "per_eps": 1e-50}, "per_eps"),  # float32: inf, 0
     ({"policy_delay": 7}, "policy_delay"), ({"algorithm": "sac", "alpha_init": 0.0}, "alpha_init"),
     ({"algorithm": "td3", "policy_delay": 0}, "policy_delay"), ({"per_alpha": 0.3}, "per_alpha"), ({"target_noise": 0.1}, "target_noise"),
     ({"env": "jaxmarl/MPE_simple_spread_v3", "ball_velocity_bug": False}, "ball_velocity_bug")],  # not read by this run
)
def test_bad_config_values_name_the_field(change, field):
    with pytest.raises(ValueError, match=rf"Config\.{field}="):
        Config(**change)


def test_a_config_for_another_algorithm_resets_only_what_that_algorithm_does_not_read():
    base = Config(norm="none", ou_sigma=0.2, tau=0.01, lr_critic=3e-4, policy_delay=4, algorithm="td3")
    assert base.for_algorithm("ddpg") == Config(norm="none", ou_sigma=0.2, tau=0.01, lr_critic=3e-4)
    assert base.for_algorithm("sac") == Config(algorithm="sac", norm="none", tau=0.01, lr_critic=3e-4)
    assert base.for_algorithm("crossq") == Config(algorithm="crossq", lr_critic=3e-4, policy_delay=4)


def test_each_algorithm_starts_from_its_own_defaults_and_a_set_value_stays():
    """Searched defaults are their algorithm's own: every algorithm, reached by any route, has
    its own values where it has them and the fields' elsewhere, while a value someone set
    survives the change of algorithm."""
    import dataclasses

    from jaxddpg.agents import AGENTS
    from jaxddpg.config import ALGORITHM_DEFAULTS, DDPG_0_1, unread

    fields = {f.name: f.default for f in dataclasses.fields(Config)}
    searched = set().union(*ALGORITHM_DEFAULTS.values())
    assert {"ddpg", "td3"} <= set(ALGORITHM_DEFAULTS)
    for name in AGENTS:
        own = ALGORITHM_DEFAULTS.get(name, {})
        assert all(own[k] != fields[k] for k in own)
        for c in (Config(algorithm=name), Config().replace(algorithm=name), Config().for_algorithm(name),
                  Config(algorithm="td3").replace(algorithm=name)):
            read = [k for k in searched if unread(c, k) is None]
            assert {k: getattr(c, k) for k in read} == {k: own.get(k, fields[k]) for k in read}, name
    assert Config(tau=0.05).replace(algorithm="td3").tau == 0.05 and Config(tau=0.05).replace(algorithm="ddpg").tau == 0.05
    assert Config().replace(algorithm="td3").replace(algorithm="ddpg") == Config()
    assert set(DDPG_0_1) == searched
    for name in ("ddpg", "td3"):
        assert {k: getattr(Config(algorithm=name, **DDPG_0_1), k) for k in searched} == DDPG_0_1


@pytest.mark.parametrize("table, message", [({"sac": {"ou_sigma": 0.1}}, r"\['ou_sigma'\] are not float traced fields that sac reads"),
                                            ({"ddpg": {"batch_size": 256}}, r"\['batch_size'\] are not"),
                                            ({"dqn": {}}, "'dqn'.*unknown algorithm")])
def test_an_algorithm_default_its_algorithm_never_reads_is_refused(table, message, monkeypatch):
    from jaxddpg import config

    monkeypatch.setattr(config, "ALGORITHM_DEFAULTS", table)
    with pytest.raises(ValueError, match=message):
        config._check_algorithm_defaults()


@pytest.mark.parametrize("argv, message", [
    (["--policy-delay", "None"], "--policy-delay sets policy_delay, which is read with algorithm=td3/crossq only, not with algorithm=ddpg"),
    (["--algorithm", "crossq", "--norm", "batch"], "--norm sets norm, which is read with algorithm=.* only, not with algorithm=crossq"),
    (["--per-alpha=0.6"], "--per-alpha sets per_alpha, which is read with replay=prioritized only"),
    (["--env", "jaxmarl/MPE_simple_spread_v3", "--ball-velocity-bug"], "--ball-velocity-bug sets ball_velocity_bug, which is read with env=tennis only"),
])
def test_train_refuses_a_flag_its_run_does_not_read_even_at_its_default(argv, message):
    from jaxddpg.train import parse_args

    with pytest.raises(ValueError, match=message):
        parse_args(argv)
    assert parse_args(["--algorithm", "td3", "--policy-delay", "3"]).config.policy_delay == 3


def test_train_cli_smoke_writes_every_file(tmp_path, capsys):
    """The CLIs end to end, called in-process (``python -m jaxddpg.train`` itself runs in
    tests/test_reliability.py), with a per-agent algorithm (stacked networks) on the tiny
    config's programs."""
    from jaxddpg import evaluate

    algorithm = "maddpg"
    out = tmp_path / "run"
    argv = ["--algorithm", algorithm, "--total-steps", "400", "--learning-starts", "100", "--buffer-size", "2048", "--batch-size", "64",
            "--chunk-steps", "100", "--hidden", "16", "16", "--norm", "none", "--eval-episodes", "0", "--no-progress", "--out", str(out)]
    train_cli.main(argv)
    for name in ("results.json", "scores.csv", "scores.png", "actor.msgpack", "critic.msgpack"):
        assert (out / name).stat().st_size > 0, name
    results = json.loads((out / "results.json").read_text())
    for key in ("solved_episode", "episodes", "env_steps", "wall_seconds", "compile_seconds", "final_avg100", "max_avg100", "config", "seed"):
        assert key in results
    assert results["env_steps"] == 400 and results["config"]["hidden"] == [16, 16]
    assert results["algorithm"] == results["config"]["algorithm"] == algorithm and results["env"] == "tennis"
    rows = (out / "scores.csv").read_text().splitlines()
    assert rows[0] == "episode,score,avg100,score_max,score_mean,length" and len(rows) == results["episodes"] + 1
    for row in rows[1:]:  # Tennis's score is the max over agents; the mean is the write-up's printed score
        _, score, _, high, mean, _ = map(float, row.split(","))
        assert score == high and mean <= high + 1e-9
    assert {"solved_episode_max", "solved_episode_mean"} <= set(results)
    # The same --out again is refused: nothing a user saved is overwritten without --force.
    assert refused(train_cli.main, argv, capsys) and "--force" in capsys.readouterr().err
    evaluate.main(["--run", str(out), "--episodes", "4"])
    assert (out / "match.gif").read_bytes()[:6] == b"GIF89a"
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert evaluation["episodes"] == 4 and evaluation["algorithm"] == algorithm
    _the_exported_policy_runs_without_jaxddpg(out, capsys)
    # Saved networks are checked against the SHA-256 results.json recorded: flipped bytes are refused.
    from jaxddpg.artifacts import load_networks
    from jaxddpg.evaluate import load_policy

    actor = out / "actor.msgpack"
    good = actor.read_bytes()
    actor.write_bytes(good[:100] + bytes(b ^ 0xFF for b in good[100:108]) + good[108:])
    with pytest.raises(ValueError, match="actor.msgpack is corrupted: its SHA-256 differs"):
        load_policy(out)
    actor.write_bytes(good)
    load_networks(out, "actor", load_policy(out)[1])
    # --force replaces the run: the files an earlier run wrote go (policy.jax from export
    # included), a file of the user's stays.
    (out / "notes.txt").write_text("mine")
    train_cli.main(argv + ["--force", "--total-steps", "200"])
    assert not (out / "policy.jax").exists() and not (out / "match.gif").exists() and (out / "notes.txt").read_text() == "mine"
    assert json.loads((out / "results.json").read_text())["env_steps"] == 200


EXPORTED = """
import sys, jax, numpy as np
policy = jax.export.deserialize(bytearray(open(sys.argv[1], "rb").read()))
np.save(sys.argv[3], np.asarray(policy.call(np.load(sys.argv[2]))))
assert not any(m == "jaxddpg" or m.startswith(("jaxddpg.", "envs")) for m in sys.modules), "imported jaxddpg"
"""


def _the_exported_policy_runs_without_jaxddpg(run_dir, capsys):
    from jaxddpg import export
    from jaxddpg.evaluate import load_policy
    from jaxddpg.loop import build

    export.main(["--run", str(run_dir)])
    assert refused(export.main, ["--run", str(run_dir)], capsys) and "--force" in capsys.readouterr().err  # not overwritten
    obs = np.random.default_rng(0).normal(size=(7, 2, 24)).astype(np.float32)
    np.save(run_dir / "obs.npy", obs)
    loaded = subprocess.run([sys.executable, "-c", EXPORTED, str(run_dir / "policy.jax"), str(run_dir / "obs.npy"),
                             str(run_dir / "actions.npy")], capture_output=True, text=True, timeout=300, cwd=run_dir)
    assert loaded.returncode == 0, loaded.stderr
    config, actor = load_policy(run_dir)
    expected = build(config).agent.policy(actor, jnp.asarray(obs))
    np.testing.assert_allclose(np.load(run_dir / "actions.npy"), expected, rtol=1e-5, atol=1e-6)


def test_a_run_stops_right_after_the_step_that_solves_and_one_program_serves_every_budget(monkeypatch):
    """A solved run skips the rest of its chunk; its log ends exactly where it solved and
    equals, up to there, the run that kept going. A budget that is not a multiple of
    chunk_steps runs its last chunk on the same compiled program."""
    import dataclasses

    from envs import registry
    from jaxddpg import runner

    easy = dataclasses.replace(registry.ENVS["tennis"], task=registry.Task("max", 3, 0.0))  # solved at episode 3
    monkeypatch.setitem(registry.ENVS, "tennis", easy)
    monkeypatch.setattr(runner._Program, "_cache", {})
    c = TINY.replace(total_steps=250)
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    full = run(c, keys, progress=False, stop_when_solved=False)
    (program,) = runner._Program._cache.values()
    assert len(program._compiled) == 1 and full.env_steps == 250 and full.log.done.shape[1] == 250
    stopped = run(c, keys, progress=False, stop_when_solved=True)
    assert len(program._compiled) == 1  # the same program, stopping or not
    for i in range(3):
        solved_at = solve_step(full.log.done[i], int(full.solved_episode[i]))
        assert stopped.run_steps[i] == solved_at and solved_at % 100  # inside a chunk, not at its end
        assert int(stopped.solved_episode[i]) == int(full.solved_episode[i]) == 3
        chex.assert_trees_all_equal(stopped.log_of(i), jax.tree.map(lambda x: x[i, :solved_at], full.log))
        assert not stopped.log.done[i, solved_at:].any() and not stopped.log.updated[i, solved_at:].any()
    assert len(set(stopped.run_steps.tolist())) > 1  # the seeds solved at different steps
    assert stopped.env_steps == 100 * -(-stopped.run_steps.max() // 100)  # the set stopped after the chunk in which all had solved
    short = run(TINY, keys[:2], progress=False, stop_when_solved=False)  # 300 steps: the first 250 are the same
    chex.assert_trees_all_equal(jax.tree.map(lambda x: x[:, :250], short.log), jax.tree.map(lambda x: x[:2], full.log))


def test_greedy_episodes_end_at_done_and_hold_their_final_state():
    from envs.registry import ENVS
    from envs.tennis import Tennis
    from jaxddpg import greedy

    env, task = Tennis(max_steps=60), ENVS["tennis"].task
    keys = jax.random.split(jax.random.PRNGKey(2), 5)
    policy = lambda obs: jnp.tanh(obs[..., :2] * 3.0)  # deterministic, not constant
    scores, lengths = jax.jit(lambda k: greedy.play(env, task, policy, k))(keys)
    step = jax.jit(lambda s: env.step(s, policy(s.obs[None])[0]))
    for i in range(5):  # the same episode stepped by hand
        s, t = env.reset(keys[i]), 0
        while not s.done:
            s, t = step(s), t + 1
        assert int(lengths[i]) == t <= 60
        assert float(scores[i]) == pytest.approx(float(task.episode_score(s.info["returns"])))
    traj = greedy.trajectory(env, policy, keys[0])
    np.testing.assert_allclose(traj.ball_pos[int(lengths[0]) - 1], traj.ball_pos[-1])  # held after the end


def test_the_greedy_evaluation_plays_the_final_actor_and_leaves_training_unchanged():
    from jaxddpg import greedy
    from jaxddpg.loop import EVAL_STREAM, build
    from jaxddpg.episodes import greedy_summary
    from envs.registry import Task

    c = TINY.replace(eval_episodes=2)  # the study tests' program
    keys = jax.random.split(jax.random.PRNGKey(5), 2)
    evaluated = run(c, keys, progress=False, stop_when_solved=False)
    plain = run(c.replace(eval_episodes=0), keys, progress=False, stop_when_solved=False)
    chex.assert_trees_all_equal(evaluated.log, plain.log)
    chex.assert_trees_all_equal(evaluated.carry, plain.carry)
    assert evaluated.greedy_score.shape == (2, 3) and np.isnan(plain.greedy_score).all()
    np.testing.assert_array_equal(evaluated.greedy_step, [[100, 200, 300]] * 2)
    env, task, _, agent = build(c)
    for i in range(2):
        state = jax.tree.map(lambda x: x[i], evaluated.carry)
        actor = agent.export(state.agent)["actor"]
        k = jax.random.split(jax.random.fold_in(state.key, EVAL_STREAM), c.eval_episodes)
        scores, _ = greedy.play(env, task, lambda obs: agent.policy(actor, obs), k)
        assert float(scores.mean()) == pytest.approx(float(evaluated.greedy_score[i, -1]), rel=1e-5, abs=1e-7)
    marks = greedy_summary(np.array([0.1, np.nan, 0.6, 2.5]), np.array([10, 20, 30, 40]), Task(marks=(0.5, 2.0)), lambda s: s / 10)
    assert marks == {"final_greedy_score": 2.5, "max_greedy_score": 2.5, "env_steps_to_greedy_0.5": 30,
                     "seconds_to_greedy_0.5": 3.0, "env_steps_to_greedy_2": 40, "seconds_to_greedy_2": 4.0}


def test_saved_networks_of_other_shapes_are_refused_by_name(tmp_path):
    from flax import serialization

    from jaxddpg.artifacts import load_networks, save_networks
    from jaxddpg.loop import build

    agent = build(TINY).agent
    exported = agent.export(agent.init(jax.random.PRNGKey(0)))
    save_networks(tmp_path, exported)
    template = exported["actor"]
    chex.assert_trees_all_equal(load_networks(tmp_path, "actor", template), template)
    transposed = jax.tree.map(lambda x: x.T if x.ndim == 2 else x, template)  # kernels (in, out), as saved before
    (tmp_path / "actor.msgpack").write_bytes(serialization.to_bytes(transposed))
    with pytest.raises(ValueError, match="actor.msgpack: its arrays' shapes differ"):
        load_networks(tmp_path, "actor", template)
    (tmp_path / "actor.msgpack").write_bytes(b"not msgpack")
    with pytest.raises(ValueError, match="does not hold the actor"):
        load_networks(tmp_path, "actor", template)
