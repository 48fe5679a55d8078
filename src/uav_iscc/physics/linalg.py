"""Small Hermitian solves, unrolled over the (static) antenna count.

Batched LAPACK calls on 4x4 matrices are dominated by per-call overhead on CPU; an
unrolled Cholesky is plain elementwise arithmetic that XLA fuses and vectorises.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def inverse_quadratic_form(N: Array, g: Array) -> Array:
    """g^H N^{-1} g for Hermitian positive-definite N.

    N: [..., W, W] complex, g: [..., W] complex -> [...] real.
    Cholesky N = L L^H, then y = L^{-1} g and g^H N^{-1} g = ||y||^2.
    """
    n = N.shape[-1]
    L: list[list[Array | None]] = [[None] * n for _ in range(n)]
    for j in range(n):
        d = N[..., j, j].real
        for k in range(j):
            d = d - jnp.abs(L[j][k]) ** 2  # type: ignore[arg-type]
        ljj = jnp.sqrt(jnp.maximum(d, 1e-30))
        L[j][j] = ljj
        for i in range(j + 1, n):
            s = N[..., i, j]
            for k in range(j):
                s = s - L[i][k] * jnp.conj(L[j][k])  # type: ignore[operator]
            L[i][j] = s / ljj
    quad = jnp.zeros(g.shape[:-1], dtype=g.real.dtype)
    ys: list[Array] = []
    for i in range(n):
        s = g[..., i]
        for k in range(i):
            s = s - L[i][k] * ys[k]  # type: ignore[operator]
        y = s / L[i][i]
        ys.append(y)
        quad = quad + jnp.abs(y) ** 2
    return quad


def outer(a: Array, b: Array) -> Array:
    """a b^H for [..., W] complex vectors -> [..., W, W]."""
    return a[..., :, None] * jnp.conj(b[..., None, :])
