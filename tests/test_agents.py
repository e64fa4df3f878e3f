"""The algorithms as plug-ins: each one's shapes and update rules, a toy agent in the unchanged
loop, checkpoints and signals, and each algorithm's learning test (the guarantees every
algorithm keeps: tests/test_guarantees.py)."""
import os
import signal

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from jaxddpg import replay
from jaxddpg.agents import AGENTS, SAMPLING, Agent, Spec
from jaxddpg.agents.base import apply
from jaxddpg.agents.ddpg import networks
from jaxddpg.loop import make_train
from jaxddpg import runner
from jaxddpg.runner import _Program, run
from shared import TINY, ctrl_c_at

ALGORITHMS = list(AGENTS)
SPEC = Spec(num_agents=2, obs_size=24, action_size=2, num_envs=3)


def _agent(algorithm, **changes):
    c = TINY.for_algorithm(algorithm).replace(**changes)
    return c, AGENTS[algorithm](c, SPEC)


def _batch(agent, key, rows=64):
    """A batch as the loop would sample it, from a buffer of random joint rows."""
    k = jax.random.split(key, 4)
    data = replay.Transitions(
        obs=jax.random.normal(k[0], (rows, 2, 24)), action=jax.random.uniform(k[1], (rows, 2, 2), minval=-1, maxval=1),
        reward=jax.random.choice(k[2], jnp.array([0.0, 0.1, -0.01]), (rows, 2)), next_obs=jax.random.normal(k[3], (rows, 2, 24)),
        terminated=jnp.zeros(rows), truncated=jnp.zeros(rows))
    buf = replay.add(replay.init(rows, 2, 24, 2, agent.unit), data)
    return replay.sample(buf, key, 64)


def _changed(a, b) -> bool:
    return not all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_shapes_of_acting_and_updating(algorithm):
    c, agent = _agent(algorithm)
    state = agent.init(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (3, 2, 24))
    first = jnp.array([True, False, True])
    action, after = agent.act(state, obs, first, jax.random.PRNGKey(2), c.hyper(), True)
    greedy, same = agent.act(state, obs, first, jax.random.PRNGKey(2), c.hyper(), False)
    assert action.shape == greedy.shape == (3, 2, 2) and float(jnp.abs(action).max()) <= 1.0
    assert _changed(action, greedy) and same is state  # noise only when exploring
    np.testing.assert_allclose(agent.policy(agent.export(state)["actor"], obs), greedy, atol=1e-6)
    if algorithm in SAMPLING:  # a draw from the policy: the key decides it, and there is no noise state
        other, _ = agent.act(state, obs, first, jax.random.PRNGKey(3), c.hyper(), True)
        assert after.exploration is None and _changed(action, other)
    else:
        assert int(after.exploration.step) == 1 and after.exploration.noise.shape == (3, 2, 2)
    # shapes only: each update's numbers are the subject of the tests below and of tests/test_guarantees.py
    new, metrics, td_error = jax.eval_shape(agent.update, state, _batch(agent, jax.random.PRNGKey(3)), None, jax.random.PRNGKey(4), c.hyper())
    assert td_error.shape == (64,)
    chex.assert_trees_all_equal_shapes_and_dtypes(new, state)
    for name in ("critic_loss", "actor_loss", "q_mean"):
        assert metrics[name].shape == ((2,) if agent.unit == "row" else ())  # the row learners have one learner per agent


@pytest.mark.parametrize("algorithm", ["ddpg", "ddpg-independent", "maddpg"])
def test_one_update_changes_the_networks_and_their_targets(algorithm):
    c, agent = _agent(algorithm)
    state = agent.init(jax.random.PRNGKey(0))
    new, _, _ = jax.jit(agent.update)(state, _batch(agent, jax.random.PRNGKey(1)), None, jax.random.PRNGKey(2), c.hyper())
    for name in ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt"):
        assert _changed(getattr(state.learner, name), getattr(new.learner, name)), name
    # the targets moved by tau towards the new online networks, nothing else
    expected = jax.tree.map(lambda t, o: (1 - c.tau) * t + c.tau * o, state.learner.critic_target, new.learner.critic)
    chex.assert_trees_all_close(new.learner.critic_target, expected, rtol=1e-5, atol=1e-7)
    chex.assert_trees_all_equal(new.exploration, state.exploration)  # the update leaves the noise alone


def test_td3_delays_its_actor_and_targets_and_smooths_the_target_action():
    c, agent = _agent("td3", policy_delay=2)
    state = agent.init(jax.random.PRNGKey(0))
    batch = _batch(agent, jax.random.PRNGKey(1))
    update = jax.jit(agent.update)
    one, m1, _ = update(state, batch, None, jax.random.PRNGKey(2), c.hyper())
    nets = lambda s: s.learner.nets
    assert all(_changed(jax.tree.map(lambda x: x[i], nets(state).critic), jax.tree.map(lambda x: x[i], nets(one).critic))
               for i in range(2))  # both critics, every update
    for name in ("actor", "actor_target", "critic_target", "actor_opt"):
        assert not _changed(getattr(nets(state), name), getattr(nets(one), name)), name  # held on update 1
    two, m2, _ = update(one, batch, None, jax.random.PRNGKey(3), c.hyper())
    for name in ("actor", "actor_target", "critic_target", "actor_opt"):
        assert _changed(getattr(nets(one), name), getattr(nets(two), name)), name  # moved on update 2
    assert int(two.learner.updates) == 2
    assert float(m1["actor_loss"]) == 0.0 and float(m2["actor_loss"]) != 0.0
    # Smoothing: the target action's noise comes from the update's key; without noise it does not.
    losses = lambda hyper: [float(update(state, batch, None, jax.random.PRNGKey(k), hyper)[1]["critic_loss"]) for k in (5, 6)]
    noisy = losses(c.hyper())
    assert noisy[0] != noisy[1]
    plain = losses(c.hyper()._replace(target_noise=jnp.float32(0.0)))
    assert plain[0] == plain[1]


@pytest.mark.parametrize("algorithm", ["sac", "masac"])
def test_sac_steps_its_actor_twin_critics_and_temperature_and_moves_the_targets_by_tau(algorithm):
    c, agent = _agent(algorithm)
    state = agent.init(jax.random.PRNGKey(0))
    new, metrics, _ = jax.jit(agent.update)(state, _batch(agent, jax.random.PRNGKey(1)), None, jax.random.PRNGKey(2), c.hyper())
    old_l, new_l = state.learner, new.learner
    for name in ("actor", "critic", "critic_target", "log_alpha", "actor_opt", "critic_opt", "alpha_opt"):
        assert _changed(getattr(old_l, name), getattr(new_l, name)), name
    twin = lambda l, k: jax.tree.map(lambda x: x[:, k] if agent.unit == "row" else x[k], l.critic)  # (agents, twins) or (twins,)
    assert _changed(twin(old_l, 0), twin(new_l, 0)) and _changed(twin(old_l, 1), twin(new_l, 1))
    expected = jax.tree.map(lambda t, o: (1 - c.tau) * t + c.tau * o, old_l.critic_target, new_l.critic)
    chex.assert_trees_all_close(new_l.critic_target, expected, rtol=1e-5, atol=1e-7)
    # a new policy (std ~0.2 per action) is wider than the target entropy -|A|: the temperature falls from alpha_init
    np.testing.assert_array_equal(metrics["alpha"], np.float32(c.alpha_init))
    assert np.all(np.asarray(new_l.log_alpha) < 0.0)


def test_crossq_fits_its_critics_on_s_and_s_next_in_one_batch_without_targets_and_delays_its_actor():
    c, agent = _agent("crossq")
    state = agent.init(jax.random.PRNGKey(0))
    assert not hasattr(state.learner, "critic_target")
    batch = _batch(agent, jax.random.PRNGKey(1))
    update = jax.jit(agent.update)
    one, _, _ = update(state, batch, None, jax.random.PRNGKey(2), c.hyper())
    # the critics' input renorm saw the 2B rows of (s, a) and (s', a'): its running mean moved from 0
    # by 1 - momentum towards their joint mean
    seen = one.learner.critic["batch_stats"]["_Trunk_0"]["BatchRenorm_0"]["mean"]  # (twins, obs)
    joint = np.concatenate([np.asarray(batch.obs), np.asarray(batch.next_obs)]).mean(0)
    np.testing.assert_allclose(seen, np.broadcast_to(0.01 * joint, seen.shape), rtol=1e-4, atol=1e-6)
    assert _changed(state.learner.critic["params"], one.learner.critic["params"])
    two, _, _ = update(one, batch, None, jax.random.PRNGKey(3), c.hyper())
    three, m, _ = update(two, batch, None, jax.random.PRNGKey(4), c.hyper())
    for name in ("actor", "log_alpha", "actor_opt"):  # held for 2 updates, stepped on the 3rd (policy_delay 3)
        assert not _changed(getattr(state.learner, name), getattr(two.learner, name)), name
        assert _changed(getattr(two.learner, name), getattr(three.learner, name)), name
    assert float(m["actor_loss"]) != 0.0


def test_batch_renorm_is_batch_norm_until_warm_and_then_normalises_by_the_running_statistics():
    from jaxddpg.networks import BatchRenorm

    x = jax.random.normal(jax.random.PRNGKey(0), (3, 256)) * jnp.array([[2.0], [0.5], [1.0]]) + 1.0  # (features, batch)
    variables = BatchRenorm(warmup=1).init(jax.random.PRNGKey(1), x, train=False)
    batch_norm = (x - x.mean(1, keepdims=True)) / jnp.sqrt(x.var(1, keepdims=True) + 1e-3)
    cold, stats = BatchRenorm(warmup=1).apply(variables, x, train=True, mutable=["batch_stats"])
    np.testing.assert_allclose(cold, batch_norm, rtol=1e-4, atol=1e-5)
    run = stats["batch_stats"]
    np.testing.assert_allclose(run["mean"], 0.01 * x.mean(1), rtol=1e-5)
    np.testing.assert_allclose(run["var"], 0.99 + 0.01 * x.var(1), rtol=1e-5)
    # once warm, training values are those of the running statistics (r and d within their clips here)
    shifted = {**variables, "batch_stats": {**run, "mean": x.mean(1) + 0.1, "var": x.var(1) * 1.2}}
    warm, _ = BatchRenorm(warmup=1).apply(shifted, x, train=True, mutable=["batch_stats"])
    by_running = (x - shifted["batch_stats"]["mean"][:, None]) / jnp.sqrt(shifted["batch_stats"]["var"][:, None] + 1e-3)
    np.testing.assert_allclose(warm, by_running, rtol=1e-4, atol=1e-4)
    evaluated = BatchRenorm(warmup=1).apply(shifted, x, train=False)
    np.testing.assert_allclose(evaluated, by_running, rtol=1e-4, atol=1e-4)


def test_the_tanh_gaussian_log_probability_is_the_density_after_the_change_of_variables():
    from scipy.stats import norm

    from jaxddpg.agents.sac import squash

    mean, log_std, eps = np.array([[0.3, -1.2]]), np.array([[-0.5, 0.4]]), np.array([[0.7, -1.9]])
    action, log_prob = squash((jnp.asarray(mean), jnp.asarray(log_std)), jnp.asarray(eps))
    u = mean + np.exp(log_std) * eps
    np.testing.assert_allclose(action, np.tanh(u), rtol=1e-6)
    want = np.sum(norm.logpdf(u, mean, np.exp(log_std)) - np.log(1 - np.tanh(u) ** 2), axis=-1)
    np.testing.assert_allclose(log_prob, want, rtol=1e-5)


def test_maddpg_critics_read_the_other_agents_observation_and_action():
    c, agent = _agent("maddpg")
    state = agent.init(jax.random.PRNGKey(0))
    batch = _batch(agent, jax.random.PRNGKey(1))
    net = networks(c, 2)[1]
    critic0 = jax.tree.map(lambda x: x[0], state.learner.critic)  # agent A's critic

    def loss(params, b):
        q, _ = apply(net, {**critic0, "params": params}, b.obs.reshape(64, -1), b.action.reshape(64, -1))
        return jnp.mean(q**2)

    grad = lambda b: jax.grad(loss)(critic0["params"], b)
    base = grad(batch)
    for field in ("obs", "action"):  # change only agent B's observation, then only its action
        x = getattr(batch, field)
        other = batch.replace(**{field: x.at[:, 1].add(1.0)})
        assert _changed(base, grad(other)), field
    # and the update itself: agent A's new critic depends on agent B's observations
    shifted = batch.replace(obs=batch.obs.at[:, 1].add(1.0))
    a = agent.update(state, batch, None, jax.random.PRNGKey(2), c.hyper())[0].learner.critic
    b = agent.update(state, shifted, None, jax.random.PRNGKey(2), c.hyper())[0].learner.critic
    assert _changed(jax.tree.map(lambda x: x[0], a), jax.tree.map(lambda x: x[0], b))


def test_independent_learners_never_share_parameters():
    c, agent = _agent("ddpg-independent")
    state = agent.init(jax.random.PRNGKey(0))
    kernel = state.learner.actor["params"]["Dense_0"]["kernel"]
    assert kernel.shape[0] == 2 and not np.array_equal(kernel[0], kernel[1])  # two actors
    batch = _batch(agent, jax.random.PRNGKey(1))
    changed = batch.replace(obs=batch.obs.at[:, 1].add(1.0), action=batch.action.at[:, 1].multiply(-1.0),
                            reward=batch.reward.at[:, 1].add(0.1), next_obs=batch.next_obs.at[:, 1].add(1.0))
    a = agent.update(state, batch, None, jax.random.PRNGKey(2), c.hyper())[0].learner
    b = agent.update(state, changed, None, jax.random.PRNGKey(2), c.hyper())[0].learner
    first = lambda t: jax.tree.map(lambda x: x[0], t)
    second = lambda t: jax.tree.map(lambda x: x[1], t)
    chex.assert_trees_all_equal(first(a), first(b))  # agent A sees nothing of agent B's data
    assert _changed(second(a), second(b))


@struct.dataclass
class _ToyState:
    weights: jax.Array  # (obs_size, action_size), one linear policy for every agent
    updates: jax.Array


def _toy_agent(spec: Spec) -> Agent:
    """A linear policy whose 'update' nudges its weights and counts: nothing like DDPG."""

    def policy(w, obs):
        return jnp.tanh(obs @ w)

    def act(state, obs, first, key, hyper, explore):
        a = policy(state.weights, obs)
        return (jnp.clip(a + 0.1 * jax.random.normal(key, a.shape), -1, 1) if explore else a), state

    def update(state, batch, weight, key, hyper):
        w = state.weights + 1e-3 * jnp.mean(batch.obs[:, 0])
        return _ToyState(w, state.updates + 1), {"mean_reward": jnp.mean(batch.reward)}, jnp.zeros(batch.obs.shape[0])

    return Agent(init=lambda key: _ToyState(0.01 * jax.random.normal(key, (spec.obs_size, spec.action_size)), jnp.int32(0)),
                 act=act, update=update, unit="row", export=lambda s: {"actor": s.weights}, policy=policy)


def test_a_toy_agent_trains_in_the_unchanged_loop():
    c = TINY.replace(num_envs=2)
    spec = Spec(2, 24, 2, 2)
    carry, log = jax.jit(make_train(c, agent=_toy_agent(spec)))(jax.random.PRNGKey(0))
    assert int(carry.agent.updates) == c.total_steps - c.learning_starts + 1  # once per step from warm-up's end
    assert log.metrics["mean_reward"].shape == (c.total_steps,) and bool(log.updated[-1])
    assert int(carry.episodes) > 10 and int(carry.replay.size) == 2 * c.total_steps


def test_a_plug_in_agent_of_the_wrong_shapes_is_named_at_trace_time():
    spec = Spec(2, 24, 2, 2)
    good = _toy_agent(spec)
    flat = good._replace(act=lambda s, obs, first, key, hyper, explore: (obs[..., 0], s))  # drops the action axis
    with pytest.raises(AssertionError, match="Agent.act's actions"):
        jax.eval_shape(make_train(TINY.replace(num_envs=2), agent=flat), jax.random.PRNGKey(0))
    wrong_td = good._replace(update=lambda s, b, w, k, h: (*good.update(s, b, w, k, h)[:2], jnp.zeros(3)))
    with pytest.raises(AssertionError, match="td_error"):
        jax.eval_shape(make_train(TINY.replace(num_envs=2), agent=wrong_td), jax.random.PRNGKey(0))


def test_on_chunk_returning_true_stops_the_set_after_that_chunk():
    """A caller's stopping rule (the learning test's): the set ends after the chunk whose
    callback said so, with the numbers the uninterrupted set had up to there."""
    keys = jax.random.split(jax.random.PRNGKey(4), 2)
    seen = []
    stopped = run(TINY, keys, progress=False, stop_when_solved=False,
                  on_chunk=lambda chunk: seen.append(chunk.steps_done) or chunk.steps_done == 200)
    assert seen == [100, 200] and stopped.env_steps == 200 and stopped.log.done.shape[:2] == (2, 200)
    whole = run(TINY, keys, progress=False, stop_when_solved=False)
    chex.assert_trees_all_equal(stopped.log, jax.tree.map(lambda x: x[:, :200], whole.log))


def test_a_restart_gives_a_run_place_to_a_fresh_run_with_the_numbers_it_gets_alone():
    """What a search does with a trial it pruned: after chunk 1, run 1 starts afresh on a new
    key and learning rate, run 2 halts; run 0 goes on untouched, the new run gets exactly the
    numbers it gets on its own, and the set ends once the new run has spent its budget."""
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(4), 3))
    new_key, lr = np.asarray(jax.random.PRNGKey(9))[None], np.float32(3e-3)
    hyper = jax.tree.map(lambda x: np.full((1,), x), TINY.hyper())._replace(lr_actor=np.array([lr]))
    seen = []

    def once(chunk):
        seen.append((chunk.steps_done, chunk.carry.step.tolist()))
        if chunk.steps_done == 100:
            return runner.Restart(np.array([1]), new_key, hyper, halt=np.array([2]))

    result = run(TINY, keys, progress=False, stop_when_solved=False, on_chunk=once)
    assert seen == [(100, [100, 100, 100]), (200, [200, 100, 100]), (300, [300, 200, 100]), (400, [300, 300, 100])]
    alone = run(TINY.replace(lr_actor=float(lr)), new_key, progress=False, stop_when_solved=False)
    whole = run(TINY, keys[:1], progress=False, stop_when_solved=False)
    chex.assert_trees_all_equal(jax.tree.map(lambda x: x[1, 100:400], result.log), jax.tree.map(lambda x: x[0], alone.log))
    chex.assert_trees_all_equal(jax.tree.map(lambda x: x[0, :300], result.log), jax.tree.map(lambda x: x[0], whole.log))
    chex.assert_trees_all_equal(jax.tree.map(lambda x: x[1], result.carry.agent), jax.tree.map(lambda x: x[0], alone.carry.agent))
    with pytest.raises(ValueError, match=r"Restart.runs=\[3\]: must be distinct runs in \[0, 3\)"):
        run(TINY, keys, progress=False, on_chunk=lambda chunk: runner.Restart(np.array([3]), new_key, hyper))


def test_an_exploit_copies_agents_across_slots_and_devices_and_the_checkpoint_holds_it(tmp_path):
    """Population-based training's step after the last chunk: runs 1 and 2 (other slots, other
    devices) swap agents and replay buffers, each keeping its env; the checkpoint saved after
    the callback holds the swapped state and the new traced values."""
    keys = jax.random.split(jax.random.PRNGKey(4), 3)
    whole = run(TINY, keys, progress=False, stop_when_solved=False)
    hyper = jax.tree.map(lambda x: np.full((3,), x), TINY.hyper())._replace(tau=np.float32([0.02, 0.03, 0.04]))
    swap = lambda chunk: runner.Exploit(np.array([2, 1]), np.array([1, 2]), hyper, replay=True) if chunk.steps_done == 300 else None
    path = tmp_path / "pbt.npz"
    swapped = run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=path, on_chunk=swap)
    before, after = jax.tree.map(np.asarray, whole.carry), jax.tree.map(np.asarray, swapped.carry)
    for part in ("agent", "replay"):
        for dst, src in ((2, 1), (1, 2), (0, 0)):
            chex.assert_trees_all_equal(jax.tree.map(lambda x: x[dst], getattr(after, part)), jax.tree.map(lambda x: x[src], getattr(before, part)))
    chex.assert_trees_all_equal(after.env_state, before.env_state)
    with np.load(path) as z:
        np.testing.assert_array_equal(z["log/hyper/tau"], np.float32([0.02, 0.03, 0.04]))
    with pytest.raises(ValueError, match=r"Exploit dst=\[1, 1\], src=\[0, 2\]: must pair distinct runs"):
        run(TINY, keys, progress=False, on_chunk=lambda chunk: runner.Exploit(np.array([1, 1]), np.array([0, 2]), hyper))


@pytest.mark.parametrize("seconds, saves", [(0.0, [100, 200, 300]), (1e9, [300])])
def test_checkpoints_wait_checkpoint_seconds_between_saves_and_the_end_always_saves(seconds, saves, tmp_path, monkeypatch):
    """A save after every chunk, or with a long interval none until the run's end."""
    real, saved = runner._save, []
    monkeypatch.setattr(runner, "_save", lambda p, progress, path, clock: (saved.append(progress.steps_done), real(p, progress, path, clock)))
    keys = jax.random.split(jax.random.PRNGKey(4), 2)
    run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=tmp_path / "ckpt.npz", checkpoint_seconds=seconds)
    assert saved == saves
    again = run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=tmp_path / "ckpt.npz", resume=True)
    assert again.resumed_from == TINY.total_steps


def test_ctrl_c_inside_a_chunk_keeps_the_last_checkpoint_to_resume_from(tmp_path, monkeypatch, capsys):
    """Interrupted while a chunk runs, the state it started from was donated to it and is
    gone: the run says so, keeps the checkpoint written after the chunk before, and resuming
    from it gives the uninterrupted result."""
    keys = jax.random.split(jax.random.PRNGKey(4), 2)
    whole = run(TINY, keys, progress=False, stop_when_solved=False)
    real, calls = _Program.chunk, []

    def interrupted_third(self, length, shapes):
        compiled = real(self, length, shapes)

        def call(*args):
            out = compiled(*args)  # the input state is donated, and deleted, here
            calls.append(1)
            if len(calls) == 3:
                raise KeyboardInterrupt
            return out

        return call

    path = tmp_path / "ckpt.npz"
    monkeypatch.setattr(_Program, "chunk", interrupted_third)
    with pytest.raises(KeyboardInterrupt):
        run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=path, checkpoint_every=1)
    assert f"the last checkpoint, {path}, holds 200 env steps" in capsys.readouterr().err
    monkeypatch.setattr(_Program, "chunk", real)
    resumed = run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=path, resume=True)
    assert resumed.resumed_from == 200  # the checkpoint after the second of three chunks
    chex.assert_trees_all_equal(resumed.log, whole.log)
    chex.assert_trees_all_equal(jax.tree.map(np.asarray, resumed.carry.agent), jax.tree.map(np.asarray, whole.carry.agent))
    calls.clear()
    monkeypatch.setattr(_Program, "chunk", interrupted_third)
    with pytest.raises(KeyboardInterrupt):  # no save yet: it says nothing was saved
        run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=tmp_path / "late.npz", checkpoint_seconds=1e9)
    assert "nothing was saved yet" in capsys.readouterr().err and not (tmp_path / "late.npz").exists()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_after_the_running_chunk_and_saves_it(signum, tmp_path, capsys):
    """The first signal lets the chunk finish (here it comes in the callback after chunk 1):
    its state is saved though no save is due, and the resumed run ends with the
    uninterrupted result."""
    keys = jax.random.split(jax.random.PRNGKey(4), 2)
    whole = run(TINY, keys, progress=False, stop_when_solved=False)
    path = tmp_path / "ckpt.npz"
    signal_once = lambda report: report.steps_done == 100 and os.kill(os.getpid(), signum)
    with pytest.raises(runner.Interrupted):
        run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=path, checkpoint_seconds=1e9, on_chunk=signal_once)
    assert f"stopped after 100 env steps, saved to {path}" in capsys.readouterr().err
    assert not isinstance(getattr(signal.getsignal(signum), "__self__", None), runner._StopAfterChunk)  # handler restored
    resumed = run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=path, resume=True)
    assert resumed.resumed_from == 100
    chex.assert_trees_all_equal(resumed.log, whole.log)


def test_a_resume_falls_back_to_the_previous_checkpoint_and_counts_the_earlier_time(tmp_path, capsys):
    """A kill between save's two renames leaves only <name>.prev.npz: the run resumes from it
    and says so. Its seconds count the time before the resume too."""
    keys = jax.random.split(jax.random.PRNGKey(4), 2)
    whole = run(TINY, keys, progress=False, stop_when_solved=False)
    path = tmp_path / "ckpt.npz"
    with pytest.raises(KeyboardInterrupt):  # saved after chunks 1 and 2, and stopped in chunk 3's callback, before its save
        run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=path, checkpoint_seconds=0.0, on_chunk=ctrl_c_at(300))
    path.unlink()  # as if killed after the first rename: only the save of chunk 1 is left
    resumed = run(TINY, keys, progress=False, stop_when_solved=False, checkpoint=path, resume=True)
    assert resumed.resumed_from == 100 and f"resuming from the one before it, {runner.ckpt.previous(path)}" in capsys.readouterr().err
    chex.assert_trees_all_equal(resumed.log, whole.log)
    wall, compile_s = resumed.earlier
    assert 0 < compile_s < wall < resumed.wall_seconds and resumed.compile_seconds > compile_s
    assert resumed.seconds_at(100) == pytest.approx(wall) and resumed.seconds_at(300) == pytest.approx(resumed.wall_seconds)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_algorithm_beats_the_random_policy(algorithm):
    """Each algorithm's defaults at a small budget (``benchmarks.learning_floor.config``: 8k or
    12k env steps, batch 256) on seeds 0-3: at least 2 of the 4 return the ball, their last
    100 episodes averaging over 3x the random policy's score in longer rallies, at one of the
    checks every 1k env steps. Seeds run a device's worth at a time, each set stops once all
    its seeds have learned, and the test once 2 have.

    One seed follows another trajectory on another CPU (XLA rounds AVX2 and AVX-512 code
    differently), so the rule is over seeds: ``python -m benchmarks.learning_floor`` runs the
    same config on 32 seeds per algorithm and gives the chance that 2 of 4 fail to learn
    (docs/results.md, "The learning test's floor")."""
    from benchmarks.learning_floor import NEEDED, SEEDS, seeds_learned

    when = []  # env steps to learn per seed (None: not within the budget)
    while sum(w is not None for w in when) < NEEDED and len(when) < SEEDS:
        when += seeds_learned(algorithm, min(jax.device_count(), SEEDS - len(when)), first=len(when))
    print(f"{algorithm}: env steps to learn, per seed: {when}")
    learned = sum(w is not None for w in when)
    assert learned >= NEEDED, f"{algorithm}: {learned} of {SEEDS} seeds learned, {NEEDED} needed"


def test_the_critics_split_first_layer_has_the_gradients_of_one_product():
    """The critic reads (obs, action) as parts of its first layer's input; the custom backward
    pass must give exactly autodiff's gradients of kernel @ concatenate(parts)."""
    from jaxddpg.networks import _product

    k = jax.random.split(jax.random.PRNGKey(0), 4)
    kernel, obs, action, g = (jax.random.normal(k[0], (64, 26)), jax.random.normal(k[1], (24, 512)),
                              jax.random.normal(k[2], (2, 512)), jax.random.normal(k[3], (64, 512)))
    plain = lambda w, o, a: jnp.sum(g * (w @ jnp.concatenate([o, a], 0)))
    split = lambda w, o, a: jnp.sum(g * _product(w, o, a))
    np.testing.assert_array_equal(_product(kernel, obs, action), kernel @ jnp.concatenate([obs, action], 0))
    for want, got in zip(jax.grad(plain, argnums=(0, 1, 2))(kernel, obs, action), jax.grad(split, argnums=(0, 1, 2))(kernel, obs, action)):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
        assert got.shape == want.shape
