"""Uplink: MU precoding, effective channels and MMSE-SIC rates, eqs. (11)-(14).

Each MU sends one stream at P_k = P_max with the precoder v_k that is matched to its
serving UAV (the dominant right singular vector of H_{k,m}). UAV m decodes its MUs by
MMSE-SIC, strongest effective channel first. A stream sees as interference the
not-yet-decoded MUs of its UAV, every transmitting MU of the other UAVs, the radar
echoes at the UAV, and noise. All MUs share the bandwidth B.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from uav_iscc.params import EnvParams
from uav_iscc.physics import channel
from uav_iscc.physics.linalg import abs2, inverse_quadratic_form, norm, outer, scale


def dominant_right_singular_vector(H: Array, v0: Array, iterations: int) -> Array:
    """Single-stream optimal precoder: argmax_{||v||=1} ||H v||, by power iteration on H^H H.

    H: [..., W_R, W_T], v0: [..., W_T] start (the LOS transmit steering vector) -> [..., W_T].
    """
    # Broadcast-and-sum rather than einsum: tiny batched matmuls are slow on XLA CPU.
    gram = jnp.sum(jnp.conj(H)[..., :, :, None] * H[..., :, None, :], axis=-3)
    v = scale(v0, 1.0 / jnp.maximum(norm(v0), 1e-30))
    for _ in range(iterations):
        v = jnp.sum(gram * v[..., None, :], axis=-1)
        v = scale(v, 1.0 / jnp.maximum(norm(v), 1e-30))
    return v


def effective_channels(
    key: Array, mu_pos: Array, uav_pos: Array, serving: Array, params: EnvParams
) -> Array:
    """g_{i,j} = H_{i,j} v_i for every MU i and UAV j, eq. (7) through the precoder: [K, M, W_R].

    serving: [K] int, the UAV whose channel fixes MU i's precoder (any valid index for a
    silent MU). Only the serving pair needs its full W_R x W_T fading; for j != serving
    the NLOS part H_tilde_{i,j} v_i is CN(0, I) because v_i is a unit vector independent
    of H_tilde_{i,j}. Drawing W_R instead of W_R*W_T normals there is exact in
    distribution and ~2.5x cheaper (docs/model.md). All of a slot's normals come from one
    draw: [K, W_R W_T + M W_R] (the serving pair's column of the second part is unused,
    which is cheaper than gathering the other M - 1).
    """
    K, M, WR, WT = params.num_mus, params.num_uavs, params.uav_antennas, params.mu_antennas
    eps = params.rician_k
    c_los, c_nlos = jnp.sqrt(eps / (eps + 1)), jnp.sqrt(1 / (eps + 1))
    d2, _, u_mu = channel.mu_uav_geometry(mu_pos, uav_pos, params)
    amp = jnp.sqrt(channel.path_gain(d2, params))  # [K, M]
    a_t = channel.steering_vector(u_mu, max(WR, WT))  # [K, M, max(W)]
    a_r = jnp.conj(a_t[..., :WR])  # u_uav = -u_mu, and a(-u) = conj(a(u))
    a_t = a_t[..., :WT]
    z = channel.complex_normal(key, (K, WR * WT + M * WR))
    idx = jnp.arange(K)
    # Full channel to the serving UAV, eq. (7).
    a_rs, a_ts = a_r[idx, serving], a_t[idx, serving]
    h_s = scale(
        scale(outer(a_rs, a_ts), c_los) + scale(z[:, : WR * WT].reshape(K, WR, WT), c_nlos),
        amp[idx, serving][:, None, None],
    )
    v = dominant_right_singular_vector(h_s, a_ts, params.power_iterations)
    g_serv = jnp.sum(h_s * v[:, None, :], axis=-1)  # [K, WR]
    if M == 1:
        return g_serv[:, None, :]
    # Other pairs through v_i: the LOS part is rank one, a_R (a_T^H v); the NLOS part is
    # a fresh CN(0, I) vector.
    los = a_r * jnp.sum(jnp.conj(a_t) * v[:, None, :], axis=-1)[..., None]
    nlos = z[:, WR * WT :].reshape(K, M, WR)
    g = scale(scale(los, c_los) + scale(nlos, c_nlos), amp[..., None])
    is_serving = (jnp.arange(M)[None, :] == serving[:, None])[..., None]
    return jnp.where(is_serving, g_serv[:, None, :], g)


def sic_sinr(g: Array, serving: Array, active: Array, params: EnvParams, extra_cov: Array) -> Array:
    """Eqs. (12)-(13) with MMSE-SIC: post-combining SINR of every MU's stream.

    g: [K, M, W_R] effective channels; serving: [K] int; active: [K] bool (transmits);
    extra_cov: [M, W_R, W_R] radar interference covariance at each UAV.
    The MMSE combiner w = N^{-1} g gives SINR = P g^H N^{-1} g, with N the covariance of
    noise, radar, the other UAVs' streams and the same-UAV streams decoded later
    (weaker channel; ties broken by index). Returns [K]; 0 for inactive MUs.
    """
    M = params.num_uavs
    P = params.mu_power_w
    power = P * active.astype(g.real.dtype)  # [K]
    g_own = jnp.take_along_axis(g, serving[:, None, None], axis=1)[:, 0]  # [K, W]
    strength = jnp.sum(abs2(g_own), axis=-1)
    # Streams of MUs served elsewhere, as received at each UAV m: [M, W, W].
    foreign = power[:, None] * (serving[:, None] != jnp.arange(M)[None, :])  # [K, M]
    Q = jnp.sum(foreign[:, :, None, None] * outer(g, g), axis=0)
    # Same-UAV streams decoded after k: a suffix sum in decoding order (by UAV, then
    # strongest first), which is O(K W^2) instead of O(K^2 W^2).
    order = jnp.lexsort((jnp.arange(g.shape[0]), -strength, serving))  # ties: by index
    own_cov = power[:, None, None] * outer(g_own, g_own)
    sorted_cov = own_cov[order]
    from_here = jnp.cumsum(sorted_cov[::-1], axis=0)[::-1]  # sum over sorted j >= i
    s_sorted = serving[order]
    group_end = jnp.sum(s_sorted[None, :] <= s_sorted[:, None], axis=1)  # first index past group
    beyond = jnp.concatenate([from_here, jnp.zeros_like(from_here[:1])])[group_end]
    later = jnp.zeros_like(sorted_cov).at[order].set(from_here - sorted_cov - beyond)
    N = Q[serving] + later + extra_cov[serving] + params.noise_w * jnp.eye(g.shape[-1])
    # Interference cannot raise the SINR above the noise-only value; the clamp keeps that
    # invariant where float32 Cholesky loses the noise floor (interference > ~60 dB).
    bound = strength / params.noise_w
    return power * jnp.minimum(inverse_quadratic_form(N, g_own), bound)


def shannon_rate(sinr: Array, params: EnvParams) -> Array:
    """Eq. (14) for a single stream: R = B log2(1 + SINR) in bit/s."""
    return params.bandwidth_hz * jnp.log2(1.0 + sinr)
