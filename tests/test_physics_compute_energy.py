"""Latencies, eqs. (19)-(24), DVFS (model notes item 12), energies, eqs. (25)-(30), and the
rotary-wing propulsion power / energy, eqs. (34)-(35) (model notes item 15)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import design, env, mdp, slot
from uav_iscc.params import EnvParams
from uav_iscc.physics import compute, energy
from uav_iscc.physics.compute import MAX_LATENCY_S, Task

BASE = EnvParams()


def _task(**cols: list[float]) -> Task:
    return Task(*(jnp.asarray(cols[f], jnp.float32) for f in Task._fields))


# Three MUs, worked by hand below.
#   MU0: D = 1e6, C = 1000, J = 200, beta = 0.4, T = 0.8, rho = 0.5, eta = 0.5,
#        R = 1e7 bit/s, J_m = 100, f_e = 2e9 Hz
#   MU1: D = 1e6, C = 800, rho = 0 (all local), T = 1.0, R = 0, f_e = 0
#   MU2: D = 1.5e6, C = 1500, rho = 0, T = 0.7 -> DVFS capped at f_max = 1e9
TASK = _task(
    bits=[1e6, 1e6, 1.5e6],
    cycles_per_bit=[1000.0, 800.0, 1500.0],
    compress_cycles=[200.0, 150.0, 100.0],
    ratio=[0.4, 0.3, 0.2],
    deadline=[0.8, 1.0, 0.7],
)
RHO = jnp.array([0.5, 0.0, 0.0])
ETA = jnp.array([0.5, 0.7, 0.0])
RATE = jnp.array([1e7, 0.0, 0.0])
J_UAV = jnp.array([100.0, 100.0, 100.0])
F_EDGE = jnp.array([2e9, 0.0, 0.0])


@jax.jit
def _all_jit() -> dict[str, jax.Array]:
    """Every quantity of the three hand-worked MUs, in one compiled program."""
    t_off = compute.offload_latency(TASK, RHO, ETA, RATE)
    t_dd = compute.decompression_latency(TASK, RHO, ETA, J_UAV, F_EDGE)
    t_com = compute.edge_latency(TASK, RHO, F_EDGE)
    f = compute.mu_frequency(TASK, RHO, ETA, t_off + t_dd + t_com, BASE)
    t_loc = compute.local_latency(TASK, RHO, f)
    t_dc = compute.compression_latency(TASK, RHO, ETA, f)
    out = {
        "f": f,
        "t_loc": t_loc,
        "t_dc": t_dc,
        "t_off": t_off,
        "t_dd": t_dd,
        "t_com": t_com,
        "total": compute.total_latency(t_dc, t_loc, t_off, t_dd, t_com),
        "edge_cycles": compute.edge_cycles(TASK, RHO, ETA, J_UAV),
        "t_e": compute.offloaded_branch(t_off, compute.edge_cycles(TASK, RHO, ETA, J_UAV), F_EDGE),
        "c_loc": compute.local_cycles(TASK, RHO),
        "c_dc": compute.compression_cycles(TASK, RHO, ETA),
        "tau": compute.transmitted_fraction(RHO, ETA, TASK.ratio),
        "e_dc": energy.compression_energy(TASK, RHO, ETA, f, BASE),
        "e_loc": energy.local_energy(TASK, RHO, f, BASE),
        "e_off": energy.transmit_energy(t_off, BASE),
        "e_con": energy.edge_compute_energy(TASK, RHO, F_EDGE, BASE),
        "e_dd": energy.decompression_energy(TASK, RHO, ETA, J_UAV, F_EDGE, BASE),
        "e_edge": energy.edge_energy(compute.edge_cycles(TASK, RHO, ETA, J_UAV), F_EDGE, BASE),
    }
    return out


def _all() -> dict[str, np.ndarray]:
    return {k: np.asarray(v, dtype=np.float64) for k, v in _all_jit().items()}


@pytest.fixture(scope="module")
def r() -> dict[str, np.ndarray]:
    return _all()


# --------------------------------------------------------------------------- DVFS


def test_dvfs_frequency(r: dict[str, np.ndarray]) -> None:
    """Model notes item 12: f = min(f_max, max((c_dc + c_loc)/T, c_dc/(T - t_e))).
    MU0: c_dc = 0.25 * 1e6 * 200 = 5e7, c_loc = 5e8, t_e = 0.035 + 0.0125 + 0.25 = 0.2975 s:
         max(5.5e8/0.8, 5e7/0.5025) = max(6.875e8, 9.950e7) = 6.875e8 Hz.
    MU1: rho = 0, t_e = 0: 1e6 * 800 / 1.0 = 8e8 Hz (eta is irrelevant when rho = 0).
    MU2: 1.5e6 * 1500 / 0.7 = 3.214e9 > 1e9 -> f_max = 1e9 Hz."""
    np.testing.assert_allclose(r["f"], [6.875e8, 8e8, 1e9], rtol=1e-6)


def test_dvfs_meets_deadline_exactly_when_uncapped(r: dict[str, np.ndarray]) -> None:
    """The least f meeting (24) makes it tight: MU0 0.8 s, MU1 1.0 s."""
    np.testing.assert_allclose(r["total"][:2], [0.8, 1.0], rtol=1e-6)


# A full offload with compression (rho = 1, eta = 0.5), worked by hand:
#   D = 1e6, C = 1000, J = 200, beta = 0.4, T = 0.8, R = 1e7 bit/s, J_m = 100, f_e = 2e9 Hz.
#   tau = 0.5 * 0.4 + 0.5 = 0.7 -> t_off = 0.07 s; t_dd = 0.5e6 * 100 / 2e9 = 0.025 s;
#   t_com = 1e9 / 2e9 = 0.5 s; t_e = 0.595 s. c_dc = 0.5 * 1e6 * 200 = 1e8, c_loc = 0.
#   f = max(1e8 / 0.8, 1e8 / (0.8 - 0.595)) = 1e8 / 0.205 = 4.87805e8 Hz, t_dc = 0.205 s,
#   latency = 0.205 + max(0, 0.595) = 0.8 s = T. The old rule f = (c_dc + c_loc)/T
#   = 1.25e8 Hz gave t_dc = 0.8 s and a latency of 1.395 s: late by construction.
FULL = _task(
    bits=[1e6], cycles_per_bit=[1000.0], compress_cycles=[200.0], ratio=[0.4], deadline=[0.8]
)


@jax.jit
def _full_offload_jit(eta: jax.Array, f_scale: jax.Array) -> dict[str, jax.Array]:
    """The full offload at compression share `eta` [1], DVFS frequency times `f_scale`."""
    rho, e = jnp.ones(1), eta
    t_off = compute.offload_latency(FULL, rho, e, jnp.array([1e7]))
    t_dd = compute.decompression_latency(FULL, rho, e, jnp.array([100.0]), jnp.array([2e9]))
    t_com = compute.edge_latency(FULL, rho, jnp.array([2e9]))
    t_e = compute.edge_branch_latency(t_off, t_dd, t_com)
    f = compute.mu_frequency(FULL, rho, e, t_e, BASE) * f_scale
    t_dc = compute.compression_latency(FULL, rho, e, f)
    t_loc = compute.local_latency(FULL, rho, f)
    out = {
        "t_e": t_e,
        "f": f,
        "t_dc": t_dc,
        "latency": compute.total_latency(t_dc, t_loc, t_off, t_dd, t_com),
        "e_mu": energy.compression_energy(FULL, rho, e, f, BASE)
        + energy.transmit_energy(t_off, BASE),
    }
    return out


def _full_offload(eta: float, f_scale: float = 1.0) -> dict[str, float]:
    out = _full_offload_jit(np.full(1, eta, np.float32), np.float32(f_scale))
    return {k: float(np.asarray(v)[0]) for k, v in out.items()}


def test_dvfs_full_offload_with_compression_meets_deadline() -> None:
    """rho = 1, eta > 0 with t_e < T is on time (hand values above)."""
    r = _full_offload(0.5)
    assert r["t_e"] == pytest.approx(0.595, rel=1e-6)
    assert r["f"] == pytest.approx(1e8 / 0.205, rel=1e-5)
    assert r["t_dc"] == pytest.approx(0.205, rel=1e-5)
    assert r["latency"] == pytest.approx(0.8, rel=1e-6)
    assert r["latency"] <= 0.8 * (1 + 1e-6)


def test_dvfs_is_the_least_feasible_frequency() -> None:
    """1 % below the DVFS frequency the deadline is missed: for the full offload above,
    t_dc = 0.205 / 0.99 = 0.20707 s -> 0.80207 s; for MU0 (balanced branches) t_dc + t_loc
    = 0.8 / 0.99 = 0.80808 s."""
    assert _full_offload(0.5, 0.99)["latency"] == pytest.approx(0.595 + 0.205 / 0.99, rel=1e-5)
    assert _full_offload(0.5, 0.99)["latency"] > 0.8

    @jax.jit
    def late() -> jax.Array:
        t_off = compute.offload_latency(TASK, RHO, ETA, RATE)
        t_dd = compute.decompression_latency(TASK, RHO, ETA, J_UAV, F_EDGE)
        t_com = compute.edge_latency(TASK, RHO, F_EDGE)
        f = 0.99 * compute.mu_frequency(TASK, RHO, ETA, t_off + t_dd + t_com, BASE)
        return compute.total_latency(
            compute.compression_latency(TASK, RHO, ETA, f),
            compute.local_latency(TASK, RHO, f),
            t_off,
            t_dd,
            t_com,
        )

    assert float(late()[0]) == pytest.approx(0.8 / 0.99, rel=1e-5)


def test_dvfs_continuous_as_eta_goes_to_zero() -> None:
    """At rho = 1, as eta -> 0 the task stays on time (lateness max(latency - T, 0) = 0 on
    both sides of eta = 0; the old rule jumped from 0.595 s late to on time) and the MU
    energy tends to its eta = 0 value. With eta = 0 there is no MU work, f = 0 and the
    latency is t_e = t_off + t_com = 0.1 + 0.5 = 0.6 s (sent uncompressed); with eta > 0
    the least frequency uses the slack, so the latency is T = 0.8 s. Energy at eta = 1e-4:
    e_dc = k1 c_dc^3 / (T - t_e)^2 with c_dc = 2e4 -> 1e-27 * 8e12 / 0.04 = 2e-13 J, and
    e_off = 0.5 * (1 - 0.6e-4) * 0.1 = 0.049997 J -> 3e-6 J below the eta = 0 value."""
    at0 = _full_offload(0.0)
    assert at0["f"] == 0.0 and at0["latency"] == pytest.approx(0.6, rel=1e-6)
    for eta in (1e-1, 1e-2, 1e-3, 1e-4):
        r = _full_offload(eta)
        assert max(r["latency"] - 0.8, 0.0) <= 0.8 * 1e-6
        assert abs(r["e_mu"] - at0["e_mu"]) <= 0.08 * eta  # Lipschitz near 0 (hand bound)
    assert _full_offload(1e-4)["e_mu"] == pytest.approx(at0["e_mu"] - 3e-6, abs=1e-7)


def test_dvfs_late_edge_branch_runs_at_f_max() -> None:
    """t_e >= T: late whatever f is, so f = f_max (item 12). With f_e = 1e9 Hz the full
    offload's t_com = 1 s > T = 0.8 s."""
    freq = jax.jit(lambda t_e: compute.mu_frequency(FULL, jnp.ones(1), jnp.full(1, 0.5), t_e, BASE))
    assert float(freq(np.array([1.07], np.float32))[0]) == BASE.mu_cpu_max_hz


def test_dvfs_numpy_in_numpy_out() -> None:
    """The oracle calls the same rule on float64 numpy arrays: same value, numpy result."""
    t = Task(*(np.array([v]) for v in (1e6, 1000.0, 200.0, 0.4, 0.8)))
    f = compute.mu_frequency(t, np.ones(1), np.full(1, 0.5), np.array([0.595]), BASE)
    assert isinstance(f, np.ndarray) and f.dtype == np.float64
    assert f[0] == pytest.approx(1e8 / 0.205, rel=1e-12)


# --------------------------------------------------------------------------- latencies


def test_transmitted_fraction(r: dict[str, np.ndarray]) -> None:
    """tau = rho (eta beta + 1 - eta): MU0 0.5 (0.5*0.4 + 0.5) = 0.35; rho = 0 -> 0."""
    np.testing.assert_allclose(r["tau"], [0.35, 0.0, 0.0], atol=1e-7)


def test_local_latency_eq19(r: dict[str, np.ndarray]) -> None:
    """Eq. (19) t_loc = (1 - rho) D C / f: MU0 0.5e9/6.875e8 = 0.727273 s;
    MU1 (rho = 0 -> D C / f) 8e8/8e8 = 1 s; MU2 2.25e9/1e9 = 2.25 s."""
    np.testing.assert_allclose(r["t_loc"], [0.5e9 / 6.875e8, 1.0, 2.25], rtol=1e-6)


def test_compression_latency_eq20(r: dict[str, np.ndarray]) -> None:
    """Eq. (20) t_dc = rho eta D J / f: MU0 0.25*1e6*200/6.875e8 = 0.0727273 s; rho = 0 -> 0."""
    np.testing.assert_allclose(r["t_dc"], [5e7 / 6.875e8, 0.0, 0.0], rtol=1e-6)


def test_offload_latency_eq21(r: dict[str, np.ndarray]) -> None:
    """Eq. (21) t_off = tau D / R: MU0 0.35e6/1e7 = 0.035 s; rho = 0 sends nothing -> 0 s even
    at R = 0."""
    np.testing.assert_allclose(r["t_off"], [0.035, 0.0, 0.0], rtol=1e-6)


def test_decompression_latency_eq22(r: dict[str, np.ndarray]) -> None:
    """Eq. (22) t_dd = rho eta D J_m / f_e: MU0 0.25*1e6*100/2e9 = 0.0125 s."""
    np.testing.assert_allclose(r["t_dd"], [0.0125, 0.0, 0.0], rtol=1e-6)


def test_edge_latency_eq23(r: dict[str, np.ndarray]) -> None:
    """Eq. (23) t_com = rho D C / f_e: MU0 0.5*1e6*1000/2e9 = 0.25 s."""
    np.testing.assert_allclose(r["t_com"], [0.25, 0.0, 0.0], rtol=1e-6)


def test_total_latency_eq24(r: dict[str, np.ndarray]) -> None:
    """Eq. (24): t = t_dc + max(t_loc, t_off + t_dd + t_com).
    MU0: 0.0727273 + max(0.727273, 0.035 + 0.0125 + 0.25 = 0.2975) = 0.8 s; MU1 1 s; MU2 2.25 s."""
    np.testing.assert_allclose(r["total"], [0.8, 1.0, 2.25], rtol=1e-6)


def test_offloaded_branch_eqs_21_to_24(r: dict[str, np.ndarray]) -> None:
    """Eq. (24)'s offloaded branch at the edge frequency f_e, t_off + t_dd + t_com with
    eqs. (21)-(23): MU0 0.35e6/1e7 + 0.25e6*100/2e9 + 0.5e9/2e9 = 0.035 + 0.0125 + 0.25
    = 0.2975 s; MU1 and MU2 offload nothing (rho = 0; f_e = 0 too) -> 0 s."""
    np.testing.assert_allclose(r["t_e"], [0.2975, 0.0, 0.0], rtol=1e-6)


def test_offloaded_branch_numpy_in_numpy_out() -> None:
    """The oracle calls it on float64 numpy arrays: the full offload (rho = 1, eta = 0.5,
    J_m = 100) at f_e = 2e9 Hz after t_off = 0.07 s: 0.07 + 0.5e6*100/2e9 + 1e9/2e9
    = 0.07 + 0.025 + 0.5 = 0.595 s, in float64."""
    t = Task(*(np.array([v]) for v in (1e6, 1000.0, 200.0, 0.4, 0.8)))
    one = np.ones(1)
    load = compute.edge_cycles(t, one, 0.5 * one, 100.0 * one)
    t_e = compute.offloaded_branch(0.07 * one, load, 2e9 * one)
    assert isinstance(t_e, np.ndarray) and t_e.dtype == np.float64
    assert t_e[0] == pytest.approx(0.595, rel=1e-12)


def test_total_latency_edge_branch_dominates() -> None:
    """Eq. (24) other branch: t_dc = 0.1, t_loc = 0.2, t_off + t_dd + t_com = 0.3 + 0.1 + 0.4
    -> 0.1 + 0.8 = 0.9 s."""
    t = compute.total_latency(*map(jnp.array, (0.1, 0.2, 0.3, 0.1, 0.4)))
    assert float(t) == pytest.approx(0.9, rel=1e-6)


def test_task_latency_from_its_branches() -> None:
    """Eq. (24) from (t_dc, t_loc, t_e): 0.1 + max(0.2, 0.8) = 0.9 s, as the five-term form;
    in numpy (the oracle's float64) as in jax."""
    t = compute.task_latency(np.float64(0.1), np.float64(0.2), np.float64(0.8))
    assert isinstance(t, np.floating) and t == pytest.approx(0.9, rel=1e-12)
    assert float(compute.task_latency(*map(jnp.array, (0.1, 0.3, 0.2)))) == pytest.approx(0.4)


def test_local_cycles_are_the_work_of_eq19(r: dict[str, np.ndarray]) -> None:
    """c_loc = (1 - rho) D C: MU0 0.5 * 1e6 * 1000 = 5e8; MU1 1e6 * 800 = 8e8; MU2
    1.5e6 * 1500 = 2.25e9 cycles, which at the DVFS frequency take t_loc (eq. (19))."""
    np.testing.assert_allclose(r["c_loc"], [5e8, 8e8, 2.25e9], rtol=1e-6)
    np.testing.assert_allclose(r["c_loc"] / r["f"], r["t_loc"], rtol=1e-6)


def test_compression_cycles_are_the_work_of_eq20(r: dict[str, np.ndarray]) -> None:
    """c_dc = rho eta D J: MU0 0.5 * 0.5 * 1e6 * 200 = 5e7 cycles, which at the DVFS
    frequency take t_dc (eq. (20)); rho = 0 compresses nothing (MU1's eta = 0.7 too)."""
    np.testing.assert_allclose(r["c_dc"], [5e7, 0.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(r["c_dc"][0] / r["f"][0], r["t_dc"][0], rtol=1e-6)


def test_cycle_counts_numpy_in_numpy_out() -> None:
    """The oracle's SLSQP constraints call them on float64 numpy arrays: D = 1e6, C = 1000,
    J = 200, rho = 0.25, eta = 0.5 -> c_loc = 7.5e8, c_dc = 2.5e7 cycles, in float64."""
    t = Task(*(np.array([v]) for v in (1e6, 1000.0, 200.0, 0.4, 0.8)))
    c_loc = compute.local_cycles(t, np.array([0.25]))
    c_dc = compute.compression_cycles(t, np.array([0.25]), np.array([0.5]))
    assert isinstance(c_loc, np.ndarray) and c_loc.dtype == np.float64
    assert isinstance(c_dc, np.ndarray) and c_dc.dtype == np.float64
    assert c_loc[0] == pytest.approx(7.5e8, rel=1e-12)
    assert c_dc[0] == pytest.approx(2.5e7, rel=1e-12)


def test_edge_cycles_are_the_work_of_eqs_22_23(r: dict[str, np.ndarray]) -> None:
    """rho D (C + eta J_m): MU0 0.5 * 1e6 * (1000 + 0.5 * 100) = 5.25e8 cycles, which at
    f_e = 2e9 Hz take t_dd + t_com = 0.0125 + 0.25 s; MUs computing locally none."""
    np.testing.assert_allclose(r["edge_cycles"], [5.25e8, 0.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(r["edge_cycles"][0] / 2e9, r["t_dd"][0] + r["t_com"][0], rtol=1e-6)


def test_edge_frequency_inverts_eqs_22_23(r: dict[str, np.ndarray]) -> None:
    """Edge DVFS f^e = L / y: MU0's 5.25e8 edge cycles in y = t_dd + t_com = 0.0125 + 0.25
    = 0.2625 s need 5.25e8 / 0.2625 = 2e9 Hz, the f_e they were timed at; no load, or no
    time (y <= 0), asks for no frequency."""
    y = r["t_dd"] + r["t_com"]
    f = compute.edge_frequency(jnp.asarray(r["edge_cycles"], jnp.float32), jnp.asarray(y))
    np.testing.assert_allclose(np.asarray(f), [2e9, 0.0, 0.0], rtol=1e-6)
    f = compute.edge_frequency(jnp.array([5.25e8, 5.25e8, 0.0]), jnp.array([0.0, -0.1, 0.5]))
    np.testing.assert_array_equal(np.asarray(f), [0.0, 0.0, 0.0])


def test_edge_frequency_numpy_in_numpy_out() -> None:
    """The oracle's grid calls it on float64 numpy arrays: 1.05e9 cycles (the full offload,
    rho = 1, eta = 0.5, J_m = 100: 1e6 * (1000 + 50)) in 0.525 s -> 2e9 Hz."""
    f = compute.edge_frequency(np.array([1.05e9]), np.array([0.525]))
    assert isinstance(f, np.ndarray) and f.dtype == np.float64
    assert f[0] == pytest.approx(2e9, rel=1e-12)


# --------------------------------------------------------------------------- energies


def test_compression_energy_eq25(r: dict[str, np.ndarray]) -> None:
    """Eq. (25) e_dc = kappa_1 rho eta D J f^2: MU0 1e-27 * 0.25*1e6*200 * (6.875e8)^2
    = 5e-20 * 4.7265625e17 = 0.0236328 J."""
    np.testing.assert_allclose(r["e_dc"], [0.0236328125, 0.0, 0.0], rtol=1e-5)


def test_local_energy_eq26(r: dict[str, np.ndarray]) -> None:
    """Eq. (26) e_loc = kappa_1 (1 - rho) D C f^2: MU0 1e-27 * 5e8 * 4.7265625e17 = 0.236328 J;
    MU1 1e-27 * 8e8 * (8e8)^2 = 0.512 J; MU2 1e-27 * 2.25e9 * (1e9)^2 = 2.25 J."""
    np.testing.assert_allclose(r["e_loc"], [0.236328125, 0.512, 2.25], rtol=1e-5)


def test_transmit_energy_eq27(r: dict[str, np.ndarray]) -> None:
    """Eq. (27) e_off = t_off P_k: MU0 0.035 * 0.5 = 0.0175 J; no transmission -> 0."""
    np.testing.assert_allclose(r["e_off"], [0.0175, 0.0, 0.0], rtol=1e-6)


def test_edge_compute_energy_eq29(r: dict[str, np.ndarray]) -> None:
    """Eq. (29), one MU's term: kappa_2 f_e^2 rho D C = 1e-27 * 4e18 * 5e8 = 2.0 J (MU0)."""
    np.testing.assert_allclose(r["e_con"], [2.0, 0.0, 0.0], rtol=1e-5)


def test_decompression_energy_eq30(r: dict[str, np.ndarray]) -> None:
    """Eq. (30), one MU's term: kappa_2 f_e^2 rho eta D J_m = 1e-27 * 4e18 * 2.5e7 = 0.1 J (MU0)."""
    np.testing.assert_allclose(r["e_dd"], [0.1, 0.0, 0.0], rtol=1e-5)


def test_edge_energy_eqs_29_30(r: dict[str, np.ndarray]) -> None:
    """Eqs. (29) + (30), one MU's terms: kappa_2 f_e^2 rho D (C + eta J_m) = 1e-27 * 4e18
    * 0.5e6 * (1000 + 0.5 * 100) = 2.1 J (MU0: 2.0 J computing + 0.1 J decompression);
    no edge work, no edge energy."""
    np.testing.assert_allclose(r["e_edge"], [2.1, 0.0, 0.0], rtol=1e-5)


def test_edge_energy_numpy_in_numpy_out() -> None:
    """The oracle calls it on float64 numpy arrays: the full offload (rho = 1, eta = 0.5,
    J_m = 100) at f_e = 2e9 Hz: 1e-27 * 4e18 * 1e6 * (1000 + 50) = 4.2 J, in float64."""
    t = Task(*(np.array([v]) for v in (1e6, 1000.0, 200.0, 0.4, 0.8)))
    one = np.ones(1)
    e = energy.edge_energy(compute.edge_cycles(t, one, 0.5 * one, 100.0 * one), 2e9 * one, BASE)
    assert isinstance(e, np.ndarray) and e.dtype == np.float64
    assert e[0] == pytest.approx(4.2, rel=1e-12)


def _f32(x: object) -> jnp.ndarray:
    return jnp.asarray(np.asarray(x, np.float32))


def test_mu_energy_eq28_through_the_env() -> None:
    """Eq. (28) e_k = e_loc + e_dc + e_off as the env assembles it (`slot.slot_metrics`), for
    a hand-built slot whose every term is worked by hand, the uplink rate included.

    M = 2, K = 3, W_R = W_T = 4; pure LOS (epsilon = 1e10) and the radar capped at 1e-12 W
    (its interference, ~1e-24 W, is nothing next to sigma^2 = 3.16228e-10 W), so the rate is
    deterministic. MU0 sits right below UAV0 (d = H = 200 m) and is the only transmitter:
    rho/d^2 = 1e-3/4e4 = 2.5e-8, the matched precoder gives ||g||^2 = W_R W_T rho/d^2 = 4e-7,
    SINR = 0.5 * 4e-7 / 3.16228e-10 = 632.456, R = 1e7 log2(633.456) = 9.30710e7 bit/s.
    MU0: D = 1e6, C = 1000, J = 200, beta = 0.5, T = 1, rho = eta = 0.5, J_m = 100, and UAV0
    grants it its whole f^e = 1e10 Hz (the other MUs' requests do not count).
      tau = 0.5 (0.5*0.5 + 0.5) = 0.375, t_off = 0.375e6 / 9.30710e7 = 4.02919e-3 s,
      e_off = 0.5 W * t_off = 2.01459e-3 J;
      t_e = t_off + 0.25e6*100/1e10 + 0.5e9/1e10 = 0.0565 s + t_off < T, so DVFS gives
      f = max(5.5e8/1, 5e7/(1 - t_e)) = 5.5e8 Hz: e_loc = 1e-27 * 5e8 * 3.025e17 = 0.15125 J,
      e_dc = 1e-27 * 5e7 * 3.025e17 = 0.015125 J; e_0 = 0.1683896 J.
    MU1 asks rho = 0.7 but picks no UAV: all local, D C = 8e8 at f = 8e8 Hz -> 0.512 J.
    MU2 local and late: D C = 2.25e9 cycles in 0.7 s needs 3.2e9 Hz > f_max = 1e9 -> 2.25 J.
    """
    p = design.spec(num_uavs=2, num_mus=3, rician_k=1e10, radar_power_max_w=1e-12)
    uav = [[300.0, 400.0], [800.0, 800.0]]
    task = _task(
        bits=[1e6, 1e6, 1.5e6],
        cycles_per_bit=[1000.0, 800.0, 1500.0],
        compress_cycles=[200.0, 150.0, 100.0],
        ratio=[0.5, 0.3, 0.2],
        deadline=[1.0, 1.0, 0.7],
    )

    @jax.jit
    def run(task: Task) -> dict[str, jax.Array]:
        """The hand-built slot and `slot.slot_metrics` on it, as one compiled program."""
        state = env.EnvState(
            t=jnp.asarray(0, jnp.int32),
            uav_pos=_f32(uav),
            uav_vel=_f32(np.zeros((2, 2))),
            target_pos=_f32(uav),
            mu_pos=_f32([[300.0, 400.0], [100.0, 100.0], [900.0, 100.0]]),
            mu_speed=_f32([2.0] * 3),
            mu_dir=_f32([0.0] * 3),
            mu_mean_dir=_f32([0.0] * 3),
            task=task,
            uav_decompress_cycles=_f32([100.0, 100.0]),
            last_mu_action=mdp.idle_mu_action(p),
        )
        actions = env.Actions(
            env.MUAction(jnp.asarray([1, 0, 0], jnp.int32), _f32([0.5, 0.7, 0.0]), _f32([0.5] * 3)),
            env.UAVAction(_f32(np.zeros((2, 2))), _f32(np.ones((2, 3)))),
        )
        return slot.slot_metrics(jax.random.PRNGKey(3), state, actions, p)[0]

    info = {k: np.asarray(v, np.float64) for k, v in run(task).items()}
    rate = 1e7 * math.log2(1 + 0.5 * 4e-7 / 10**-9.5)
    assert rate == pytest.approx(9.30710e7, rel=1e-6)
    assert info["rate"][0] == pytest.approx(rate, rel=1e-4)
    e_off = 0.5 * 0.375e6 / rate
    assert e_off == pytest.approx(2.01459e-3, rel=1e-5)
    np.testing.assert_allclose(info["e_off"], [e_off, 0.0, 0.0], rtol=1e-4)
    np.testing.assert_allclose(info["e_loc"], [0.15125, 0.512, 2.25], rtol=1e-5)
    np.testing.assert_allclose(info["e_dc"], [0.015125, 0.0, 0.0], rtol=1e-5)
    np.testing.assert_allclose(info["e_mu"], [0.15125 + 0.015125 + e_off, 0.512, 2.25], rtol=1e-5)
    assert info["e_mu"][0] == pytest.approx(0.1683896, rel=1e-5)


def test_rho_zero_is_all_local() -> None:
    """rho = 0 (any eta, any rate or edge CPU): t_loc = D C / f, no compression, no transmission,
    no edge or decompression energy."""
    task = _task(
        bits=[1.2e6, 0.6e6],
        cycles_per_bit=[700.0, 1200.0],
        compress_cycles=[250.0, 120.0],
        ratio=[0.3, 0.45],
        deadline=[0.9, 0.75],
    )

    @jax.jit
    def run(task: Task) -> tuple[jax.Array, jax.Array, list[jax.Array]]:
        rho, eta = jnp.zeros(2), jnp.array([1.0, 0.4])
        rate, f_e, j_m = jnp.array([0.0, 5e6]), jnp.array([0.0, 3e9]), jnp.array([80.0, 120.0])
        f = compute.mu_frequency(task, rho, eta, jnp.zeros(2), BASE)
        zero = [
            compute.compression_latency(task, rho, eta, f),
            compute.offload_latency(task, rho, eta, rate),
            compute.decompression_latency(task, rho, eta, j_m, f_e),
            compute.edge_latency(task, rho, f_e),
            energy.compression_energy(task, rho, eta, f, BASE),
            energy.edge_compute_energy(task, rho, f_e, BASE),
            energy.decompression_energy(task, rho, eta, j_m, f_e, BASE),
        ]
        return f, compute.local_latency(task, rho, f), zero

    f, t_loc, zero = run(task)
    # f = D C / T: 8.4e8/0.9 = 9.3333e8 Hz, 7.2e8/0.75 = 9.6e8 Hz (both below 1e9)
    np.testing.assert_allclose(np.asarray(f), [8.4e8 / 0.9, 9.6e8], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(t_loc), [0.9, 0.75], rtol=1e-6)
    for z in zero:
        np.testing.assert_array_equal(np.asarray(z), 0.0)


def test_eta_zero_means_no_compression() -> None:
    """eta = 0, rho = 1: all data sent uncompressed (tau = 1, t_off = 1e6/2e6 = 0.5 s), no
    compression or decompression time or energy; zero MU work -> f = 0, t_loc = t_dc = 0."""
    task = _task(
        bits=[1e6], cycles_per_bit=[1000.0], compress_cycles=[200.0], ratio=[0.3], deadline=[1.0]
    )

    @jax.jit
    def run(task: Task) -> dict[str, jax.Array]:
        rho, eta = jnp.ones(1), jnp.zeros(1)
        f = compute.mu_frequency(task, rho, eta, jnp.array([0.5]), BASE)
        f_e, j_m = jnp.array([2e9]), jnp.array([100.0])
        out = {
            "f": f,
            "tau": compute.transmitted_fraction(rho, eta, task.ratio),
            "t_loc": compute.local_latency(task, rho, f),
            "t_dc": compute.compression_latency(task, rho, eta, f),
            "t_off": compute.offload_latency(task, rho, eta, jnp.array([2e6])),
            "e_dd": energy.decompression_energy(task, rho, eta, j_m, f_e, BASE),
            "t_dd": compute.decompression_latency(task, rho, eta, j_m, f_e),
        }
        return {k: v[0] for k, v in out.items()}

    r = {k: float(v) for k, v in run(task).items()}
    assert r["f"] == 0.0
    assert r["tau"] == pytest.approx(1.0)
    assert r["t_loc"] == 0.0
    assert r["t_dc"] == 0.0
    assert r["t_off"] == pytest.approx(0.5)
    assert r["e_dd"] == 0.0
    assert r["t_dd"] == 0.0


# --------------------------------------------------------------------------- safe division


def test_safe_div() -> None:
    """Zero work -> 0 s (even at zero rate); positive work at zero rate -> MAX_LATENCY_S;
    huge ratios saturate at MAX_LATENCY_S; never inf or NaN. 6/3 = 2."""
    work = np.array([0.0, 0.0, 5.0, 6.0, 1e30], np.float32)
    rate = np.array([0.0, 4.0, 0.0, 3.0, 1e-10], np.float32)
    t = np.asarray(jax.jit(compute.safe_div)(work, rate))
    np.testing.assert_array_equal(t, [0.0, 0.0, MAX_LATENCY_S, 2.0, MAX_LATENCY_S])
    assert np.all(np.isfinite(t))


def test_zero_resources_saturate_latency() -> None:
    """Offloading with zero rate and zero edge CPU: t_off, t_dd, t_com = MAX_LATENCY_S, finite."""
    task = _task(
        bits=[1e6], cycles_per_bit=[1000.0], compress_cycles=[200.0], ratio=[0.3], deadline=[1.0]
    )

    @jax.jit
    def run(task: Task) -> tuple[tuple[jax.Array, ...], jax.Array]:
        rho, eta = jnp.array([0.6]), jnp.array([0.5])
        z = jnp.zeros(1)
        latencies = (
            compute.offload_latency(task, rho, eta, z),
            compute.decompression_latency(task, rho, eta, jnp.array([100.0]), z),
            compute.edge_latency(task, rho, z),
        )
        return latencies, compute.total_latency(z, z, *(jnp.full(1, MAX_LATENCY_S),) * 3)

    latencies, total = run(task)
    for t in latencies:
        assert float(t[0]) == MAX_LATENCY_S
    assert np.isfinite(np.asarray(total)).all()


# --------------------------------------------------------------------------- propulsion, eq. (34)


def _zeng(v: float) -> float:
    """Zeng 2019 / eq. (34) written out with the paper's and Zeng's constants."""
    P1, P2, U, v0, A = 59.03, 79.07, 120.0, 3.6, 0.503
    d0, rho0, s = 0.6, 1.225, 0.05
    blade = P1 * (1 + 3 * v**2 / U**2)
    parasite = 0.5 * d0 * rho0 * s * A * v**3
    induced = P2 * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v**2 / (2 * v0**2))
    return blade + parasite + induced


_flight_power = jax.jit(energy.flight_power, static_argnums=1)


def test_hover_power_eq34() -> None:
    """v = 0: P1 + P2 = 59.03 + 79.07 = 138.1 W."""
    assert float(_flight_power(np.float32(0.0), BASE)) == pytest.approx(138.1, rel=1e-6)


def test_flight_power_eq34_at_10_mps() -> None:
    """v = 10 m/s: blade 59.03 (1 + 300/14400) = 60.2597; parasite 0.5*0.6*1.225*0.05*0.503*1000
    = 9.24263; induced: v^4/(4 v0^4) = 1e4/671.846 = 14.8844, sqrt(15.8844) = 3.98552,
    v^2/(2 v0^2) = 3.85802, 79.07 sqrt(0.12750) = 28.234. Total 97.736 W."""
    got = float(_flight_power(np.float32(10.0), BASE))
    assert _zeng(10.0) == pytest.approx(97.736, abs=2e-3)
    assert got == pytest.approx(_zeng(10.0), rel=1e-5)


@pytest.mark.parametrize("v", [1.0, 3.6, 5.0, 14.0, 20.0, 28.0])
def test_flight_power_eq34_vs_formula(v: float) -> None:
    """Eq. (34) over speeds up to beyond v_max (float64 reference; the induced term cancels
    badly at high v if written naively in float32)."""
    got = float(_flight_power(np.float32(v), BASE))
    assert got == pytest.approx(_zeng(v), rel=1e-5)


def test_flight_power_has_interior_minimum() -> None:
    """Eq. (34) shape (Zeng 2019): the power dips below hover at moderate speed and rises again,
    P(10) ~ 97.7 W < P(0) = 138.1 W and P(20) > P(10)."""
    p = np.asarray(_flight_power(np.array([0.0, 10.0, 20.0], np.float32), BASE))
    assert p[1] < p[0] and p[2] > p[1]


def test_flight_energy_eq35() -> None:
    """Eq. (35) e_fly = p_fly delta_t: delta_t = 2 s at hover -> 276.2 J."""
    p = BASE.replace(slot_s=2.0)
    e_fly = jax.jit(energy.flight_energy, static_argnums=1)(np.float32(0.0), p)
    assert float(e_fly) == pytest.approx(276.2, rel=1e-6)


def test_radar_energy_switch() -> None:
    """Model notes item 10: P_rad delta_t, switchable. 3 W * 2 s = 6 J; off -> 0."""
    p = BASE.replace(slot_s=2.0)
    e_rad = jax.jit(energy.radar_energy, static_argnums=1)
    assert float(e_rad(np.float32(3.0), p)) == pytest.approx(6.0)
    assert float(e_rad(np.float32(3.0), p.replace(radar_energy=False))) == 0.0
