"""Small dense linear algebra (6 x 6, 6 x 7) written as gathers, products and sums.

Under vmap on a GPU, jnp.linalg's det and solve become batched LU custom calls (with pivot and triangular-solve
kernels) per matrix and physics step; these unrolled forms fuse into the elementwise kernels around them.
"""

from __future__ import annotations

import functools
import itertools

import jax.numpy as jnp
import numpy as np


@functools.cache
def _laplace_levels(n: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """For k = 1 .. n - 1, the k-column subsets S of range(n) in lexicographic order and, per position t in S,
    the column S_t, the index of S without S_t among the (k - 1)-subsets and the sign (-1)^(k - 1 + t)."""
    levels, previous = [], {(): 0}
    for k in range(1, n):
        subsets = list(itertools.combinations(range(n), k))
        columns = np.array(subsets)
        rest = np.array([[previous[s[:t] + s[t + 1:]] for t in range(k)] for s in subsets])
        signs = (-1.0) ** (k - 1 + np.arange(k))
        levels.append((columns, rest, signs))
        previous = {s: i for i, s in enumerate(subsets)}
    return levels


def signed_minors(a: jnp.ndarray) -> jnp.ndarray:
    """m_i = (-1)^i det(a without column i) of an (n - 1, n) matrix a: a m = 0 and |m|^2 = det(a a^T)
    (Cauchy-Binet). Laplace expansion along the rows: step k forms every k x k minor of the first k rows."""
    n = a.shape[-1]
    minors = jnp.ones(1, a.dtype)
    for k, (columns, rest, signs) in enumerate(_laplace_levels(n), start=1):
        minors = jnp.sum(jnp.asarray(signs, a.dtype) * a[k - 1, columns] * minors[rest], axis=1)
    return jnp.asarray((-1.0) ** np.arange(n), a.dtype) * minors[::-1]  # subset i of the last step lacks n - 1 - i


def spd_solve(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """x = a^-1 b for a symmetric positive definite (n, n) a and an (n, k) b: a = L L^T, then L y = b, L^T x = y."""
    n = a.shape[-1]
    below = np.arange(n)
    l = jnp.zeros((n, 0), a.dtype)
    for j in range(n):
        column = a[:, j] - jnp.sum(l * l[j], axis=1)
        l = jnp.concatenate([l, jnp.where(below >= j, column / jnp.sqrt(column[j]), 0.0)[:, None]], axis=1)
    y = jnp.zeros((0, b.shape[1]), b.dtype)
    for i in range(n):
        y = jnp.concatenate([y, ((b[i] - jnp.sum(l[i, :i, None] * y, axis=0)) / l[i, i])[None]])
    x = jnp.zeros((0, b.shape[1]), b.dtype)
    for i in reversed(range(n)):
        x = jnp.concatenate([((y[i] - jnp.sum(l[i + 1:, i, None] * x, axis=0)) / l[i, i])[None], x])
    return x
