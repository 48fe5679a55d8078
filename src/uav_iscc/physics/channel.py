"""Rician MIMO channel between MUs and UAVs, eqs. (7) and (10).

Both ends carry a half-wavelength ULA along the ground x-axis. The steering phase of
antenna n is pi * n * u, where u = sin(xi) is the direction cosine of the path along
the array axis (u = dx / d).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array, lax

from uav_iscc.params import EnvParams
from uav_iscc.physics.linalg import materialize

MIN_DISTANCE_M = 1.0  # reference distance of rho: closer pairs are treated as 1 m apart


def steering_vector(u: Array, n: int) -> Array:
    """Eq. (10): a(xi) = [1, e^{j pi u}, ..., e^{j pi u (n-1)}], spacing lambda/2.

    u: [...] direction cosine -> [..., n] complex. The powers of e^{j pi u} are built by
    complex multiplication (one cos and one sin per path instead of n of each).
    """
    theta = jnp.pi * u
    c, s = jnp.cos(theta), jnp.sin(theta)
    re, im = [jnp.ones_like(c)], [jnp.zeros_like(c)]
    for _ in range(n - 1):
        re.append(re[-1] * c - im[-1] * s)
        im.append(re[-2] * s + im[-1] * c)
    return lax.complex(jnp.stack(re, axis=-1), jnp.stack(im, axis=-1))


def path_gain(dist2: Array, params: EnvParams) -> Array:
    """Eq. (7) large-scale factor rho / d^2 (power), d clamped to >= 1 m."""
    return params.channel_gain / jnp.maximum(dist2, MIN_DISTANCE_M**2)


def mu_uav_geometry(mu_pos: Array, uav_pos: Array, params: EnvParams) -> tuple[Array, Array, Array]:
    """Squared 3-D distances and direction cosines for every (MU k, UAV m) pair.

    mu_pos: [K, 2], uav_pos: [M, 2] -> d2 [K, M], u_uav [K, M] (seen at the UAV array,
    towards the MU), u_mu [K, M] (seen at the MU array, towards the UAV).
    """
    dxy = uav_pos[None, :, :] - mu_pos[:, None, :]
    d2 = jnp.sum(dxy**2, axis=-1) + params.altitude_m**2
    d = jnp.sqrt(d2)
    u_mu = dxy[..., 0] / d
    return d2, -u_mu, u_mu


def complex_normal(key: Array, shape: tuple[int, ...]) -> Array:
    """i.i.d. CN(0, 1) samples, stored once (`linalg.materialize`)."""
    re_im = materialize(jax.random.normal(key, (2, *shape)) * jnp.sqrt(0.5))
    return lax.complex(re_im[0], re_im[1])


def los_component(u_rx: Array, u_tx: Array, n_rx: int, n_tx: int) -> Array:
    """H_bar = a_R(u_rx) a_T(u_tx)^H: [...] -> [..., n_rx, n_tx]."""
    a_r = steering_vector(u_rx, n_rx)
    a_t = steering_vector(u_tx, n_tx)
    return a_r[..., :, None] * jnp.conj(a_t[..., None, :])


def rician_channel(key: Array, mu_pos: Array, uav_pos: Array, params: EnvParams) -> Array:
    """Eq. (7): H_{k,m} = sqrt(rho/d^2) (sqrt(e/(e+1)) H_bar + sqrt(1/(e+1)) H_tilde).

    Draws the full fading of every pair: [K, M, W_R, W_T] complex. The environment uses
    the cheaper but equivalent `comm.effective_channels`; this is its reference.
    """
    d2, u_uav, u_mu = mu_uav_geometry(mu_pos, uav_pos, params)
    eps = params.rician_k
    h_bar = los_component(u_uav, u_mu, params.uav_antennas, params.mu_antennas)
    h_tilde = complex_normal(key, h_bar.shape)
    scale = jnp.sqrt(path_gain(d2, params))[..., None, None]
    return scale * (jnp.sqrt(eps / (eps + 1)) * h_bar + jnp.sqrt(1 / (eps + 1)) * h_tilde)
