"""Cholesky factors of small matrices in XLA's own ops on CPU, instead of jaxlib's LAPACK call.

MuJoCo's mjx (under Brax's envs) factors each env's mass matrix, and the Newton solver's
Hessian, at every physics step: a batch of small matrices, one per env. jaxlib 0.10's CPU
``potrf`` call spreads a large batch over XLA's intra-op thread pool and waits for it; when
as many of these calls run at once as the pool has threads (two devices' programs on a
2-core machine, or independent branches of one program), every pool thread waits and the
process hangs at 0% CPU (``docs/results.md``, "Cholesky on CPU"). Written out in XLA's
ops, a factor is one fused kernel over the batch: no call and no wait.
Matrices past ``UNROLLED`` rows, and complex ones, go to XLA's own Cholesky expansion,
which also runs without the pool. The factors equal LAPACK's to float rounding, so the
numbers of a Brax env change in the last bits; a process-wide lowering, applied by
``devices.use_cpu_lowerings`` (the command lines), as the threefry lowering is.
"""
from __future__ import annotations

import jax.numpy as jnp

UNROLLED = 16
"""The largest matrix factored by the unrolled loops (its ops grow as n^3 / 6)."""


def factor(a: jnp.ndarray) -> jnp.ndarray:
    """The lower Cholesky factor of each matrix of ``a`` (..., n, n), from its lower triangle
    (the upper is not read), with zeros above the diagonal; a matrix that is not positive
    definite (a pivot <= 0 or NaN) comes back all NaN, as jaxlib's LAPACK call returns it."""
    n = a.shape[-1]
    low: dict[tuple[int, int], jnp.ndarray] = {}
    pivots = []
    for j in range(n):
        pivot = a[..., j, j]
        for k in range(j):
            pivot = pivot - low[j, k] * low[j, k]
        pivots.append(pivot)
        low[j, j] = jnp.sqrt(pivot)
        for i in range(j + 1, n):
            entry = a[..., i, j]
            for k in range(j):
                entry = entry - low[i, k] * low[j, k]
            low[i, j] = entry / low[j, j]
    zero = jnp.zeros_like(a[..., 0, 0])
    out = jnp.stack([jnp.stack([low.get((i, j), zero) for j in range(n)], -1) for i in range(n)], -2)
    definite = jnp.all(jnp.stack(pivots, -1) > 0, -1)
    return jnp.where(definite[..., None, None], out, jnp.nan)


def _lowering(ctx, operand):
    from jax._src.interpreters import mlir
    from jax._src.lax import linalg

    aval, = ctx.avals_in
    if aval.shape[-1] <= UNROLLED and jnp.issubdtype(aval.dtype, jnp.floating):
        return mlir.lower_fun(factor, multiple_results=False)(ctx, operand)
    return linalg._cholesky_lowering(ctx, operand)


def inline_on_cpu() -> bool:
    """Lowers ``lax.linalg.cholesky`` on CPU to ``factor`` (or XLA's expansion) for the rest
    of the process. It uses JAX internals; where they are missing (another JAX version),
    nothing changes. Returns whether it applied."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.lax import linalg

        linalg._cholesky_lowering  # noqa: B018 (the fallback rule must exist)
        mlir.register_lowering(linalg.cholesky_p, _lowering, platform="cpu")
    except (ImportError, AttributeError):
        return False
    return True


def inlined() -> bool:
    """Whether this process lowers Cholesky on CPU as ``inline_on_cpu`` does: another program,
    so the kept programs' key holds it."""
    try:
        from jax._src.interpreters import mlir
        from jax._src.lax import linalg

        entry = mlir._platform_specific_lowerings["cpu"].get(linalg.cholesky_p)
        return getattr(entry, "rule", None) is _lowering
    except (ImportError, AttributeError, KeyError):
        return False
