"""Small dense linear algebra (6 x 6, 6 x 7) without jnp.linalg's factorisations.

Under vmap on a GPU, jnp.linalg's det and solve become batched LU custom calls (with pivot and triangular-solve
kernels) per matrix and physics step. The minors are a Laplace expansion of gathers, products and sums, six
levels for a 6 x 7 matrix; the Cholesky solve is written entry by entry, elementwise over the batch, so that XLA
fuses it into a few kernels (its vectorised recursion left a kernel per column and row on an H100; the minors'
entry-by-entry form, 848 equations, made the controller's compile on a CPU a fifth slower: benchmarks/RESULTS.md,
"Kernels of one step").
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
    l = [[None] * n for _ in range(n)]
    for j in range(n):
        diagonal = a[j, j]
        for k in range(j):
            diagonal = diagonal - l[j][k] * l[j][k]
        l[j][j] = jnp.sqrt(diagonal)
        for i in range(j + 1, n):
            entry = a[i, j]
            for k in range(j):
                entry = entry - l[i][k] * l[j][k]
            l[i][j] = entry / l[j][j]
    y = []
    for i in range(n):
        row = b[i]
        for k in range(i):
            row = row - l[i][k] * y[k]
        y.append(row / l[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        row = y[i]
        for k in range(i + 1, n):
            row = row - l[k][i] * x[k]
        x[i] = row / l[i][i]
    return jnp.stack(x)
