"""UAV kinematics under v_max and a_max (eqs. (31), (33)); safe distance (32); boundary."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from uav_iscc.params import EnvParams


def clip_norm(x: Array, max_norm: Array | float) -> Array:
    """Scale each row vector of x ([..., 2]) so its norm is at most max_norm (direction kept)."""
    n = jnp.linalg.norm(x, axis=-1, keepdims=True)
    return x * jnp.minimum(1.0, max_norm / jnp.maximum(n, 1e-12))


class Flight(NamedTuple):
    """Outcome of one slot of flight, per UAV."""

    pos: Array  # [M, 2] next position, inside the area
    vel: Array  # [M, 2] next velocity
    mean_speed: Array  # [M] distance flown / dt (|average velocity|), for eq. (34)
    overshoot: Array  # [M] distance by which the commanded position left the area


def fly(pos: Array, vel: Array, accel: Array, params: EnvParams) -> Flight:
    """Eq. (31) with v' = v + a dt, ||a|| <= a_max and ||v'|| <= v_max enforced by scaling.

    The position integrates the average velocity (v + v')/2, which equals
    q + v dt + a dt^2/2 whenever the speed limit is not active. A UAV that would leave
    [0, X]^2 is stopped at the edge (that velocity component zeroed); the overshoot feeds
    the boundary penalty, eq. (47).
    """
    dt = params.slot_s
    a = clip_norm(accel, params.a_max_mps2)
    v_next = clip_norm(vel + a * dt, params.v_max_mps)
    v_avg = 0.5 * (vel + v_next)
    wanted = pos + v_avg * dt
    inside = jnp.clip(wanted, 0.0, params.area_side_m)
    overshoot = jnp.linalg.norm(wanted - inside, axis=-1)
    v_next = jnp.where(wanted != inside, 0.0, v_next)
    flown = jnp.linalg.norm(inside - pos, axis=-1) / dt  # stopped at an edge: only what is flown
    return Flight(inside, v_next, flown, overshoot)


def pairwise_distance(pos: Array) -> Array:
    """Horizontal UAV-UAV distances [M, M] (same altitude); the diagonal is +inf."""
    d = jnp.linalg.norm(pos[:, None, :] - pos[None, :, :] + 0.0, axis=-1)
    return jnp.where(jnp.eye(pos.shape[0], dtype=bool), jnp.inf, d)
