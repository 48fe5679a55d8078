"""Uplink: MU precoding, effective channels and MMSE-SIC rates, eqs. (11)-(14).

Each MU sends one stream at P_k = P_max with the precoder v_k that is matched to its
serving UAV (the dominant right singular vector of H_{k,m}). UAV m decodes its MUs by
MMSE-SIC, strongest effective channel first. A stream sees as interference the
not-yet-decoded MUs of its UAV, every transmitting MU of the other UAVs, the radar
echoes at the UAV, and noise. All MUs share the bandwidth B.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc.params import EnvParams
from uav_iscc.physics import channel
from uav_iscc.physics.linalg import inverse_quadratic_form


def dominant_right_singular_vector(H: Array, v0: Array, iterations: int) -> Array:
    """Single-stream optimal precoder: argmax_{||v||=1} ||H v||, by power iteration on H^H H.

    H: [..., W_R, W_T], v0: [..., W_T] start (the LOS transmit steering vector) -> [..., W_T].
    """
    # Broadcast-and-sum rather than einsum: tiny batched matmuls are slow on XLA CPU.
    gram = jnp.sum(jnp.conj(H)[..., :, :, None] * H[..., :, None, :], axis=-3)
    v = v0 / _norm(v0)
    for _ in range(iterations):
        v = jnp.sum(gram * v[..., None, :], axis=-1)
        v = v / jnp.maximum(_norm(v), 1e-30)
    return v


def _norm(v: Array) -> Array:
    return jnp.sqrt(jnp.sum(jnp.abs(v) ** 2, axis=-1, keepdims=True))


def effective_channels(
    key: Array, mu_pos: Array, uav_pos: Array, serving: Array, params: EnvParams
) -> Array:
    """g_{i,j} = H_{i,j} v_i for every MU i and UAV j: [K, M, W_R] complex.

    serving: [K] int, the UAV whose channel fixes MU i's precoder (any valid index for a
    silent MU). Only the serving pair needs its full W_R x W_T fading; for j != serving
    the NLOS part H_tilde_{i,j} v_i is CN(0, I) because v_i is a unit vector independent
    of H_tilde_{i,j}. Drawing W_R instead of W_R*W_T normals there is exact in
    distribution and ~2.5x cheaper (docs/model.md).
    """
    K, M, WR, WT = params.num_mus, params.num_uavs, params.uav_antennas, params.mu_antennas
    eps = params.rician_k
    c_los, c_nlos = jnp.sqrt(eps / (eps + 1)), jnp.sqrt(1 / (eps + 1))
    d2, u_uav, u_mu = channel.mu_uav_geometry(mu_pos, uav_pos, params)
    amp = jnp.sqrt(channel.path_gain(d2, params))  # [K, M]
    a_r = channel.steering_vector(u_uav, WR)  # [K, M, WR]
    a_t = channel.steering_vector(u_mu, WT)  # [K, M, WT]
    k_serv, k_other = jax.random.split(key)
    idx = jnp.arange(K)
    # Full channel to the serving UAV, eq. (7).
    h_bar_s = a_r[idx, serving][:, :, None] * jnp.conj(a_t[idx, serving])[:, None, :]
    h_s = amp[idx, serving][:, None, None] * (
        c_los * h_bar_s + c_nlos * channel.complex_normal(k_serv, (K, WR, WT))
    )
    v = dominant_right_singular_vector(h_s, a_t[idx, serving], params.power_iterations)
    # Every pair through v_i: LOS part is rank one, a_R (a_T^H v).
    los = a_r * jnp.sum(jnp.conj(a_t) * v[:, None, :], axis=-1)[..., None]
    g = amp[..., None] * (c_los * los + c_nlos * channel.complex_normal(k_other, (K, M, WR)))
    g_serv = jnp.sum(h_s * v[:, None, :], axis=-1)
    is_serving = (jnp.arange(M)[None, :] == serving[:, None])[..., None]
    return jnp.where(is_serving, g_serv[:, None, :], g)


def sic_sinr(
    g: Array, serving: Array, active: Array, params: EnvParams, extra_cov: Array
) -> Array:
    """Eqs. (12)-(13) with MMSE-SIC: post-combining SINR of every MU's stream.

    g: [K, M, W_R] effective channels; serving: [K] int; active: [K] bool (transmits);
    extra_cov: [M, W_R, W_R] radar interference covariance at each UAV.
    The MMSE combiner w = N^{-1} g gives SINR = P g^H N^{-1} g, with N the covariance of
    noise, radar echoes, undecoded same-UAV streams and all other-UAV streams.
    Returns [K]; 0 for inactive MUs.
    """
    K = params.num_mus
    P = params.mu_power_w
    idx = jnp.arange(K)
    g_own = g[idx, serving]  # [K, W]
    strength = jnp.sum(jnp.abs(g_own) ** 2, axis=-1)
    same = serving[:, None] == serving[None, :]
    # i is decoded after k (so interferes with k) when it is weaker; ties by index.
    later = (strength[None, :] < strength[:, None]) | (
        (strength[None, :] == strength[:, None]) & (idx[None, :] > idx[:, None])
    )
    interferes = active[None, :] & (idx[None, :] != idx[:, None]) & (~same | later)  # [k, i]
    g_at = jnp.swapaxes(g[:, serving], 0, 1)  # [k, i, W]: MU i's signal at k's UAV
    weights = P * interferes.astype(g.real.dtype)
    N = jnp.sum(
        weights[:, :, None, None] * g_at[..., :, None] * jnp.conj(g_at[..., None, :]), axis=1
    )
    N = N + extra_cov[serving] + params.noise_w * jnp.eye(g.shape[-1])
    sinr = P * inverse_quadratic_form(N, g_own)
    return jnp.where(active, sinr, 0.0)


def shannon_rate(sinr: Array, params: EnvParams) -> Array:
    """Eq. (14) for a single stream: R = B log2(1 + SINR) in bit/s."""
    return params.bandwidth_hz * jnp.log2(1.0 + sinr)

