"""Gauss-Markov mobility of the MUs, eqs. (3)-(6), reflected at the area's edges."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc.params import EnvParams


def gauss_markov(
    key: Array, speed: Array, direction: Array, mean_direction: Array, params: EnvParams
) -> tuple[Array, Array]:
    """Eqs. (3)-(4): next speed and direction of each MU ([K] each).

    theta' = mu2 theta + (1 - mu2) theta_bar + sqrt(1 - mu2^2) Psi   (paper: 1 - mu1, a typo)
    v'     = mu1 v + (1 - mu1) v_bar + sqrt(1 - mu1^2) Phi
    Phi ~ N(0, sigma_v^2), Psi ~ N(0, sigma_theta^2). Speeds are floored at 0.
    """
    m1, m2 = params.gm_mu_speed, params.gm_mu_dir
    phi, psi = jax.random.normal(key, (2, *speed.shape))
    v = m1 * speed + (1 - m1) * params.gm_mean_speed_mps
    v = v + jnp.sqrt(1 - m1**2) * params.gm_speed_std_mps * phi
    th = m2 * direction + (1 - m2) * mean_direction
    th = th + jnp.sqrt(1 - m2**2) * params.gm_dir_std_rad * psi
    return jnp.maximum(v, 0.0), th


def reflect(pos: Array, direction: Array, mean_direction: Array, side: float) -> tuple[Array, ...]:
    """Mirror positions that left [0, side]^2 back inside, and the headings with them.

    pos: [K, 2]; direction, mean_direction: [K]. Crossing an x-edge maps theta -> pi - theta,
    a y-edge theta -> -theta; the mean heading is mirrored too so the MU does not turn back.
    """
    x, y = pos[:, 0], pos[:, 1]
    out_x = (x < 0) | (x > side)
    out_y = (y < 0) | (y > side)
    x = jnp.clip(jnp.where(x < 0, -x, jnp.where(x > side, 2 * side - x, x)), 0.0, side)
    y = jnp.clip(jnp.where(y < 0, -y, jnp.where(y > side, 2 * side - y, y)), 0.0, side)

    def mirror(th: Array) -> Array:
        th = jnp.where(out_x, jnp.pi - th, th)
        return jnp.where(out_y, -th, th)

    return jnp.stack([x, y], axis=-1), mirror(direction), mirror(mean_direction)


def move(
    key: Array,
    pos: Array,
    speed: Array,
    direction: Array,
    mean_direction: Array,
    params: EnvParams,
) -> tuple[Array, Array, Array, Array]:
    """One slot: eqs. (5)-(6) move with the current (v, theta), then eqs. (3)-(4) update them.

    Returns (pos, speed, direction, mean_direction).
    """
    step = speed[:, None] * jnp.stack([jnp.cos(direction), jnp.sin(direction)], -1)
    pos, direction, mean_direction = reflect(
        pos + step * params.slot_s, direction, mean_direction, params.area_side_m
    )
    speed, direction = gauss_markov(key, speed, direction, mean_direction, params)
    return pos, speed, direction, mean_direction
