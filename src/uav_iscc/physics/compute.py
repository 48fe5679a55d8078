"""Partial offloading with partial compression: latencies, eqs. (19)-(24), and DVFS.

A task Phi_k = (D, C, J, beta, T_max). A share rho is offloaded, of which a share eta
is compressed at ratio beta before transmission; (1 - rho) is computed locally.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from uav_iscc.params import EnvParams

MAX_LATENCY_S = 1e6  # latencies with zero resources saturate here instead of inf


class Task(NamedTuple):
    """Task tuple Phi_k of each MU: bits D, cycles/bit C, compression cycles/bit J,
    compression ratio beta and deadline T_max (all [K])."""

    bits: Array
    cycles_per_bit: Array
    compress_cycles: Array
    ratio: Array
    deadline: Array


def _namespace(*xs: Any) -> Any:
    """numpy for host-side float64 callers (the oracle), jax.numpy otherwise (traced)."""
    return np if all(isinstance(x, np.ndarray | np.generic | float | int) for x in xs) else jnp


def safe_div(work: Array, rate: Array) -> Array:
    """work / rate, with 0 work -> 0 s and positive work at zero rate -> MAX_LATENCY_S."""
    xp = _namespace(work, rate)
    safe = xp.where(rate > 0, rate, 1.0)
    t = xp.where(rate > 0, work / safe, MAX_LATENCY_S)
    return xp.where(work > 0, xp.minimum(t, MAX_LATENCY_S), 0.0)


def transmitted_fraction(rho: Array, eta: Array, ratio: Array) -> Array:
    """tau_k = rho (eta beta + 1 - eta): share of D that is sent (text before eq. (20))."""
    return rho * (eta * ratio + 1.0 - eta)


def mu_frequency(task: Task, rho: Array, eta: Array, t_edge: Array, params: EnvParams) -> Array:
    """DVFS (Sec. III-A; model notes item 12, corrected): the least f_k meeting eq. (24) on
    both branches, t_dc + max(t_loc, t_e) <= T_max, capped at f_max.

    With c_dc = rho eta D J and c_loc = (1 - rho) D C, and t_e = t_off + t_dd + t_com the
    offloaded branch (known when f is set: the rate and the edge CPU come first):
    f = min(f_max, max((c_dc + c_loc)/T_max, c_dc/(T_max - t_e))) if t_e < T_max, and
    f = f_max if t_e >= T_max (the task is late whatever f is). The env, the oracle and
    the heuristics all call this; numpy inputs give a numpy (float64) result.
    """
    xp = _namespace(task.bits, rho, eta, t_edge)
    c_dc = compression_cycles(task, rho, eta)
    c_loc = local_cycles(task, rho)
    slack = task.deadline - t_edge
    late = slack <= 0
    f = xp.maximum((c_dc + c_loc) / task.deadline, c_dc / xp.where(late, 1.0, slack))
    return xp.minimum(params.mu_cpu_max_hz, xp.where(late, params.mu_cpu_max_hz, f))


def least_energy_edge_time(
    task: Task, rho: Array, eta: Array, load: Array, budget: Array, params: EnvParams
) -> Array:
    """Edge-work time y, out of `budget` (T_max less the offloading time), that minimises
    the MU's CPU energy plus the weighted edge energy at no CPU price.

    Under the DVFS of `mu_frequency` the MU runs at f = max(W/T, c_dc/(budget - y)), with
    W = c_dc + c_loc its cycles: constant while y <= y_bal = budget - c_dc T / W, then
    rising. Beyond y_bal the cost k1 W c_dc^2/(budget - y)^2 (eq. (25)-(26)) plus
    omega k2 load^3 / y^2 (eqs. (29)-(30) at f_e = load / y) is convex in y, least at
    y* = budget / (1 + (k1 W c_dc^2 / (omega k2 load^3))^(1/3)). Returns max(y*, y_bal)
    kept within [load / f_m^max, budget - c_dc / f_k^max] (the heuristics' and the
    oracle's edge DVFS plan).
    """
    xp = _namespace(task.bits, rho, eta, load, budget)
    c_dc = compression_cycles(task, rho, eta)
    work = c_dc + local_cycles(task, rho)
    a = params.kappa_mu * work * c_dc**2
    w = params.omega * params.kappa_uav * load**3
    y_star = budget / (1.0 + xp.cbrt(a / xp.maximum(w, 1e-30)))
    y_bal = budget - xp.where(work > 0, c_dc * task.deadline / xp.maximum(work, 1e-30), 0.0)
    y_lo = load / params.uav_cpu_max_hz
    y_hi = budget - c_dc / params.mu_cpu_max_hz
    return xp.minimum(xp.maximum(xp.maximum(y_star, y_bal), y_lo), y_hi)


def local_cycles(task: Task, rho: Array) -> Array:
    """c_loc = (1 - rho) D C: the MU's local computing cycles, the work of eqs. (19) and
    (26). Plain arithmetic: numpy in, numpy out (the oracle's SLSQP constraints)."""
    return (1.0 - rho) * task.bits * task.cycles_per_bit


def compression_cycles(task: Task, rho: Array, eta: Array) -> Array:
    """c_dc = rho eta D J: the MU's compression cycles, the work of eqs. (20) and (25).
    Plain arithmetic: numpy in, numpy out (the oracle's SLSQP constraints)."""
    return rho * eta * task.bits * task.compress_cycles


def edge_cycles(task: Task, rho: Array, eta: Array, j_uav: Array) -> Array:
    """rho D (C + eta J_m): the cycles UAV m runs for MU k, the work of eqs. (22) and (23)
    (decompression and computing), which the edge CPU share f^e serves. The env's CPU
    shares, the heuristics' plans, the oracle and the association round's committed load
    all take the edge load from here."""
    return rho * task.bits * (task.cycles_per_bit + eta * j_uav)


def edge_frequency(load: Array, y: Array) -> Array:
    """Edge DVFS: the frequency f^e = L / y that runs MU k's edge cycles L (`edge_cycles`)
    in the time y, eqs. (22) + (23) solved for f^e (t_dd + t_com = y); 0 without load or
    without time. The env's least-energy CPU shares, the heuristics' plans and the oracle's
    grid set edge frequencies with it; numpy in, numpy out."""
    xp = _namespace(load, y)
    return xp.where((load > 0) & (y > 0), load / xp.where(y > 0, y, 1.0), 0.0)


def edge_branch_latency(t_off: Array, t_dd: Array, t_com: Array) -> Array:
    """Eq. (24)'s offloaded branch t_e = t_off + t_dd + t_com."""
    return t_off + t_dd + t_com


def local_latency(task: Task, rho: Array, f: Array) -> Array:
    """Eq. (19): t_loc = (1 - rho) D C / f."""
    return safe_div(local_cycles(task, rho), f)


def compression_latency(task: Task, rho: Array, eta: Array, f: Array) -> Array:
    """Eq. (20): t_dc = rho eta D J / f."""
    return safe_div(compression_cycles(task, rho, eta), f)


def offload_latency(task: Task, rho: Array, eta: Array, rate: Array) -> Array:
    """Eq. (21): t_off = tau D / R."""
    return safe_div(transmitted_fraction(rho, eta, task.ratio) * task.bits, rate)


def decompression_latency(task: Task, rho: Array, eta: Array, j_uav: Array, f_edge: Array) -> Array:
    """Eq. (22): t_dd = rho eta D J_m / f^e."""
    return safe_div(rho * eta * task.bits * j_uav, f_edge)


def edge_latency(task: Task, rho: Array, f_edge: Array) -> Array:
    """Eq. (23): t_com = rho D C / f^e."""
    return safe_div(rho * task.bits * task.cycles_per_bit, f_edge)


def offloaded_branch(t_off: Array, load: Array, f_edge: Array) -> Array:
    """Eq. (24)'s offloaded branch t_e = t_off + t_dd + t_com with the edge work run at
    f_edge, eqs. (22) + (23) as one division: t_dd + t_com = L / f^e, L the MU's edge
    cycles (`edge_cycles`, which its callers hold). The heuristics and the oracle plan with
    it; numpy inputs give a numpy result. One division rather than the env's two terms: a
    sum of two quotients is contracted differently in different XLA programs, and the
    kickstart's teacher and the evaluated heuristic must make the same choice in every
    slot."""
    return t_off + safe_div(load, f_edge)


def task_latency(t_dc: Array, t_loc: Array, t_edge: Array) -> Array:
    """Eq. (24) from its branches: t_dc + max(t_loc, t_e), t_e the offloaded branch."""
    xp = _namespace(t_dc, t_loc, t_edge)
    return t_dc + xp.maximum(t_loc, t_edge)


def total_latency(t_dc: Array, t_loc: Array, t_off: Array, t_dd: Array, t_com: Array) -> Array:
    """Eqs. (24), (37j): t_dc + max(t_loc, t_off + t_dd + t_com)."""
    return task_latency(t_dc, t_loc, edge_branch_latency(t_off, t_dd, t_com))
