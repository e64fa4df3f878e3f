"""Self-play's parts (``jaxddpg.selfplay``): drawing each env's opponent, the Elo and the
snapshots, and the replay that keeps only the learner's seats. A whole self-play run keeps
every layout and resume guarantee: tests/test_guarantees.py."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxddpg import replay, selfplay, sumtree
from jaxddpg.config import Config
from shared import TINY

Hyper = lambda latest=0.5, swap=0.0, save=3.0: type("H", (), {"pool_latest": jnp.float32(latest), "pool_swap_every": jnp.float32(swap),
                                                              "pool_save_every": jnp.float32(save)})()


def _pool(envs=4, window=3):
    return selfplay.init({"w": jnp.zeros(2)}, window, envs)


def test_each_env_draws_its_opponent_when_an_episode_starts_and_its_swap_is_due():
    pool = _pool().replace(size=jnp.int32(2))
    first = jnp.array([True, True, False, True])
    always = selfplay.draw(pool, first, jnp.int32(5), jax.random.PRNGKey(0), Hyper(latest=1.0))
    np.testing.assert_array_equal(always.opponent, selfplay.LATEST)
    np.testing.assert_array_equal(always.drawn_at, [5, 5, -(2**30), 5])  # env 2 is mid-episode: no draw
    never = selfplay.draw(pool, jnp.ones(4, bool), jnp.int32(5), jax.random.PRNGKey(0), Hyper(latest=0.0))
    assert set(np.asarray(never.opponent).tolist()) <= {0, 1}  # a filled slot, never the latest
    held = selfplay.draw(never, jnp.ones(4, bool), jnp.int32(9), jax.random.PRNGKey(1), Hyper(latest=1.0, swap=10.0))
    np.testing.assert_array_equal(held.opponent, never.opponent)  # 4 env steps since the draw, 10 due
    moved = selfplay.draw(never, jnp.ones(4, bool), jnp.int32(15), jax.random.PRNGKey(1), Hyper(latest=1.0, swap=10.0))
    np.testing.assert_array_equal(moved.opponent, selfplay.LATEST)


def test_a_snapshot_plays_seat_1_and_the_latest_learner_keeps_its_own_actions():
    pool = _pool(envs=3).replace(size=jnp.int32(2), opponent=jnp.array([selfplay.LATEST, 0, 1]))
    pool = pool.replace(actors={"w": pool.actors["w"].at[1].set(7.0)})
    policy = lambda actor, obs: jnp.broadcast_to(actor["w"][0], obs.shape[:2] + (2,))  # each snapshot's own constant
    acted = selfplay.seat_actions(pool, policy, jnp.zeros((3, 2, 5)), jnp.full((3, 2, 2), -1.0))
    np.testing.assert_array_equal(acted[:, 0], -1.0)  # seat 0 is always the learner
    np.testing.assert_array_equal(acted[:, 1, 0], [-1.0, 0.0, 7.0])


def test_the_elo_moves_only_against_snapshots_and_a_snapshot_keeps_the_rating_of_its_save():
    pool = _pool(envs=3).replace(opponent=jnp.array([0, 0, selfplay.LATEST]))
    won = jnp.array([[1.0, -1.0], [2.0, -2.0], [3.0, -3.0]])
    after = selfplay.after_step(pool, {"w": jnp.ones(2)}, jnp.int32(0), jnp.array([1.0, 0.0, 1.0]), won, Hyper(save=3.0))
    assert float(after.rating) == pytest.approx(1208.0)  # K 16 x (1 - 1/2), env 1 still playing, env 2 against itself
    both = selfplay.after_step(pool, {"w": jnp.ones(2)}, jnp.int32(0), jnp.ones(3), -won, Hyper(save=3.0))
    assert float(both.rating) == pytest.approx(1184.0)  # two losses at once: the summed changes
    assert int(after.size) == 1 and float(after.actors["w"][1, 0]) == 0.0  # env step 1 of 3: no snapshot yet
    saved = selfplay.after_step(after, {"w": jnp.full(2, 5.0)}, jnp.int32(2), jnp.zeros(3), won, Hyper(save=3.0))
    assert (int(saved.size), int(saved.next)) == (2, 2) and float(saved.actors["w"][1, 0]) == 5.0
    assert float(saved.elo[1]) == pytest.approx(1208.0)
    full = saved.replace(size=jnp.int32(3), next=jnp.int32(0))
    again = selfplay.after_step(full, {"w": jnp.full(2, 9.0)}, jnp.int32(5), jnp.zeros(3), won, Hyper(save=3.0))
    assert (int(again.size), int(again.next), float(again.actors["w"][0, 0])) == (3, 1, 9.0)  # over the oldest


@pytest.mark.parametrize("prioritized", [False, True])
def test_the_replay_writes_only_the_kept_rows_in_order(prioritized):
    buf = replay.init(8, 1, 3, 2, "agent", prioritized)
    rows = lambda v: replay.Transitions(obs=jnp.tile(v[:, None, None], (1, 1, 3)), action=jnp.tile(v[:, None, None], (1, 1, 2)),
                                        reward=v[:, None], next_obs=jnp.tile(v[:, None, None], (1, 1, 3)),
                                        terminated=jnp.zeros(len(v)), truncated=jnp.zeros(len(v)))
    buf = replay.add(buf, rows(jnp.arange(6.0)), jnp.array([True, False, True, True, False, False]))
    assert (int(buf.size), int(buf.insert)) == (3, 3)
    np.testing.assert_array_equal(buf.data.reward[:3, 0], [0.0, 2.0, 3.0])
    buf = replay.add(buf, rows(jnp.arange(10.0, 16.0)), jnp.array([True, True, True, True, False, True]))
    assert (int(buf.size), int(buf.insert)) == (8, 0)
    np.testing.assert_array_equal(buf.data.reward[:, 0], [0.0, 2.0, 3.0, 10.0, 11.0, 12.0, 13.0, 15.0])
    if prioritized:  # every written unit entered at the top priority, and only those
        np.testing.assert_array_equal(sumtree.leaves(buf.priorities.tree), 1.0)
        assert float(sumtree.total(buf.priorities.tree)) == 8.0


def test_self_play_is_refused_where_it_cannot_be_played():
    base = TINY.replace(env="evojax/slimevolley-2p")
    for changes, message in ((dict(algorithm="maddpg"), "needs a learner shared by both seats"),
                             (dict(pool_latest=1.5), "pool_latest=1.5: must be in"),
                             (dict(pool_save_every=0), "pool_save_every=0: must be a whole number"),
                             (dict(pool_swap_every=2.5), "pool_swap_every=2.5: must be a whole number")):
        with pytest.raises(ValueError, match=message):
            base.replace(opponent="pool", **changes)
    with pytest.raises(ValueError, match="opponent='pool': read with env=tennis-competitive/evojax/slimevolley-2p only"):
        Config(opponent="pool")
    with pytest.raises(ValueError, match="pool_window=3: read with opponent=pool only"):
        base.replace(pool_window=3)
