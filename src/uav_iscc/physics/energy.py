"""Energy of MUs and UAVs: eqs. (25)-(30), rotary-wing propulsion (34)-(35), UAV total (36)."""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from uav_iscc.params import EnvParams
from uav_iscc.physics.compute import Task


def compression_energy(task: Task, rho: Array, eta: Array, f: Array, params: EnvParams) -> Array:
    """Eq. (25): e_dc = kappa_1 rho eta D J f^2."""
    return params.kappa_mu * rho * eta * task.bits * task.compress_cycles * f**2


def local_energy(task: Task, rho: Array, f: Array, params: EnvParams) -> Array:
    """Eq. (26): e_loc = kappa_1 (1 - rho) D C f^2."""
    return params.kappa_mu * (1.0 - rho) * task.bits * task.cycles_per_bit * f**2


def transmit_energy(t_off: Array, params: EnvParams) -> Array:
    """Eq. (27): e_off = t_off P_k."""
    return t_off * params.mu_power_w


def edge_compute_energy(task: Task, rho: Array, f_edge: Array, params: EnvParams) -> Array:
    """Eq. (29), one MU's term: kappa_2 (f^e)^2 rho D C."""
    return params.kappa_uav * f_edge**2 * rho * task.bits * task.cycles_per_bit


def decompression_energy(
    task: Task, rho: Array, eta: Array, j_uav: Array, f_edge: Array, params: EnvParams
) -> Array:
    """Eq. (30), one MU's term: kappa_2 (f^e)^2 rho eta D J_m."""
    return params.kappa_uav * f_edge**2 * rho * eta * task.bits * j_uav


def edge_energy(load: Array, f_edge: Array, params: EnvParams) -> Array:
    """Eqs. (29) + (30), one MU's terms, kappa_2 (f^e)^2 rho D C + kappa_2 (f^e)^2 rho eta D
    J_m = kappa_2 (f^e)^2 L (L the edge cycles, `compute.edge_cycles`, which its callers
    hold): the UAV computing energy of MU k's offloaded work (the env's `e_edge_mu`, which
    sums the two terms). The heuristics and the oracle price the edge with it, as one
    product for the reason `compute.offloaded_branch` gives; numpy in, numpy out."""
    return params.kappa_uav * f_edge**2 * load


def flight_power(speed: Array, params: EnvParams) -> Array:
    """Eq. (34), Zeng 2019's rotary-wing model (the paper's 4 v0^2 read as 4 v0^4).

    P(v) = P1 (1 + 3 v^2/U^2) + 1/2 d0 rho0 s A v^3
           + P2 (sqrt(1 + v^4/(4 v0^4)) - v^2/(2 v0^2))^(1/2).
    Hover (v = 0) gives P1 + P2.
    """
    v2 = speed**2
    v0 = params.rotor_induced_speed_mps
    blade = params.blade_power_w * (1.0 + 3.0 * v2 / params.tip_speed_mps**2)
    parasite = (
        0.5
        * params.fuselage_drag_ratio
        * params.air_density_kgpm3
        * params.rotor_solidity
        * params.rotor_area_m2
        * speed**3
    )
    x = v2 / (2.0 * v0**2)
    # sqrt(1 + x^2) - x, written without cancellation at high speed.
    induced = params.induced_power_w * jnp.sqrt(1.0 / (jnp.sqrt(1.0 + x**2) + x))
    return blade + parasite + induced


def flight_energy(speed: Array, params: EnvParams) -> Array:
    """Eq. (35): e_fly = p_fly delta_t."""
    return flight_power(speed, params) * params.slot_s


def radar_energy(power: Array, params: EnvParams) -> Array:
    """P_rad delta_t: radar transmit energy, our addition to e_m (switch: `radar_energy`)."""
    return power * params.slot_s * (1.0 if params.radar_energy else 0.0)
