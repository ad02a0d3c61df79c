"""The unrolled small-matrix routines in float32 against NumPy's LAPACK in float64."""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_debris import linalg

EPS32 = float(np.finfo(np.float32).eps)


def test_signed_minors_match_float64_determinants():
    """(-1)^i det(a without column i) for 6 x 7 matrices, full rank and a singular value 1e-4 from rank 5, within
    8 float32 ulps of Hadamard's bound prod_i |row_i| (which bounds every minor)."""
    rng = np.random.default_rng(0)
    u, s, vt = np.linalg.svd(rng.normal(size=(200, 6, 7)), full_matrices=False)
    s[100:, -1] *= 1e-4
    a = np.einsum("bij,bj,bjk->bik", u, s, vt)
    expected = np.array([[(-1) ** i * np.linalg.det(np.delete(x, i, axis=1)) for i in range(7)] for x in a])
    minors = np.asarray(jax.jit(jax.vmap(linalg.signed_minors))(jnp.asarray(a, jnp.float32)), np.float64)
    hadamard = np.prod(np.linalg.norm(a, axis=2), axis=1, keepdims=True)
    assert np.abs(minors - expected).max(axis=1).min() > 0  # float32 rounding was there to measure
    np.testing.assert_array_less(np.abs(minors - expected) / hadamard, 8 * EPS32)


def test_spd_solve_matches_float64_solve():
    """a^-1 b for symmetric positive definite 6 x 6 a of condition number 10, 1e3 and 1e5 and 6 x 7 b: relative
    error at most cond(a) eps, the order of the forward error bound of a backward-stable solve."""
    rng = np.random.default_rng(1)
    solve = jax.jit(jax.vmap(linalg.spd_solve))
    for cond in (1e1, 1e3, 1e5):
        q, _ = np.linalg.qr(rng.normal(size=(50, 6, 6)))
        a = np.einsum("bij,j,bkj->bik", q, np.geomspace(1.0, 1.0 / cond, 6), q)
        b = rng.normal(size=(50, 6, 7))
        expected = np.linalg.solve(a, b)
        x = np.asarray(solve(jnp.asarray(a, jnp.float32), jnp.asarray(b, jnp.float32)), np.float64)
        error = np.abs(x - expected).max(axis=(1, 2)) / np.abs(expected).max(axis=(1, 2))
        assert error.max() < cond * EPS32, cond
