"""Digamma with a cheap derivative: the special functions of the Beta policy's gradients.

The Beta log-prob and entropy call digamma, whose derivative in JAX is `polygamma(1, x)`, a
Hurwitz-zeta series that XLA expands into hundreds of operations per element. In the
MAPPO update the backward pass of the UAV actor's Beta heads was the single most expensive
kernel (72 ms of a 370 ms minibatch step on `default`; BENCHMARKS.md). Here the derivative is
the trigamma function evaluated by recurrence and its asymptotic series, a few dozen
operations, accurate to float32 rounding for x > 0. The forward values are JAX's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array
from jax.scipy.special import digamma as _digamma

SHIFT = 6  # recurrence steps before the asymptotic series (its error at x >= 6: < 1e-10)


def trigamma(x: Array) -> Array:
    """psi_1(x) = d/dx digamma(x) for x > 0.

    Recurrence psi_1(x) = 1/x^2 + psi_1(x + 1) for SHIFT steps, then the asymptotic series
    psi_1(z) ~ 1/z + 1/(2 z^2) + 1/(6 z^3) - 1/(30 z^5) + 1/(42 z^7) - 1/(30 z^9) at
    z = x + SHIFT >= 6 (Abramowitz and Stegun 6.4.12 with the Bernoulli numbers).
    """
    x = jnp.asarray(x)
    head = sum(1.0 / (x + i) ** 2 for i in range(SHIFT))
    z = x + SHIFT
    w = 1.0 / (z * z)
    tail = (1.0 + (0.5 + (1.0 / 6.0 - w * (1.0 / 30.0 - w * (1.0 / 42.0 - w / 30.0))) / z) / z) / z
    return head + tail


@jax.custom_jvp
def digamma(x: Array) -> Array:
    """jax.scipy.special.digamma, differentiated by `trigamma`."""
    return _digamma(x)


@digamma.defjvp
def _digamma_jvp(primals: tuple[Array], tangents: tuple[Array]) -> tuple[Array, Array]:
    (x,), (t,) = primals, tangents
    return digamma(x), trigamma(x) * t
