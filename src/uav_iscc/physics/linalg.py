"""Small complex helpers and Hermitian solves, unrolled over the (static) antenna count.

Batched LAPACK calls on 4x4 matrices are dominated by per-call overhead on CPU, and
XLA's complex `abs` and division are slow generic paths. Everything here is plain
real arithmetic on the real and imaginary parts, which XLA fuses and vectorises.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array, lax


def abs2(z: Array) -> Array:
    """|z|^2 without the overflow-guarded hypot of `jnp.abs`."""
    return z.real**2 + z.imag**2


def scale(z: Array, r: Array) -> Array:
    """Complex z times real r, as two real products."""
    return lax.complex(z.real * r, z.imag * r)


def norm(v: Array) -> Array:
    """Euclidean norm over the last axis of a complex vector, keepdims."""
    return jnp.sqrt(jnp.sum(abs2(v), axis=-1, keepdims=True))


def inverse_quadratic_form(N: Array, g: Array) -> Array:
    """g^H N^{-1} g for Hermitian positive-definite N.

    N: [..., W, W] complex, g: [..., W] complex -> [...] real.
    Cholesky N = L L^H, then y = L^{-1} g and g^H N^{-1} g = ||y||^2.
    """
    n = N.shape[-1]
    L: list[list[Array]] = [[jnp.zeros(())] * n for _ in range(n)]
    inv_diag: list[Array] = []
    for j in range(n):
        d = N[..., j, j].real
        for k in range(j):
            d = d - abs2(L[j][k])
        inv = lax.rsqrt(jnp.maximum(d, 1e-30))
        inv_diag.append(inv)
        for i in range(j + 1, n):
            s = N[..., i, j]
            for k in range(j):
                s = s - L[i][k] * jnp.conj(L[j][k])
            L[i][j] = scale(s, inv)
    quad = jnp.zeros(g.shape[:-1], dtype=g.real.dtype)
    ys: list[Array] = []
    for i in range(n):
        s = g[..., i]
        for k in range(i):
            s = s - L[i][k] * ys[k]
        y = scale(s, inv_diag[i])
        ys.append(y)
        quad = quad + abs2(y)
    return quad


def materialize(x: Array) -> Array:
    """x, stored once rather than recomputed by each consumer (exact: x + 0 = x).

    XLA:CPU strips `lax.optimization_barrier` before fusion. An expensive elementwise
    producer, such as the erf_inv that turns random bits into normals, is then fused
    into every consumer and recomputed once per read: an outer product or a Gram matrix
    reads each element W times, which made the normals of a slot cost several times their
    draw. A reduction is never fused into its consumers, so summing x with zeros over a
    new axis of two makes XLA store it.
    """
    return jnp.sum(jnp.stack([x, jnp.zeros_like(x)]), axis=0)


def outer(a: Array, b: Array) -> Array:
    """a b^H for [..., W] complex vectors -> [..., W, W]."""
    return a[..., :, None] * jnp.conj(b[..., None, :])
