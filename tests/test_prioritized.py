"""Prioritised replay: the sum tree (drift, draws), importance weights, the max-priority
insert, the refresh from TD errors (training with it, for every algorithm:
tests/test_guarantees.py)."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from envs.registry import ENVS
from jaxddpg import replay, sumtree
from jaxddpg.loop import make_chunks
from jaxddpg.runner import run
import shared


def test_a_million_writes_leave_the_root_equal_to_the_sum_of_the_leaves():
    n, batch, writes = 1 << 17, 512, 2000  # 1,024,000 leaf writes, values over ~8 orders of magnitude

    @jax.jit
    def churn(tree):
        def body(i, tree):
            k1, k2 = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(0), i))
            index = (jax.random.randint(k1, (), 0, n) + 255 * jnp.arange(batch)) % n
            return sumtree.write(tree, index, jnp.exp(3.0 * jax.random.normal(k2, (batch,))))
        return jax.lax.fori_loop(0, writes, body, tree)

    tree = np.asarray(churn(sumtree.init(n)))
    exact = np.sum(sumtree.leaves(tree).astype(np.float64))
    # The stated tolerance: pairwise float32 rounding over the tree's depth.
    assert abs(float(sumtree.total(tree)) - exact) <= sumtree.depth(tree) * 2.0**-24 * exact
    # and the invariant that guarantees it: every internal node is exactly its children's float32 sum
    nodes = np.arange(1, n)
    np.testing.assert_array_equal(tree[nodes], (tree[2 * nodes] + tree[2 * nodes + 1]).astype(np.float32))


def test_draws_follow_the_priorities_and_never_hit_an_empty_leaf():
    values = np.array([0.5, 4.0, 0.0, 1.0, 2.5, 0.0, 0.01, 8.0, 3.0, 1.0], np.float32)  # 10 of 16 leaves used
    tree = sumtree.write(sumtree.init(len(values)), jnp.arange(len(values)), jnp.asarray(values))
    draws = np.asarray(jax.jit(lambda k: sumtree.sample(tree, k, 200_000))(jax.random.PRNGKey(1)))
    counts = np.bincount(draws, minlength=16)
    assert counts[len(values):].sum() == 0 and counts[:len(values)][values == 0].sum() == 0
    used = values > 0
    expected = values[used].astype(np.float64) / values.astype(np.float64).sum() * len(draws)
    assert stats.chisquare(counts[:len(values)][used], expected).pvalue > 1e-3
    # targets at or past the total (float rounding) still land on a used leaf
    edge = sumtree.find(tree, jnp.array([0.0, float(sumtree.total(tree)), float(sumtree.total(tree)) * 1.0001]))
    assert all(values[int(i)] > 0 for i in edge)


def _rows(k, start=0):
    r = jnp.arange(start, start + k, dtype=jnp.float32)
    per_agent = jnp.stack([r, r + 0.1], axis=1)
    return replay.Transitions(obs=jnp.tile(per_agent[..., None], (1, 1, 3)), action=jnp.zeros((k, 2, 2)), reward=per_agent,
                              next_obs=jnp.zeros((k, 2, 3)), terminated=jnp.zeros(k), truncated=jnp.zeros(k))


@pytest.mark.parametrize("unit", ["agent", "row"])
def test_new_transitions_enter_at_the_largest_priority_so_far(unit):
    buf = replay.add(replay.init(8, 2, 3, 2, unit, prioritized=True), _rows(3))
    per_row = 2 if unit == "agent" else 1
    leaves = lambda b: np.asarray(sumtree.leaves(b.priorities.tree))[: 8 * per_row]
    np.testing.assert_array_equal(leaves(buf), [1.0] * 3 * per_row + [0.0] * 5 * per_row)  # p_1 = 1
    alpha, eps = 0.5, 1e-6
    buf = replay.reprioritise(buf, jnp.array([0, 1]), jnp.array([-8.0, 0.0]), alpha, eps)
    assert float(buf.priorities.top) == pytest.approx((8.0 + eps) ** alpha)
    np.testing.assert_allclose(leaves(buf)[:2], [(8.0 + eps) ** alpha, eps**alpha], rtol=1e-6)
    buf = replay.add(buf, _rows(2, start=3))  # rows 3 and 4 enter at the top priority
    np.testing.assert_allclose(leaves(buf)[3 * per_row: 5 * per_row], (8.0 + eps) ** alpha, rtol=1e-6)
    # and the ring's overwrite of a row replaces its units' priorities too
    buf = replay.add(buf, _rows(4, start=5))  # rows 5..8 -> slots 5, 6, 7, 0
    assert leaves(buf)[0] == pytest.approx((8.0 + eps) ** alpha)
    # a draw names units: with "agent" units, unit 2r + a is agent a of row r
    got = replay.gather(buf, jnp.array([0, 3]))
    if unit == "agent":
        np.testing.assert_allclose(got.reward, [8.0, 1.1])  # slot 0 now holds row 8; unit 3 is agent 1 of row 1
    else:
        np.testing.assert_allclose(got.reward, [[8.0, 8.1], [3.0, 3.1]])


def test_importance_weights_are_normalised_inverse_probabilities():
    buf = replay.add(replay.init(4, 2, 3, 2, "row", prioritized=True), _rows(4))
    p = jnp.array([1.0, 2.0, 3.0, 4.0])
    buf = buf.replace(priorities=buf.priorities.replace(tree=sumtree.write(buf.priorities.tree, jnp.arange(4), p)))
    index, weight = replay.draw(buf, jax.random.PRNGKey(0), 2000, beta=0.5)
    share = np.asarray(p)[np.asarray(index)] / 10.0
    w = (4 * share) ** -0.5
    np.testing.assert_allclose(weight, w / w.max(), rtol=1e-5)
    assert float(weight.max()) == 1.0 and float(weight.min()) == pytest.approx((4 * 0.4) ** -0.5 / (4 * 0.1) ** -0.5, rel=1e-5)
    flat = replay.draw(buf, jax.random.PRNGKey(0), 8, beta=0.0)[1]
    np.testing.assert_array_equal(flat, 1.0)  # beta 0: no correction
    uniform = replay.add(replay.init(4, 2, 3, 2, "row"), _rows(4))
    assert replay.draw(uniform, jax.random.PRNGKey(0), 8)[1] is None


TINY = shared.TINY.replace(replay="prioritized")


def test_alpha_zero_keeps_every_priority_equal():
    c = shared.PRIORITIZED.replace(per_alpha=0.0)  # traced: the programs of the test above
    r = run(c, shared.keys(), progress=False, stop_when_solved=False)
    tree = np.asarray(r.carry.replay.priorities.tree)[0]
    leaves = np.asarray(sumtree.leaves(tree))[: int(r.carry.replay.size[0]) * ENVS[c.env].num_agents]  # ddpg: agent units
    np.testing.assert_array_equal(leaves, 1.0)  # p ** 0: every unit equally likely


def test_a_skipped_update_writes_the_priorities_back_unchanged():
    buf = replay.add(replay.init(64, 2, 3, 2, "agent", prioritized=True), _rows(40))
    buf = replay.reprioritise(buf, jnp.arange(0, 80, 3), jnp.linspace(-3.0, 5.0, 27), 0.6, 1e-6)
    index = jnp.array([0, 3, 3, 7, 50, 79])  # repeats and units refreshed before
    skipped = replay.reprioritise(buf, index, jnp.full(6, 100.0), 0.6, 1e-6, where=False)
    np.testing.assert_array_equal(np.asarray(skipped.priorities.tree), np.asarray(buf.priorities.tree))
    assert float(skipped.priorities.top) == float(buf.priorities.top)
    applied = replay.reprioritise(buf, index, jnp.full(6, 100.0), 0.6, 1e-6, where=True)
    assert float(sumtree.get(applied.priorities.tree, jnp.array([50]))[0]) == pytest.approx(100.0**0.6, rel=1e-5)


def test_the_compiled_env_step_never_copies_the_priority_tree():
    # a tree carried through the cond that gates the updates was copied whole twice an env step
    c = TINY.replace(buffer_size=1 << 14)
    chunks = make_chunks(c)
    carry = jax.eval_shape(chunks.init, jax.random.PRNGKey(0))
    tree = carry.replay.priorities.tree.shape[0]
    run = lambda cr: chunks.run(cr, None, 4, jnp.int32(4), jnp.bool_(True))  # as the runner calls it: a guarded step
    text = jax.jit(run, donate_argnums=0).lower(carry).compile().as_text()
    assert f"f32[{tree}]" in text
    assert f"f32[{tree}]{{0}} copy(" not in text
