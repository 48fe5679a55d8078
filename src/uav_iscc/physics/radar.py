"""Radar sensing: echo, clutter, sensing SINR and estimation-information rate, eqs. (9), (15)-(18).

Each UAV m senses one ground target at p_m. The target echo travels the UAV-target leg
twice, so it carries the round-trip path gain (rho/d^2)^2 and the target's reflection
gain |phi_m|^2. Clutter at UAV m is the direct radar signal of every other UAV i,
through the LOS UAV-UAV channel Theta_{m,i} = sqrt(rho/d_mi^2) a(u_{m<-i}) a(u_{i->m})^H.
The beam W_m = sqrt(P_m) a(u_m)/sqrt(W_R) points along the target's steering vector;
its power is the least that meets R_min, capped at P_rad^max (docs/model.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc.params import EnvParams
from uav_iscc.physics import channel
from uav_iscc.physics.linalg import abs2, inverse_quadratic_form, outer, scale


def target_direction(uav_pos: Array, target_pos: Array, params: EnvParams) -> tuple[Array, Array]:
    """Squared UAV-target distance [M] and direction cosine at the UAV array [M]."""
    dxy = target_pos - uav_pos
    d2 = jnp.sum(dxy**2, axis=-1) + params.altitude_m**2
    return d2, dxy[:, 0] / jnp.sqrt(d2)


def echo_signature(uav_pos: Array, target_pos: Array, params: EnvParams) -> Array:
    """Xi_m W_m per unit radar power: phi (rho/d^2) a(u) a(u)^H a(u)/sqrt(W) -> [M, W_R].

    Eq. (9) first term; a^H a = W_R, so this is phi (rho/d^2) sqrt(W_R) a(u).
    """
    W = params.uav_antennas
    d2, u = target_direction(uav_pos, target_pos, params)
    amp = jnp.sqrt(params.target_gain) * channel.path_gain(d2, params) * jnp.sqrt(W)
    return scale(channel.steering_vector(u, W), amp[:, None])


def beam_direction(uav_pos: Array, target_pos: Array, params: EnvParams) -> Array:
    """Unit radar beam a(u_m)/sqrt(W_R) towards each target: [M, W_R]."""
    _, u = target_direction(uav_pos, target_pos, params)
    return scale(
        channel.steering_vector(u, params.uav_antennas), 1.0 / jnp.sqrt(params.uav_antennas)
    )


def clutter_signatures(uav_pos: Array, beams: Array, params: EnvParams) -> Array:
    """Theta_{m,i} w_i per unit power of UAV i: [M (receiver m), M (source i), W_R]; zero for i = m.

    Eq. (9) second term. UAVs share an altitude, so the UAV-UAV path is horizontal.
    """
    M, W = params.num_uavs, params.uav_antennas
    dxy = uav_pos[None, :, :] - uav_pos[:, None, :]  # [m, i]: from m to i
    d2 = jnp.sum(dxy**2, axis=-1)
    d = jnp.sqrt(jnp.maximum(d2, channel.MIN_DISTANCE_M**2))
    u_m = dxy[..., 0] / d  # direction of i seen at m
    a_rx = channel.steering_vector(u_m, W)  # [m, i, W]
    a_tx = jnp.conj(a_rx)  # direction of m seen at i: a(-u) = conj(a(u))
    gain_tx = jnp.sum(jnp.conj(a_tx) * beams[None, :, :], axis=-1)  # a_T^H w_i
    amp = jnp.sqrt(channel.path_gain(d2, params)) * (1.0 - jnp.eye(M))
    return (amp * gain_tx)[..., None] * a_rx  # complex gain times steering


def sensing_sinr(power: Array, echo: Array, clutter: Array, params: EnvParams) -> Array:
    """Eqs. (16)-(17) with the MMSE filter c = R^{-1} Xi W: gamma_m = P_m e^H R_m^{-1} e.

    power: [M] W, echo: [M, W], clutter: [M, M, W] per unit power -> [M].
    R_m = sum_i P_i c_mi c_mi^H + sigma^2 I (communication removed by SIC first).
    """
    return power * _per_watt_sinr(power, echo, clutter, params)


def _per_watt_sinr(power: Array, echo: Array, clutter: Array, params: EnvParams) -> Array:
    """e^H R^{-1} e under the others' clutter, clamped to the clutter-free e^H e / sigma^2
    (float32 Cholesky loses the noise floor when clutter is > ~60 dB above it)."""
    quad = inverse_quadratic_form(_clutter_plus_noise(power, clutter, params), echo)
    return jnp.minimum(quad, jnp.sum(abs2(echo), axis=-1) / params.noise_w)


def _clutter_plus_noise(power: Array, clutter: Array, params: EnvParams) -> Array:
    """Eq. (17): R_m = chi sum_i P_i c_mi c_mi^H + sigma^2 I -> [M, W, W].

    chi = `clutter_suppression` is what is left of the other UAVs' signals after the
    target-aware processing of Sec. II-B ("prior knowledge ... enables the UAV's radar to
    distinguish between target and other UAVs' clutter sources"; docs/model.md, item 8).
    """
    w = power[None, :, None, None] * params.clutter_suppression
    R = jnp.sum(scale(outer(clutter, clutter), w), axis=1)
    return R + params.noise_w * jnp.eye(params.uav_antennas)


def estimation_rate(sinr: Array, params: EnvParams) -> Array:
    """Eq. (18): R_rad = pre log2(1 + 2 B T_pulse gamma) in bit/s, pre = 1/(2 T_pulse)
    (the paper's R_min reading, docs/model.md item 9), or duty/(2 T_pulse) as printed with
    `radar_duty_in_rate`."""
    pre = params.radar_rate_prefactor
    return pre * jnp.log2(1.0 + 2.0 * params.bandwidth_hz * params.radar_pulse_s * sinr)


def radar_power(echo: Array, clutter: Array, params: EnvParams) -> Array:
    """Least radar powers meeting R_min, capped at P_rad^max: [M] W.

    Fixed-point (Yates) iteration P <- min(P_max, gamma_th / g(P)) from P = 0, where
    g(P) is the per-watt SINR under the others' clutter, for at most
    `radar_power_iterations` + 1 updates. It stops as soon as an update changes no power:
    the map is deterministic, so every later update would return the same powers, and the
    result is the same as running all of them. With `radar_full_power` the radar always
    runs at P_rad^max (the accuracy-maximisation scheme).
    """
    p_max = params.radar_power_max_w * jnp.ones(params.num_uavs)
    if params.radar_full_power:
        return p_max
    target = params.radar_snr_threshold

    def update(power: Array) -> Array:
        per_watt = _per_watt_sinr(power, echo, clutter, params)
        return jnp.minimum(p_max, target / jnp.maximum(per_watt, 1e-30))

    def running(carry: tuple[Array, Array, Array]) -> Array:
        i, _, changed = carry
        return (i < params.radar_power_iterations + 1) & changed

    def body(carry: tuple[Array, Array, Array]) -> tuple[Array, Array, Array]:
        i, power, _ = carry
        new = update(power)
        return i + 1, new, jnp.any(new != power)

    start = (jnp.zeros((), jnp.int32), jnp.zeros(params.num_uavs), jnp.ones((), bool))
    return jax.lax.while_loop(running, body, start)[1]


def received_radar_signals(power: Array, echo: Array, clutter: Array) -> Array:
    """Radar signals at each UAV's receiver, for the communication interference: [M, M+1, W].

    Source 0 is the UAV's own target echo, sources 1..M the other UAVs' direct signals.
    """
    own = scale(echo[:, None, :], jnp.sqrt(power)[:, None, None])
    others = scale(clutter, jnp.sqrt(power)[None, :, None])
    return jnp.concatenate([own, others], axis=1)


def covariance(signals: Array) -> Array:
    """sum_s r_s r_s^H over the sources axis: [M, S, W] -> [M, W, W]."""
    return jnp.sum(outer(signals, signals), axis=1)
