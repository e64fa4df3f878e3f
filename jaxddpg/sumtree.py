"""A sum tree over non-negative leaf values, as pure functions on one flat array: batched
O(log N) writes and proportional draws, the structure prioritised replay samples from.

The tree is ``(2 * L,)`` float32 with ``L`` the leaf count rounded up to a power of two:
node 1 is the root, node ``i``'s children are ``2i`` and ``2i + 1``, leaf ``j`` is node
``L + j`` (node 0 is unused). Unused leaves hold 0 and are never drawn.

Float32 drift: trees that push each write up the path as a delta (``node += new - old``)
accumulate rounding error in every ancestor, so after millions of writes the root no longer
equals the sum of the leaves and draws near the end of the range land on wrong or empty
leaves. Here a write recomputes each ancestor from its two children, so every internal node is
always exactly the float32 sum of its children and the root differs from the exact sum of the
leaves by at most ``depth * 2**-24`` of it, however many writes came before
(tests/test_prioritized.py runs 10^6 of them).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def init(leaves: int) -> jax.Array:
    """An all-zero tree with room for ``leaves`` leaves."""
    if leaves < 1:
        raise ValueError(f"a sum tree needs >= 1 leaf, got {leaves}")
    return jnp.zeros((2 * _width(leaves),), jnp.float32)


def _width(leaves: int) -> int:
    return 1 << max(leaves - 1, 0).bit_length()


def depth(tree: jax.Array) -> int:
    """Levels below the root (log2 of the leaf width)."""
    return (tree.shape[0] // 2).bit_length() - 1


def total(tree: jax.Array) -> jax.Array:
    """The root: the sum of all leaves."""
    return tree[1]


def leaves(tree: jax.Array) -> jax.Array:
    """All ``L`` leaf values (L: the power-of-two width)."""
    return tree[tree.shape[0] // 2:]


def get(tree: jax.Array, index: jax.Array) -> jax.Array:
    """Leaf values at ``index`` (B,)."""
    return tree[tree.shape[0] // 2 + index]


def write(tree: jax.Array, index: jax.Array, values: jax.Array) -> jax.Array:
    """Writes ``values`` (B,) at leaves ``index`` (B,), then recomputes their ancestors level
    by level from the children. A leaf named twice keeps one of its values (the ancestors
    agree with whichever it keeps)."""
    width = tree.shape[0] // 2
    node = width + index
    tree = tree.at[node].set(values.astype(tree.dtype))

    def level(_, carry):
        tree, node = carry
        node = node // 2
        return tree.at[node].set(tree[2 * node] + tree[2 * node + 1]), node

    return jax.lax.fori_loop(0, depth(tree), level, (tree, node))[0]


def find(tree: jax.Array, target: jax.Array) -> jax.Array:
    """For each ``target`` (B,) in [0, total), the leaf whose prefix-sum interval holds it.

    The descent goes right only into a subtree with a positive sum, so it always ends on a
    leaf with a positive value, even where rounding puts a target at or past the total."""
    width = tree.shape[0] // 2

    def level(_, carry):
        node, u = carry
        left, right = tree[2 * node], tree[2 * node + 1]
        go_right = (u >= left) & (right > 0)
        return 2 * node + go_right, jnp.where(go_right, u - left, u)

    node, _ = jax.lax.fori_loop(0, depth(tree), level, (jnp.ones_like(target, jnp.int32), target))
    return node - width


def sample(tree: jax.Array, key: jax.Array, batch_size: int) -> jax.Array:
    """``batch_size`` leaves drawn with probability proportional to their values, stratified:
    draw ``i`` falls in the ``i``-th of ``batch_size`` equal slices of the total (Schaul et
    al. 2016): each leaf's expected count in the batch is ``batch_size`` times its share of
    the total, with less spread than independent draws."""
    u = (jnp.arange(batch_size) + jax.random.uniform(key, (batch_size,))) * (total(tree) / batch_size)
    return find(tree, u)
