"""Many envs per seed: the traced step does not grow with num_envs, the vectorised episode
ring equals episode-by-episode bookkeeping, and every CLI count is checked, never defaulted."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxddpg import evaluate, sweep, train
from jaxddpg.config import Config
from jaxddpg.episodes import moving_average, solved_episode
from envs.registry import ENVS
from jaxddpg.loop import make_chunks, record_episodes

TASK = ENVS["tennis"].task
WINDOW = TASK.window


def _equations(jaxpr) -> int:
    """Equations of a jaxpr, counting those of every nested jaxpr (scan, cond, pjit bodies)."""
    n = 0
    for eqn in jaxpr.eqns:
        n += 1
        for param in eqn.params.values():
            for sub in param if isinstance(param, (tuple, list)) else (param,):
                if isinstance(sub, jax.extend.core.ClosedJaxpr):
                    n += _equations(sub.jaxpr)
                elif isinstance(sub, jax.extend.core.Jaxpr):
                    n += _equations(sub)
    return n


def _step_size(num_envs: int) -> int:
    chunks = make_chunks(Config(num_envs=num_envs, buffer_size=4096, batch_size=64, hidden=(16, 16)))
    carry = jax.eval_shape(chunks.init, jax.random.PRNGKey(0))
    return _equations(jax.make_jaxpr(lambda c: chunks.run(c, None, 1))(carry).jaxpr)


def test_the_traced_training_step_does_not_grow_with_num_envs():
    # A Python loop over envs would add a few equations per env: 1023 envs, thousands of them.
    assert _step_size(1) == _step_size(1024) > 500


@pytest.mark.parametrize("num_envs", [1, 3, 64, 257])
def test_vectorised_episode_ring_equals_episode_by_episode_bookkeeping(num_envs):
    """Random steps in which none, some or all envs end episodes (257 > the window: more
    episodes end in one step than the ring holds) against the host-side reference."""
    rng = np.random.default_rng(num_envs)
    record = jax.jit(lambda *a: record_episodes(*a, TASK))
    recent, count, solved = jnp.zeros(WINDOW), jnp.int32(0), jnp.int32(-1)
    history = []
    for _ in range(40):
        done = rng.random(num_envs) < rng.choice([0.0, 0.1, 0.6, 1.0])
        score = rng.choice([0.0, 0.1, 0.2, 0.5, 1.0, 2.6], num_envs, p=[0.3, 0.2, 0.1, 0.1, 0.2, 0.1]).astype(np.float32)
        recent, count, solved, avg = record(recent, count, solved, jnp.asarray(done, jnp.float32), jnp.asarray(score))
        history += list(score[done])  # env order within a step
        assert int(count) == len(history)
        kept = np.arange(max(0, len(history) - WINDOW), len(history))  # episode i sits in slot i % 100
        np.testing.assert_array_equal(np.asarray(recent)[kept % WINDOW], np.asarray(history, np.float32)[kept])
        np.testing.assert_allclose(float(avg), moving_average(np.asarray(history))[-1] if history else 0.0, atol=1e-5)
        want = solved_episode(np.asarray(history))
        assert int(solved) == (-1 if want is None else want)
    assert int(solved) > 0 or num_envs < 64  # the wide cases do cross 0.5 mid-step


TRAIN_BAD = [("--total-steps", "0", "total_steps"), ("--chunk-steps", "0", "chunk_steps"), ("--num-envs", "0", "num_envs"),
             ("--num-envs", "-4", "num_envs"), ("--batch-size", "0", "batch_size"), ("--buffer-size", "-1", "buffer_size"),
             ("--updates-per-step", "0", "updates_per_step"), ("--update-every", "0", "update_every"),
             ("--learning-starts", "-1", "learning_starts"), ("--max-episode-steps", "0", "max_episode_steps"),
             ("--checkpoint-every", "0", "--checkpoint-every"), ("--checkpoint-seconds", "-1", "--checkpoint-seconds"),
             ("--checkpoint-seconds", "inf", "--checkpoint-seconds"), ("--seed", "-1", "--seed")]
SWEEP_BAD = [("--seeds", "0"), ("--seeds", "-2"), ("--total-steps", "0"), ("--total-steps", "-5"),
             ("--checkpoint-every", "0"), ("--checkpoint-seconds", "-1.0"), ("--num-processes", "0"), ("--process-id", "-1")]
EVALUATE_BAD = [("--episodes", "0"), ("--episodes", "-3"), ("--seed", "-1")]


def _refused(main, argv, capsys, *names):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2, err
    assert any(n in err for n in names), err
    return err


@pytest.mark.parametrize("flag, value, field", TRAIN_BAD)
def test_train_refuses_each_bad_count(flag, value, field, tmp_path, capsys):
    _refused(train.main, [flag, value, "--out", str(tmp_path / "run"), "--no-progress"], capsys, field)
    assert not (tmp_path / "run").exists()  # refused before anything was written


@pytest.mark.parametrize("flag, value", SWEEP_BAD)
def test_sweep_refuses_each_bad_count(flag, value, tmp_path, capsys):
    _refused(sweep.main, [flag, value, "--out", str(tmp_path / "s"), "--no-progress"], capsys, f"{flag}={value}")
    assert not (tmp_path / "s").exists()


def test_sweep_refuses_a_bad_count_in_a_grid(tmp_path, capsys):
    _refused(sweep.main, ["--grid", "num_envs=4,0", "--out", str(tmp_path / "s")], capsys, "Config.num_envs=0")


@pytest.mark.parametrize("flag, value", EVALUATE_BAD)
def test_evaluate_refuses_each_bad_count(flag, value, tmp_path, capsys):
    _refused(evaluate.main, ["--run", str(tmp_path), flag, value], capsys, f"{flag}={value}")


def test_a_preset_sets_the_config_and_flags_beside_it_win():
    from jaxddpg.config import FAST

    args = train.parse_args(["--preset", "fast", "--num-envs", "4"])
    assert args.preset == "fast" and args.config.num_envs == 4
    assert args.config == Config(**FAST).replace(num_envs=4)
    assert train.parse_args([]).config == Config() and train.parse_args(["--preset=fast"]).config == Config(**FAST)
    with pytest.raises(SystemExit):
        train.parse_args(["--preset", "turbo"])
