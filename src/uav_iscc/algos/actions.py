"""From an actor's sample to the env's actions: the decoding MAPPO and MADDPG share.

Actors emit the MU's (assoc, (rho, eta)) and the UAV's (motion, CPU numbers) in [0, 1]
units; these functions turn them into `env.MUAction` / `env.UAVAction` by the config's
`dist`, `compress` and `uav_motion` (docs/learning.md), and back (`motion_units`).
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
from jax import Array

from uav_iscc import env, observations
from uav_iscc.agents.distributions import from_box, to_box
from uav_iscc.design import EnvSpec
from uav_iscc.physics import kinematics


def unit(x: Array, cfg: Any) -> Array:
    """A continuous sample in [0, 1] action units (Gaussian samples are clipped)."""
    return x if cfg.dist == "beta" else jnp.clip(x, 0.0, 1.0)


def mu_action(cfg: Any, raw: Any) -> env.MUAction:
    """The env action of an MU sample raw = (assoc [..], x [.., 2] in [0, 1] units)."""
    assoc, x = raw
    x = acting_x(cfg, unit(x, cfg))
    return env.MUAction(assoc.astype(jnp.int32), x[..., 0], x[..., 1])


def acting_x(cfg: Any, x: Array) -> Array:
    """The MU actor's (rho, eta) [..., 2] as they act: eta = 0 when `cfg.compress` is
    False (MAPPO and MADDPG configs both have the field)."""
    return x if cfg.compress else x.at[..., 1].set(0.0)


def uav_action(
    cfg: Any, raw: Array, obs: observations.UAVObservation, params: EnvSpec
) -> env.UAVAction:
    """The env action of a UAV sample in [0, 1] units: the acceleration (or, with
    `uav_motion = "velocity"`, a velocity command v* in [-v_max, v_max]^2 turned into
    a = (v* - v)/dt, which `kinematics.fly` then scales to a_max) and the CPU requests."""
    x = unit(raw, cfg)
    if cfg.uav_motion == "velocity":
        v_cmd = to_box(x[..., :2], -params.v_max_mps, params.v_max_mps)
        v = obs.own.velocity * params.v_max_mps
        accel = kinematics.clip_norm((v_cmd - v) / params.slot_s, params.a_max_mps2)
    else:
        accel = to_box(x[..., :2], -params.a_max_mps2, params.a_max_mps2)
    return env.UAVAction(accel, x[..., 2:])


def motion_units(cfg: Any, accel: Array, vel: Array, params: EnvSpec) -> Array:
    """The UAV actor's motion sample [.., 2] in [0, 1] units that `uav_action` turns into
    the acceleration `accel` (velocity `vel` before the slot): with `uav_motion =
    "velocity"` the command v* = v + a dt (boxed to [-v_max, v_max]^2), else a itself
    (boxed to [-a_max, a_max]^2). The inverse of `uav_action`'s motion part wherever the box
    does not bind."""
    if cfg.uav_motion == "velocity":
        lim, x = params.v_max_mps, vel + accel * params.slot_s
    else:
        lim, x = params.a_max_mps2, accel
    return from_box(jnp.clip(x, -lim, lim), -lim, lim)
