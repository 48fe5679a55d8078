"""Partial offloading with partial compression: latencies, eqs. (19)-(24), and DVFS.

A task Phi_k = (D, C, J, beta, T_max). A share rho is offloaded, of which a share eta
is compressed at ratio beta before transmission; (1 - rho) is computed locally.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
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


def safe_div(work: Array, rate: Array) -> Array:
    """work / rate, with 0 work -> 0 s and positive work at zero rate -> MAX_LATENCY_S."""
    safe = jnp.where(rate > 0, rate, 1.0)
    t = jnp.where(rate > 0, work / safe, MAX_LATENCY_S)
    return jnp.where(work > 0, jnp.minimum(t, MAX_LATENCY_S), 0.0)


def transmitted_fraction(rho: Array, eta: Array, ratio: Array) -> Array:
    """tau_k = rho (eta beta + 1 - eta): share of D that is sent (text before eq. (20))."""
    return rho * (eta * ratio + 1.0 - eta)


def mu_cycles(task: Task, rho: Array, eta: Array) -> Array:
    """Cycles the MU executes: compression rho eta D J plus local rho-complement (1-rho) D C."""
    return task.bits * (rho * eta * task.compress_cycles + (1.0 - rho) * task.cycles_per_bit)


def mu_frequency(task: Task, rho: Array, eta: Array, params: EnvParams) -> Array:
    """DVFS (Sec. III-A, corrected): least f meeting t_dc + t_loc <= T_max, capped at f_max.

    f_k = min(f_max, D (rho eta J + (1 - rho) C) / T_max).
    """
    return jnp.minimum(params.mu_cpu_max_hz, mu_cycles(task, rho, eta) / task.deadline)


def local_latency(task: Task, rho: Array, f: Array) -> Array:
    """Eq. (19): t_loc = (1 - rho) D C / f."""
    return safe_div((1.0 - rho) * task.bits * task.cycles_per_bit, f)


def compression_latency(task: Task, rho: Array, eta: Array, f: Array) -> Array:
    """Eq. (20): t_dc = rho eta D J / f."""
    return safe_div(rho * eta * task.bits * task.compress_cycles, f)


def offload_latency(task: Task, rho: Array, eta: Array, rate: Array) -> Array:
    """Eq. (21): t_off = tau D / R."""
    return safe_div(transmitted_fraction(rho, eta, task.ratio) * task.bits, rate)


def decompression_latency(task: Task, rho: Array, eta: Array, j_uav: Array, f_edge: Array) -> Array:
    """Eq. (22): t_dd = rho eta D J_m / f^e."""
    return safe_div(rho * eta * task.bits * j_uav, f_edge)


def edge_latency(task: Task, rho: Array, f_edge: Array) -> Array:
    """Eq. (23): t_com = rho D C / f^e."""
    return safe_div(rho * task.bits * task.cycles_per_bit, f_edge)


def total_latency(t_dc: Array, t_loc: Array, t_off: Array, t_dd: Array, t_com: Array) -> Array:
    """Eqs. (24), (37j): t_dc + max(t_loc, t_off + t_dd + t_com)."""
    return t_dc + jnp.maximum(t_loc, t_off + t_dd + t_com)
