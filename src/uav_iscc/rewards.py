"""The agents' rewards: the paper's (eqs. (40)-(48), `reward = "paper"`) and this
project's (`reward = "tuned"`, docs/learning.md), from a slot's state, its
`slot.slot_metrics` info and the UAVs' flight.

Its own module because the rewards are a design choice on top of the physics: the slot's
numbers do not depend on them, and the Lagrangian trainer (`algos.lagrangian`) reuses
their cost terms (`late_credit`, `radar_shortfall`) as its constraint costs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from uav_iscc.design import EnvSpec
from uav_iscc.mdp import EnvState
from uav_iscc.physics import kinematics


class Rewards(NamedTuple):
    mu: Array  # [K]
    uav: Array  # [M]


def penalty(x: Array, zeta: Array | float, eta: Array | float) -> Array:
    """P(x, zeta, eta) = 2 - exp(-max((x - zeta)/eta, 0)): 1 inside the limit, -> 2 outside."""
    return 2.0 - jnp.exp(-jnp.maximum((x - zeta) / eta, 0.0))


def rewards(
    state: EnvState, info: dict[str, Array], flight: kinematics.Flight, params: EnvSpec
) -> Rewards:
    """MU reward eq. (40) and UAV reward eq. (44) with penalties (41), (45)-(48)."""
    alpha = info["alpha"]  # [M, K]
    n_served = jnp.sum(alpha, axis=1)  # |K_m|
    has = n_served > 0
    inv_n = jnp.where(has, 1.0 / jnp.maximum(n_served, 1.0), 0.0)

    # (41): latency penalty per MU; an unassociated MU's local latency counts (item 13).
    p_lat = penalty(info["latency"], state.task.deadline, state.task.deadline)
    uav_energy_of_mu = jnp.sum(alpha * info["e_uav"][:, None], axis=0)  # sum_m alpha e_m
    r_mu = -(params.omega * uav_energy_of_mu + info["e_mu"]) * p_lat

    # (44): average energy, distance to the served MUs' centroid, and the penalties.
    e_bar = inv_n * (alpha @ info["e_mu"]) + params.varpi * info["e_uav"]
    centroid_served = inv_n[:, None] * (alpha @ state.mu_pos)
    centroid = jnp.where(has[:, None], centroid_served, jnp.mean(state.mu_pos, axis=0))
    pos_next = flight.pos
    d_c = jnp.linalg.norm(pos_next - centroid, axis=-1)
    p_dist = penalty(d_c, params.d_th_m, params.area_side_m)
    p_t = jnp.where(has, inv_n * (alpha @ p_lat), 1.0)  # (45)
    d_uav = kinematics.pairwise_distance(pos_next)
    p_c = 1.0 + jnp.sum(penalty(params.d_min_m - d_uav, 0.0, params.d_min_m) - 1.0, axis=1)  # (46)
    p_o = 1.0 + info["overshoot"] / params.v_max_mps  # (47)
    p_r = 1.0 + radar_shortfall(info["r_rad"], params)  # (48)
    r_uav = -(params.k1 * e_bar + params.k2 * p_dist) * p_t * p_o * p_c * p_r
    if params.design.reward == "tuned":
        return tuned_rewards(info, p_c, params)
    return Rewards(r_mu, r_uav)


def tuned_rewards(info: dict[str, Array], p_c: Array, params: EnvSpec) -> Rewards:
    """This project's rewards (`reward = "tuned"`, docs/learning.md): the objective (37a)
    split by who controls what, with additive penalties in joules that bind.

    MU k: r_k = -(e_k + omega e^edge_k) - c_T [late_k], its own energy and the edge energy
    it causes (29)-(30); with `late_peer_weight` w the last term is c_T ([late_k] + w n_k),
    n_k the other late MUs of k's UAV that k pays for (`late_credit`).
    UAV m: r_m = -(omega e_m + (1/M) sum_k (e_k + c_T [late_k]))
    - c_R (R_min - R_rad)^+ / R_min - c_O overshoot / v_max - c_C (P_C - 1): its own
    weighted energy, an equal share of every MU's energy and lateness (its position sets
    rates, its CPU shares deadlines; charging only its own MUs would pay a UAV to fly away
    from them), and the sensing, boundary and collision penalties.
    """
    late = info["latency_violation"].astype(jnp.float32)
    mu_cost = jnp.mean(info["e_mu"] + params.design.penalty_latency_j * late) * (
        params.num_mus / params.num_uavs
    )
    late_mu = late_credit(late, info, params)
    r_mu = (
        -(info["e_mu"] + params.omega * info["e_edge_mu"])
        - params.design.penalty_latency_j * late_mu
    )
    shortfall = radar_shortfall(info["r_rad"], params)
    r_uav = -(params.omega * info["e_uav"] + mu_cost)
    r_uav = r_uav - params.design.penalty_radar_j * shortfall
    r_uav = r_uav - params.design.penalty_boundary_j * info["overshoot"] / params.v_max_mps
    r_uav = r_uav - params.design.penalty_collision_j * (p_c - 1.0)
    return Rewards(r_mu, r_uav)


def late_credit(late: Array, info: dict[str, Array], params: EnvSpec) -> Array:
    """MU k's share of the slot's lateness [K] (`tuned_rewards`' late term, and the MU's
    latency cost of `algos.lagrangian`): its own lateness late_k (0/1) plus
    `late_peer_weight` x the other late MUs of its UAV that it pays for (at a full UAV, one
    MU's load makes another late). `late_credit = "count"`: every one of them, from the
    slot's membership info["alpha"] [M, K]; `"caused"`: those its own edge load makes late
    (info["late_caused"], `slot.late_caused`), none for an MU that computes locally."""
    if params.design.late_credit == "caused":
        peers = info["late_caused"]
    else:
        alpha = info["alpha"]
        peers = alpha.T @ (alpha @ late) - jnp.sum(alpha, axis=0) * late  # [K]
    return late + params.design.late_peer_weight * peers


def radar_shortfall(r_rad: Array, params: EnvSpec) -> Array:
    """(R_min - R_rad)^+ / R_min per UAV [M]: 0 when the sensing constraint holds, 1 at
    R_rad = 0 (the paper's (48) less its 1, `tuned_rewards`' radar term, and the UAV's
    radar cost of `algos.lagrangian`)."""
    return jnp.maximum(params.r_rad_min_bps - r_rad, 0.0) / params.r_rad_min_bps
