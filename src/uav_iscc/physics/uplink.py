"""Expected-channel uplink model: a rate proxy computable from positions alone.

Eq. (14)'s MMSE-SIC rates with every MU's channel replaced by its expected covariance under
the Rician model of eqs. (6)-(9) (no fading draw), so that a policy or an observation can
estimate what each MU would get at each UAV before the slot's channels are drawn. The
heuristics plan with it (`algos.heuristics`), and with `obs_uplink` the MU observations
carry it (`observations.mu_observation`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc.params import EnvParams
from uav_iscc.physics import channel, comm, radar
from uav_iscc.physics.linalg import abs2, inverse_quadratic_form, outer, scale
from uav_iscc.runtime import traced_once


class UplinkModel(NamedTuple):
    """Deterministic expected-channel uplink model of one slot, in noise units.

    MU i served by UAV s sends along its LOS transmit steering vector v = a_T/sqrt(W_T).
    At UAV j its stream has the expected covariance
    P rho/d^2 (c_los^2 |a_T,ij^H v|^2 a_R a_R^H + c_nlos^2 I), with c_los^2 = e/(e+1)
    (the NLOS part H~ v is CN(0, I)); its useful signal at its own UAV is the LOS vector
    sqrt(P rho/d^2) c_los sqrt(W_T) a_R.
    """

    cov: Array  # [K, M (serving s), M (receiver j), W_R, W_R]
    signal: Array  # [K, M, W_R]
    strength: Array  # [K, M] path gain, the SIC order (strongest decoded first)
    base: Array  # [M, W_R, W_R] noise (identity) plus the radar signals at each UAV


@traced_once
def uplink_model(
    mu_pos: Array, uav_pos: Array, target_pos: Array, params: EnvParams
) -> UplinkModel:
    """The slot's `UplinkModel` from the MU, UAV and target positions [K, 2], [M, 2], [M, 2],
    with the radar at the env's power rule (`radar.radar_power`, eqs. (15)-(18))."""
    WR, WT = params.uav_antennas, params.mu_antennas
    eps = params.rician_k
    c_los2, c_nlos2 = eps / (eps + 1.0), 1.0 / (eps + 1.0)
    d2, u_uav, u_mu = channel.mu_uav_geometry(mu_pos, uav_pos, params)
    snr = params.mu_power_w * channel.path_gain(d2, params) / params.noise_w  # [K, M]
    a_r = channel.steering_vector(u_uav, WR)  # [K, M, WR]
    a_t = channel.steering_vector(u_mu, WT)  # [K, M, WT]
    cross = abs2(jnp.sum(jnp.conj(a_t)[:, None, :, :] * a_t[:, :, None, :], axis=-1)) / WT
    los = outer(a_r, a_r)[:, None]  # [K, 1, M, WR, WR]
    cov = scale(los, (c_los2 * cross * snr[:, None, :])[..., None, None])
    cov = cov + (c_nlos2 * snr)[:, None, :, None, None] * jnp.eye(WR)
    signal = scale(a_r, jnp.sqrt(snr * c_los2 * WT)[..., None])

    echo = radar.echo_signature(uav_pos, target_pos, params)
    beams = radar.beam_direction(uav_pos, target_pos, params)
    clutter = radar.clutter_signatures(uav_pos, beams, params)
    p_rad = radar.radar_power(echo, clutter, params)
    radar_cov = radar.covariance(radar.received_radar_signals(p_rad, echo, clutter))
    base = radar_cov / params.noise_w + jnp.eye(WR)
    return UplinkModel(cov, signal, snr, base)


def streams(model: UplinkModel, assoc: Array) -> Array:
    """Each MU's expected covariance at every receiver when it sends to its own UAV
    (assoc [K]: 0 local, m + 1 UAV m; a local MU's is that of UAV 0, for the caller to
    weigh out): [K, M (receiver), W_R, W_R]."""
    K, M = model.strength.shape
    return model.cov[jnp.arange(K), jnp.clip(assoc - 1, 0, M - 1)]


def estimated_rates(
    k: Array,
    model: UplinkModel,
    assoc: Array,
    transmits: Array,
    params: EnvParams,
    margin_db: float = 0.0,
) -> Array:
    """Expected-SINR rate proxy of MU k at every UAV given the others' choices: [M] bit/s.

    SINR_{k,m} = s^H N^{-1} s (MMSE) with N the noise, the radar signals at UAV m, and the
    expected covariances of every other transmitting MU, except the MUs of UAV m that are
    decoded before k (stronger path gain). R = B log2(1 + SINR / margin), eq. (14) with
    the expected covariances in place of the drawn channels, margin `margin_db`.
    """
    K, M = params.num_mus, params.num_uavs
    serving = jnp.clip(assoc - 1, 0, M - 1)
    c = streams(model, assoc)
    stronger = model.strength > model.strength[k][None, :]  # [K, M]
    decoded_first = (serving[:, None] == jnp.arange(M)[None, :]) & stronger
    w = (transmits & (jnp.arange(K) != k))[:, None] & ~decoded_first  # [K, M]
    N = model.base + jnp.sum(scale(c, w.astype(jnp.float32)[..., None, None]), axis=0)
    sinr = inverse_quadratic_form(N, model.signal[k])
    return comm.shannon_rate(sinr * 10.0 ** (-margin_db / 10.0), params)


def rate_table(
    model: UplinkModel, assoc: Array, transmits: Array, params: EnvParams, margin_db: float = 0.0
) -> Array:
    """`estimated_rates` of every MU k at every UAV [K, M] given the choices assoc [K]
    (0 local, m + 1 UAV m) and who transmits [K]."""
    return jax.vmap(lambda k: estimated_rates(k, model, assoc, transmits, params, margin_db))(
        jnp.arange(params.num_mus)
    )


def _sent(stream: Array, transmits: Array) -> Array:
    """`streams` [K, M, W, W] of the MUs that transmit (transmits [K]), zeros elsewhere."""
    return scale(stream, transmits.astype(jnp.float32)[:, None, None, None])


def interference_covariance(model: UplinkModel, stream: Array, transmits: Array) -> Array:
    """What UAV m's receiver measures [M, W_R, W_R]: noise, the radar signals at m and the
    expected covariance of every transmitting MU (`streams`), in noise units. A UAV can
    estimate it from its received samples (a sample covariance), so it is the content of
    the interference broadcast (`observations.mu_observation`, obs_uplink_source = "broadcast")."""
    return model.base + jnp.sum(_sent(stream, transmits), axis=0)


def broadcast_rates(
    model: UplinkModel, interference: Array, stream: Array, transmits: Array, params: EnvParams
) -> Array:
    """MU k's expected-SINR rate at every UAV [K, M] bit/s from the UAVs' broadcast
    `interference_covariance` and its own position: SINR_km = s_km^H N_km^{-1} s_km with
    N_km the broadcast covariance of m less MU k's own stream (`streams`; an MU knows its
    own transmission), and no SIC gain (an MU does not know which streams m decodes before
    its own): a lower bound of `estimated_rates`' SINR at the same interferers."""
    N = interference[None] - _sent(stream, transmits)
    return comm.shannon_rate(inverse_quadratic_form(N, model.signal), params)
