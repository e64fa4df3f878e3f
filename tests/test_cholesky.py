"""Cholesky in XLA's ops on CPU (``jaxddpg.cholesky``, applied by the command lines and, as
they run, by tests/conftest.py): the factors to float rounding, from the lower triangle
alone, NaN where a matrix is not positive definite, no LAPACK call, and no hang where
jaxlib's LAPACK call fills XLA's thread pool and waits on it."""
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxddpg import cholesky


def _spd(n: int, batch: int = 64) -> np.ndarray:
    m = np.random.default_rng(n).standard_normal((batch, n, n))
    return m @ np.swapaxes(m, -1, -2) + n * np.eye(n)


@pytest.mark.parametrize("n", [1, 3, 9, cholesky.UNROLLED + 1])
def test_the_factors_are_choleskys_from_the_lower_triangle_and_nan_where_not_positive_definite(n):
    """Up to ``UNROLLED`` rows the unrolled loops, past it XLA's expansion."""
    a = _spd(n)
    a[1, n - 1, n - 1] = -1.0  # its last pivot is negative
    upper = np.triu(np.full((n, n), 7.0), 1)  # not read
    factor = jax.jit(lambda x: jax.lax.linalg.cholesky(x, symmetrize_input=False))
    x = jnp.asarray(np.tril(a) + upper, jnp.float32)
    got = np.asarray(factor(x))
    assert cholesky.inlined() and "potrf" not in factor.lower(x).compile().as_text()
    fine = np.delete(np.arange(len(a)), 1)
    expected = np.linalg.cholesky(a[fine])  # float64
    np.testing.assert_allclose(got[fine], expected, rtol=0, atol=2e-6 * np.abs(expected).max())
    assert np.isnan(got[1][np.tril_indices(n)]).all() and np.all(got[1][np.triu_indices(n, 1)] == 0)
    grad = jax.grad(lambda x: jnp.linalg.cholesky(x).sum())(x[0])
    assert bool(jnp.all(jnp.isfinite(grad)))


HANG = """
import jax, jax.numpy as jnp
from jaxddpg.devices import set_up_process, usable_cores
set_up_process()
k = 2 * usable_cores()  # concurrent factor calls per device: two per thread of XLA's pool
m = jax.random.normal(jax.random.PRNGKey(0), (jax.local_device_count(), k, 1024, 9, 9))
x = m @ jnp.swapaxes(m, -1, -2) + 9 * jnp.eye(9)

def body(c):
    i, x = c
    factors = [jnp.linalg.cholesky(x[j]) for j in range(k)]
    return i + 1, jnp.stack([f @ jnp.swapaxes(f, -1, -2) + 1e-3 * jnp.eye(9) for f in factors])

out = jax.pmap(lambda x: jax.lax.while_loop(lambda c: c[0] < 20, body, (0, x))[1])(x)
print(bool(jnp.all(jnp.isfinite(out))))
"""


def test_a_batch_that_hangs_lapacks_call_on_a_full_thread_pool_runs():
    """Twice as many concurrent factors of 1024 9 x 9 matrices (halfcheetah's) per device as
    the pool has threads: under jaxlib 0.10's LAPACK call this process waits forever at 0% CPU
    (every run on an idle 2-core machine; a race, so less often beside a busy process)."""
    done = subprocess.run([sys.executable, "-c", HANG], capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-1] == "True"
