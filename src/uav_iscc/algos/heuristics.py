"""Hand-written reference policies with full state access (centralised rules).

A policy is a pair of pure functions for the two phases of a slot:
`mu(key, state, params) -> MUAction` and `uav(key, state, mu_action, params) -> UAVAction`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc import env
from uav_iscc.params import EnvParams
from uav_iscc.physics import kinematics


class Policy(NamedTuple):
    mu: Callable[[Array, env.EnvState, EnvParams], env.MUAction]
    uav: Callable[[Array, env.EnvState, env.MUAction, EnvParams], env.UAVAction]


def nearest_uav(state: env.EnvState) -> Array:
    """Index of the horizontally nearest UAV of each MU: [K]."""
    d = jnp.linalg.norm(state.mu_pos[:, None, :] - state.uav_pos[None, :, :], axis=-1)
    return jnp.argmin(d, axis=1)


def _seek(state: env.EnvState, goal: Array, params: EnvParams, gain: float = 0.2) -> Array:
    """PD acceleration towards goal [M, 2], braking so the UAV stops there."""
    return kinematics.clip_norm(
        gain * (goal - state.uav_pos) - 2.0 * jnp.sqrt(gain) * state.uav_vel, params.a_max_mps2
    )


def served_centroid(state: env.EnvState, mu: env.MUAction, params: EnvParams) -> Array:
    """Centroid of each UAV's associated MUs, or the UAV's own position if it has none."""
    serving, offloads = env.association(mu, params)
    alpha = env.membership(serving, offloads, params)
    n = jnp.sum(alpha, axis=1, keepdims=True)
    c = (alpha @ state.mu_pos) / jnp.maximum(n, 1.0)
    return jnp.where(n > 0, c, state.uav_pos)


def demand_shares(state: env.EnvState, mu: env.MUAction, params: EnvParams) -> Array:
    """CPU requests proportional to each served MU's edge cycles rho D (C + eta J_m): [M, K]."""
    serving, offloads = env.association(mu, params)
    alpha = env.membership(serving, offloads, params)
    t = state.task
    cycles = mu.rho * t.bits * (t.cycles_per_bit + mu.eta * state.uav_decompress_cycles[serving])
    w = alpha * cycles[None, :]
    return w / jnp.maximum(jnp.sum(w, axis=1, keepdims=True), 1e-9)


def _nearest_mu(key: Array, state: env.EnvState, params: EnvParams) -> env.MUAction:
    """Offload to the nearest UAV just enough that the local share meets the deadline."""
    t = state.task
    local_cap = params.mu_cpu_max_hz * t.deadline * 0.5 / (t.bits * t.cycles_per_bit)
    rho = jnp.clip(1.0 - local_cap, 0.0, 1.0)
    zero = jnp.zeros(params.num_mus)
    return env.MUAction(nearest_uav(state) + 1, rho, zero)


def _centroid_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvParams
) -> env.UAVAction:
    goal = served_centroid(state, mu, params)
    return env.UAVAction(_seek(state, goal, params), demand_shares(state, mu, params))


def _random_mu(key: Array, state: env.EnvState, params: EnvParams) -> env.MUAction:
    return env.random_actions(key, params).mu


def _random_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvParams
) -> env.UAVAction:
    return env.random_actions(jax.random.fold_in(key, 1), params).uav


POLICIES: dict[str, Policy] = {
    # Nearest UAV, partial offload sized to the local deadline, UAVs to their MUs' centroid.
    "greedy": Policy(_nearest_mu, _centroid_uav),
    "random": Policy(_random_mu, _random_uav),
}


def get(name: str) -> Policy:
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; allowed: {', '.join(POLICIES)}")
    return POLICIES[name]
