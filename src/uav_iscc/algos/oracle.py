"""Optimisation reference ("oracle"): the least weighted energy of one slot's allocation.

Given the UAV positions, the association and the slot's fading, `solve_slot` chooses the
MUs' offloading and compression shares (rho, eta) and the edge-CPU requests of every UAV
so that the slot's weighted energy (37a) is least under the deadlines (37j). It returns
env actions, and its objective is the env's own (`slot.slot_metrics` at those actions and
the same fading key), so it is an achievable value for that slot, not a model estimate.
docs/baselines.md, "Optimisation reference (oracle)", states what is fixed, what is
relaxed and how the solver works.

What the solver uses (all verified in `slot.slot_metrics`):

* The uplink rate of an offloading MU depends on the transmit set (MUs with assoc > 0 and
  rho > 0), the association, the positions and the fading key, not on the values of rho
  or eta. With the association fixed and every associated MU given rho > 0, the rates are
  constants; the oracle reads them from `slot.slot_metrics` (it sees the slot's fading:
  a reference, not a causal policy).
* The MU CPU frequency is the env's DVFS (`compute.mu_frequency`, model notes item 12):
  the least f that meets the deadline on both branches of (24) given the offloaded
  branch t_e = t_off + t_dd + t_com; no action sets it, so the oracle does not either.
* The edge frequency of MU k is f_max r_k / max(1, sum_k r_k) for requests r. Any
  f >= 0 with sum_{k in K_m} f_k <= f_max is reachable (r = f / f_max), so the oracle
  chooses frequencies and returns r = f / f_max.
* Flight and radar energy do not depend on (rho, eta, r); the UAV accelerations come
  from outside (the base policy) and are passed through.

Per UAV the problem is then: minimise sum_k e_k(rho_k, eta_k, f_k) + omega kappa_2 f_k^2 L_k
subject to t_off + L_k / f_k <= T_k (the offloaded branch), the MU's own work within T_k
at f_max, and sum_k f_k <= f_max, with L_k = rho D (C + eta J_m) the edge cycles. The
edge time y_k = L_k / f_k trades the MU's compression speed (its DVFS frequency rises as
y_k eats into the time left after offloading) against the edge energy. The solver:

1. evaluates every MU on a (rho, eta, edge time) grid: `RHO_GRID_N` x `ETA_GRID_N`
   points times the `EDGE_TIME_GRID` fractions plus the least-energy fraction
   (`compute.least_energy_edge_time`);
2. keeps as many MUs feasible as possible (sorting by least needed edge frequency, which
   maximises the count exactly for the grid); the rest are "late";
3. solves the coupling sum_k f_k <= cap by Lagrangian bisection on a price per Hz, over
   each MU's Pareto front of (f_k, cost) points;
4. polishes each UAV's solution with SLSQP in (rho, eta, f) from that point and keeps the
   polished point only if it is feasible and better in the model;
5. late MUs minimise their latency with what frequency is left (at least `LATE_FLOOR`).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import glob
import os
import time
from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import scipy
from jax import Array
from scipy import optimize

from uav_iscc import env, seeds, slot
from uav_iscc.algos import heuristics
from uav_iscc.algos.policy import Policy
from uav_iscc.design import EnvSpec
from uav_iscc.metrics import summarize
from uav_iscc.physics import compute, energy
from uav_iscc.physics.compute import Task

RHO_MIN: float = 1e-4  # least rho of an associated MU (rho = 0 would change the transmit set)
RHO_GRID_N: int = 100  # rho grid 0.01, 0.02, ..., 1
ETA_GRID_N: int = 21  # eta grid 0, 0.05, ..., 1
# Fractions of the time left after offloading that the edge work gets (the rest is the
# MU's compression time; item 12), besides the least-energy fraction of each (rho, eta).
EDGE_TIME_GRID: tuple[float, ...] = (1.0, 0.95, 0.85, 0.7, 0.5, 0.3, 0.15)
TIME_MARGIN: float = 1e-5  # relative time kept in hand for float32 rounding in the env
LATE_FLOOR: float = 0.01  # least share of f_max given to a late MU (keeps latency finite)
BISECTION_STEPS: int = 60
POLISH: bool = False


# --------------------------------------------------------------------------- BLAS threads


@functools.cache
def _scipy_openblas() -> Any:
    """scipy's bundled OpenBLAS (None if not found): its thread count is set per solve."""
    libs = os.path.join(os.path.dirname(scipy.__file__), os.pardir, "scipy.libs")
    for path in sorted(glob.glob(os.path.join(libs, "libscipy_openblas*.so*"))):
        try:
            lib = ctypes.CDLL(path)
            lib.scipy_openblas_get_num_threads()
            return lib
        except (OSError, AttributeError):
            continue
    return None


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    """SLSQP's tiny LAPACK calls with one OpenBLAS thread. With JAX's CPU threads busy
    next to it, multi-threaded OpenBLAS made each SLSQP iteration ~100x slower here
    (4 ms instead of 0.04 ms for 15 variables)."""
    lib = _scipy_openblas()
    if lib is None:
        yield
        return
    before = lib.scipy_openblas_get_num_threads()
    lib.scipy_openblas_set_num_threads(1)
    try:
        yield
    finally:
        lib.scipy_openblas_set_num_threads(before)


# --------------------------------------------------------------------------- jitted env pieces


@jax.jit
def _metrics(key: Array, state: env.EnvState, actions: env.Actions, params: EnvSpec) -> dict:
    return slot.slot_metrics(key, state, actions, params)[0]


def effective_assoc(mu: env.MUAction, params: EnvSpec) -> np.ndarray:
    """The association as the env resolves it, with rho = 0 MUs turned local: [K] in 0..M.

    An MU with assoc > 0 but rho = 0 sends nothing and computes everything locally, which
    is exactly assoc = 0; the per-UAV cap (`max_mus_per_uav`) is applied as in the env.
    """
    serving, offloads = slot.association(mu, params)
    rho = np.asarray(mu.rho)
    active = np.asarray(offloads) & (rho > 0)
    return np.where(active, np.asarray(serving) + 1, 0).astype(np.int32)


def _as_assoc(assoc: Any, params: EnvSpec) -> np.ndarray:
    if isinstance(assoc, env.MUAction):
        return effective_assoc(assoc, params)
    a = jnp.asarray(assoc, jnp.int32)
    K = params.num_mus
    return effective_assoc(env.MUAction(a, jnp.ones(K), jnp.zeros(K)), params)


# --------------------------------------------------------------------------- numpy model


class _MU:
    """Task and link constants of the offloading MUs (float64 arrays [n, 1])."""

    def __init__(self, state: env.EnvState, idx: np.ndarray, rate: np.ndarray, serving, p):
        t = state.task
        col = lambda x: np.asarray(x, np.float64)[idx][:, None]  # noqa: E731
        self.task = Task(*(col(x) for x in t))
        self.Jm = np.asarray(state.uav_decompress_cycles, np.float64)[serving[idx]][:, None]
        self.R = np.asarray(rate, np.float64)[idx][:, None]
        self.params = p
        self.f_uav = float(p.uav_cpu_max_hz)
        self.omega = float(p.omega)

    def take(self, idx: np.ndarray | slice) -> _MU:
        """The MUs `idx` (rows) of this set."""
        out = object.__new__(_MU)
        out.__dict__ = dict(self.__dict__)
        out.task = Task(*(x[idx] for x in self.task))
        out.Jm, out.R = self.Jm[idx], self.R[idx]
        return out


def _model(u: _MU, rho: np.ndarray, eta: np.ndarray, f_edge: np.ndarray) -> dict:
    """The env's equations (19)-(30) for the MU side and the edge load, in float64, through
    the env's own `compute` and `energy` functions (numpy in, numpy out).

    f_edge is the edge frequency of each MU's offloaded work; the MU frequency is the
    env's DVFS for the resulting offloaded branch (`compute.mu_frequency`). `ok` means the
    deadline is met, the offloaded branch with TIME_MARGIN to spare, and f_edge <= f_m^max.
    """
    t, p = u.task, u.params
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t_off = compute.offload_latency(t, rho, eta, u.R)
        load = compute.edge_cycles(t, rho, eta, u.Jm)
        t_edge = np.where(load > 0, compute.offloaded_branch(t_off, load, f_edge), 0.0)
        f = compute.mu_frequency(t, rho, eta, t_edge, p)
        t_loc = compute.local_latency(t, rho, f)
        t_dc = compute.compression_latency(t, rho, eta, f)
        latency = compute.task_latency(t_dc, t_loc, t_edge)
        e_mu = (
            energy.local_energy(t, rho, f, p)
            + energy.compression_energy(t, rho, eta, f, p)
            + energy.transmit_energy(t_off, p)
        )
        # The DVFS puts the latency at T whenever the MU has work; the offloaded branch
        # keeps TIME_MARGIN in hand for the env's float32 rounding.
        on_time = (t_edge <= t.deadline * (1.0 - TIME_MARGIN)) & (latency <= t.deadline)
        ok = on_time & (f_edge <= u.f_uav)
        e_edge = energy.edge_energy(load, f_edge, p)
        cost = e_mu + u.omega * e_edge
    return {
        "t_off": t_off,
        "t_dc": t_dc,
        "e_mu": e_mu,
        "e_edge": e_edge,
        "load": load,
        "latency": latency,
        "ok": ok,
        "cost": np.where(ok, cost, np.inf),
    }


def _edge_budget(u: _MU, rho: np.ndarray, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(edge load, time left after offloading T (1 - TIME_MARGIN) - t_off)."""
    t = u.task
    with np.errstate(divide="ignore", invalid="ignore"):
        t_off = compute.offload_latency(t, rho, eta, u.R)
    load = compute.edge_cycles(t, rho, eta, u.Jm)
    return load, t.deadline * (1.0 - TIME_MARGIN) - t_off


def _grid_model(
    u: _MU, grid: tuple[int, int] = (RHO_GRID_N, ETA_GRID_N)
) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    """`_model` on the (rho, eta, edge time) grid: (model [n, G], rho, eta, f_edge [n, G]).

    The edge work gets a fraction y / budget in `EDGE_TIME_GRID` of the time left after
    offloading, plus the fraction that `compute.least_energy_edge_time` finds best at no CPU price
    (exact for one MU with spare CPU), so f_edge = load / y. `grid`: the (rho, eta) grid's
    sizes (`_grid`).
    """
    rg, eg = _grid(*grid)
    load, budget = _edge_budget(u, rg, eg)  # [n, RE]
    fracs = [np.broadcast_to(np.float64(x), load.shape) for x in EDGE_TIME_GRID]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        y = compute.least_energy_edge_time(u.task, rg, eg, load, budget, u.params)
        best = y / np.where(budget > 0, budget, 1.0)
    fracs.append(np.clip(best, 1e-6, 1.0))
    frac = np.concatenate(fracs, axis=1)  # [n, RE * F]
    rho = np.tile(rg, (1, len(fracs)))
    eta = np.tile(eg, (1, len(fracs)))
    load, budget = np.tile(load, (1, len(fracs))), np.tile(budget, (1, len(fracs)))
    with np.errstate(divide="ignore", invalid="ignore"):
        y = frac * np.where(budget > 0, budget, 1.0)
        f_edge = np.where(budget > 0, compute.edge_frequency(load, y), np.inf)
    rho, eta = np.broadcast_to(rho, f_edge.shape), np.broadcast_to(eta, f_edge.shape)
    return _model(u, rho, eta, f_edge), rho, eta, f_edge


@functools.cache
def _grid(rho_n: int = RHO_GRID_N, eta_n: int = ETA_GRID_N) -> tuple[np.ndarray, np.ndarray]:
    """The (rho, eta) grid [1, rho_n eta_n]: rho in 1/rho_n, ..., 1 and eta in 0, ..., 1."""
    rho = np.linspace(0.0, 1.0, rho_n + 1)[1:]
    eta = np.linspace(0.0, 1.0, eta_n)
    r, e = np.meshgrid(rho, eta, indexing="ij")
    return r.reshape(1, -1), e.reshape(1, -1)


# --------------------------------------------------------------------------- per-UAV solver


def _pareto(fe: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Indices of the points (fe, cost) with finite cost that no other point beats in both
    (fewer Hz and less energy): the only points argmin_g cost_g + lam fe_g can pick for
    some lam >= 0."""
    idx = np.flatnonzero(np.isfinite(cost))
    order = idx[np.lexsort((cost[idx], fe[idx]))]
    best_before = np.minimum.accumulate(np.concatenate([[np.inf], cost[order]]))[:-1]
    return order[cost[order] < best_before]


def _dual(cost: np.ndarray, fe: np.ndarray, cap: float) -> tuple[np.ndarray, float]:
    """argmin_g cost + lam fe per MU (rows), least lam >= 0 with sum fe <= cap.

    Each row is first reduced to its Pareto front (`_pareto`), where the minimiser for a
    price lam lies; the price is then found by bisection.
    """
    hulls = [_pareto(fe[i], cost[i]) for i in range(cost.shape[0])]
    n_h = max(len(h) for h in hulls)
    H = np.array([np.pad(h, (0, n_h - len(h)), mode="edge") for h in hulls])
    rows = np.arange(cost.shape[0])[:, None]
    c_h, f_h = cost[rows, H], fe[rows, H]

    def pick(lam: float) -> np.ndarray:
        return H[rows[:, 0], np.argmin(c_h + lam * f_h, axis=1)]

    total = lambda g: float(np.sum(fe[rows[:, 0], g]))  # noqa: E731
    g = pick(0.0)
    if total(g) <= cap:
        return g, 0.0
    hi = 1e-15
    while total(pick(hi)) > cap and hi < 1e3:
        hi *= 10.0
    lo = hi / 10.0 if hi > 1e-15 else 0.0
    for _ in range(BISECTION_STEPS):
        mid = np.sqrt(lo * hi) if lo > 0 else hi / 2.0
        if total(pick(mid)) <= cap:
            hi = mid
        else:
            lo = mid
    return pick(hi), hi


# The SLSQP polish's own form of the edge cost, omega kappa_2 (f^e)^2 L as one product
# with omega kappa_2 first. It equals omega `energy.edge_energy` but for float64 rounding
# (tests/test_oracle.py), and stays a twin because the polish turns last-bit differences
# into other results: its central differences (h = 1e-6) and its iterates on the
# feasibility boundary move. With the physics function in its place, 8 of 19 polished
# slots (tiny, s1-random, default) came out up to 0.2 % apart; the grid did not move.


def _polish_edge_cost(load: np.ndarray, f_edge: np.ndarray, params: EnvSpec) -> np.ndarray:
    """omega kappa_2 (f^e)^2 L: mirrors omega `energy.edge_energy` (eqs. (29) + (30))."""
    return float(params.omega) * float(params.kappa_uav) * f_edge**2 * load


def _polish(u: _MU, rho: np.ndarray, eta: np.ndarray, fe: np.ndarray, cap: float):
    """SLSQP in (rho, eta, f_edge / f_max) from a feasible start; None if it fails to
    improve. The model is the env's (`_model`'s physics functions, the offloaded branch
    and the edge energy in the polish's own forms above), with central-difference
    derivatives (one vectorised model call per Jacobian). Constraints: the edge branch and
    the MU's own work within T (1 - TIME_MARGIN) (the DVFS then meets the deadline, item
    12), and the frequencies within `cap`."""
    n = rho.shape[0]
    f_max = u.f_uav
    m0 = _model(u, rho[:, None], eta[:, None], fe[:, None])
    c0 = float(np.sum(m0["cost"]))
    # The objective's scale: the start's cost in the polish's own form (the start is on
    # the grid's Pareto fronts, so feasible).
    scale = max(
        float(np.sum(m0["e_mu"] + _polish_edge_cost(m0["load"], fe[:, None], u.params))), 1e-12
    )
    t = u.task
    T = t.deadline[:, 0] * (1.0 - TIME_MARGIN)
    h = 1e-6
    lo = np.concatenate([np.full(n, RHO_MIN), np.zeros(n), np.full(n, 1e-6)])
    hi = np.concatenate([np.ones(n), np.ones(n), np.full(n, min(1.0, cap / f_max))])

    def columns(x: np.ndarray) -> np.ndarray:
        """x, then x +- h e_j for every variable j (clipped to the bounds): [3n, 1 + 6n]."""
        E = np.eye(3 * n) * h
        return np.concatenate(
            [x[:, None], np.clip(x[:, None] + E, lo[:, None], hi[:, None]),
             np.clip(x[:, None] - E, lo[:, None], hi[:, None])], axis=1,
        )  # fmt: skip

    def slot_terms(x: np.ndarray) -> dict[str, np.ndarray]:
        X = columns(x)
        r, e, phi = X[:n], X[n : 2 * n], X[2 * n :]
        with np.errstate(all="ignore"):
            load = compute.edge_cycles(t, r, e, u.Jm)
            t_off = compute.offload_latency(t, r, e, u.R)
            t_edge = compute.offloaded_branch(t_off, load, phi * f_max)
            f = compute.mu_frequency(t, r, e, t_edge, u.params)
            e_mu = (
                energy.local_energy(t, r, f, u.params)
                + energy.compression_energy(t, r, e, f, u.params)
                + energy.transmit_energy(t_off, u.params)
            )
            edge = _polish_edge_cost(load, phi * f_max, u.params)
            c_dc = compute.compression_cycles(t, r, e)
            c_loc = compute.local_cycles(t, r)
            f_cap = float(u.params.mu_cpu_max_hz)
            g_edge = (T[:, None] - t_edge) / T[:, None]  # offloaded branch in time
            g_comp = (f_cap * (T[:, None] - t_edge) - c_dc) / (f_cap * T[:, None])
            g_own = 1.0 - (c_dc + c_loc) / (f_cap * T[:, None])
        obj = np.sum(e_mu + edge, axis=0) / scale  # [1 + 6n]
        con = np.concatenate([g_edge, g_comp, g_own], axis=0)  # [3n, 1 + 6n]
        coupling = (cap - f_max * np.sum(phi, axis=0)) / f_max
        con = np.concatenate([con, coupling[None]], axis=0)
        step = X[:, 1 : 1 + 3 * n].diagonal() - X[:, 1 + 3 * n :].diagonal()
        step = np.where(step > 0, step, 1.0)
        d = lambda q: (q[..., 1 : 1 + 3 * n] - q[..., 1 + 3 * n :]) / step  # noqa: E731
        return {"obj": obj[0], "g_obj": d(obj), "con": con[:, 0], "J": d(con)}

    cache: dict[bytes, dict[str, np.ndarray]] = {}

    def get(x: np.ndarray) -> dict[str, np.ndarray]:
        k = x.tobytes()
        if k not in cache:
            cache.clear()
            cache[k] = slot_terms(x)
        return cache[k]

    x0 = np.clip(np.concatenate([rho, eta, fe / f_max]), lo, hi)
    try:
        with _one_blas_thread():
            res = optimize.minimize(
                lambda x: get(x)["obj"],
                x0,
                jac=lambda x: get(x)["g_obj"],
                method="SLSQP",
                bounds=list(zip(lo, hi, strict=True)),
                constraints=[
                    {"type": "ineq", "fun": lambda x: get(x)["con"], "jac": lambda x: get(x)["J"]}
                ],
                options={"maxiter": 100, "ftol": 1e-10},
            )
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(res.x)):
        return None
    r, e, phi = np.split(np.clip(res.x, lo, hi), 3)
    m = _model(u, r[:, None], e[:, None], (phi * f_max)[:, None])
    if not np.all(m["ok"]) or np.sum(phi * f_max) > cap * (1.0 + 1e-9):
        return None
    if float(np.sum(m["cost"])) >= c0:
        return None
    return r, e, phi * f_max


def _solve_uav(
    u: _MU, polish: bool, grid: tuple[int, int] = (RHO_GRID_N, ETA_GRID_N)
) -> dict[str, Any]:
    """Allocation for one UAV's n offloading MUs: rho, eta, f [n], late [n] bool, on the
    (rho, eta) grid of sizes `grid`."""
    n = u.task.bits.shape[0]
    m, rho_g, eta_g, fe_g = _grid_model(u, grid)  # [n, G]
    f_max = u.f_uav
    feasible_any = np.any(m["ok"], axis=1)
    need = np.where(feasible_any, np.min(np.where(m["ok"], fe_g, np.inf), axis=1), np.inf)
    # Most MUs on time: smallest needs first, each late MU reserving LATE_FLOOR f_max.
    on_time = np.zeros(n, bool)
    used = 0.0
    for i in np.argsort(need, kind="stable"):
        if not np.isfinite(need[i]):
            break
        late_after = n - on_time.sum() - 1
        if used + need[i] <= f_max * (1.0 - LATE_FLOOR * late_after):
            on_time[i] = True
            used += need[i]
    late = ~on_time
    cap = f_max * (1.0 - LATE_FLOOR * late.sum())
    rho, eta, f = np.zeros(n), np.zeros(n), np.zeros(n)
    lam, polished = 0.0, False
    idx = np.flatnonzero(on_time)
    if idx.size:
        g, lam = _dual(m["cost"][idx], fe_g[idx], cap)
        rho[idx], eta[idx], f[idx] = rho_g[idx, g], eta_g[idx, g], fe_g[idx, g]
        if polish:
            better = _polish(u.take(idx), rho[idx], eta[idx], f[idx], cap)
            if better is not None:
                rho[idx], eta[idx], f[idx] = better
                polished = True
    if late.any():
        share = max(f_max - float(np.sum(f)), 0.0) / late.sum()
        rg, eg = _grid(*grid)
        for i in np.flatnonzero(late):
            ui = u.take(slice(i, i + 1))
            mi = _model(ui, rg, eg, np.full_like(rg, share))
            e = mi["e_mu"][0] + ui.omega * mi["e_edge"][0]
            g = np.lexsort((e, mi["latency"][0]))[0]
            rho[i], eta[i], f[i] = rg[0, g], eg[0, g], share
    return {"rho": rho, "eta": eta, "f": f, "late": late, "lam": lam, "polished": polished}


# --------------------------------------------------------------------------- public API


def solve_slot(
    state: env.EnvState,
    assoc: Any,
    params: EnvSpec,
    key: Array,
    accel: Array | None = None,
    *,
    polish: bool = POLISH,
) -> tuple[env.MUAction, Array, dict[str, Any]]:
    """Least weighted energy allocation of one slot for a fixed association.

    state: the slot's state (positions, tasks); assoc: [K] ints in 0..M (0 = local) or an
    `MUAction` (its rho = 0 MUs count as local, see `effective_assoc`); key: the key that
    `slot.slot_metrics` gets in this slot (in `env.step_env`: the first of
    `jax.random.split(k_env, 3)`); accel: the UAV accelerations [M, 2] (zeros if None),
    only for the flight energy of the reported objective.

    Returns (mu_action, cpu [M, K], info) with info["objective"] the env's objective of
    the slot at these actions, info["metrics"] all of `slot.slot_metrics` (numpy),
    info["late"] [K] the MUs the solver could not fit on time, info["lam"] [M] the
    CPU price of each UAV, info["solve_s"] the wall time.
    """
    t0 = time.perf_counter()
    params = params.replace(cpu_shares="request")  # it returns frequencies as requests
    K, M = params.num_mus, params.num_uavs
    a = _as_assoc(assoc, params)
    accel = jnp.zeros((M, 2)) if accel is None else jnp.asarray(accel)
    offl = a > 0
    serving = np.clip(a - 1, 0, M - 1)
    # The rates of this transmit set (any rho > 0 gives the same rates).
    probe = env.MUAction(jnp.asarray(a), jnp.asarray(offl, jnp.float32), jnp.zeros(K))
    probe_uav = env.UAVAction(accel, jnp.zeros((M, K)))
    rate = np.asarray(_metrics(key, state, env.Actions(probe, probe_uav), params)["rate"])

    rho, eta, cpu = np.zeros(K), np.zeros(K), np.zeros((M, K))
    late = np.zeros(K, bool)
    lam = np.zeros(M)
    polished = np.zeros(M, bool)
    for m in range(M):
        idx = np.flatnonzero(offl & (serving == m))
        if idx.size == 0:
            continue
        u = _MU(state, idx, rate, serving, params)
        sol = _solve_uav(u, polish)
        rho[idx], eta[idx] = sol["rho"], sol["eta"]
        cpu[m, idx] = sol["f"] / params.uav_cpu_max_hz
        late[idx] = sol["late"]
        lam[m], polished[m] = sol["lam"], sol["polished"]
    # Requests sum to <= 1 per UAV (cap <= f_max); guard float rounding so the env does not
    # rescale them.
    cpu = cpu / np.maximum(1.0, cpu.sum(axis=1, keepdims=True))
    mu = env.MUAction(
        jnp.asarray(a, jnp.int32), jnp.asarray(rho, jnp.float32), jnp.asarray(eta, jnp.float32)
    )
    cpu_j = jnp.asarray(cpu, jnp.float32)
    metrics = _metrics(key, state, env.Actions(mu, env.UAVAction(accel, cpu_j)), params)
    metrics = {k: np.asarray(v) for k, v in metrics.items()}
    info = {
        "objective": float(metrics["objective"]),
        "metrics": metrics,
        "late": late,
        "lam": lam,
        "polished": polished,
        "rate": rate,
        "solve_s": time.perf_counter() - t0,
    }
    return mu, cpu_j, info


def slot_key(k_env: Array) -> Array:
    """The fading key `env.step_env(k_env, ...)` hands to `slot.slot_metrics`."""
    return jax.random.split(k_env, 3)[0]


@functools.partial(jax.jit, static_argnums=2)
def _base_actions(k: Array, state: env.EnvState, policy: Policy, params: EnvSpec):
    k_mu, k_uav, k_env = jax.random.split(k, 3)
    mu = policy.mu(k_mu, state, params)
    uav = policy.uav(k_uav, state, mu, params)
    return mu, uav, k_env


@jax.jit
def _step(k_env: Array, state: env.EnvState, actions: env.Actions, params: EnvSpec):
    _, nxt, _, _, info = env.step_env(k_env, state, actions, params)
    return nxt, info


_reset = jax.jit(env.reset)


def oracle_policy(base: str = "energy-min") -> Policy:
    """The base heuristic whose association and UAV motion the oracle keeps."""
    return heuristics.get(base)


def run_oracle_episode(
    key: Array, params: EnvSpec, base: str = "energy-min", polish: bool = POLISH
) -> tuple[dict, dict]:
    """One episode of the oracle policy, host-side, slot by slot; like
    `evaluation.run_episode` (same keys): association and UAV accelerations from `base`,
    (rho, eta, CPU) from `solve_slot` with the slot's fading key. Returns (infos, traj)
    with numpy arrays and a leading time axis; infos also hold "solve_s" [T] and
    "oracle_late" [T, K] (the MUs `solve_slot` could not fit on time)."""
    policy = oracle_policy(base)
    # The solver returns CPU requests; the base scheme's own UAV CPU action is not used.
    params = heuristics.policy_params(base, params).replace(cpu_shares="request")
    k_reset, k_run = jax.random.split(key)
    _, state = _reset(k_reset, params)
    start = {"uav_pos": np.asarray(state.uav_pos)[None], "mu_pos": np.asarray(state.mu_pos)[None]}
    infos, pos = [], []
    for k in jax.random.split(k_run, params.episode_length):
        mu_b, uav_b, k_env = _base_actions(k, state, policy, params)
        mu, cpu, sol = solve_slot(state, mu_b, params, slot_key(k_env), uav_b.accel, polish=polish)
        state, info = _step(k_env, state, env.Actions(mu, env.UAVAction(uav_b.accel, cpu)), params)
        info = {k: np.asarray(v) for k, v in info.items()}
        info["solve_s"] = np.asarray(sol["solve_s"])
        info["oracle_late"] = sol["late"]
        infos.append(info)
        pos.append({"uav_pos": np.asarray(state.uav_pos), "mu_pos": np.asarray(state.mu_pos)})
    stacked = {k: np.stack([i[k] for i in infos]) for k in infos[0]}
    traj = {k: np.concatenate([start[k], np.stack([p[k] for p in pos])]) for k in start}
    traj["target_pos"] = np.asarray(state.target_pos)
    return stacked, traj


def evaluate_oracle(
    params: EnvSpec,
    episodes: int,
    split: str = "test",
    base: str = "energy-min",
    polish: bool = POLISH,
) -> tuple[dict, dict]:
    """`evaluation.evaluate` for the oracle policy, every slot: (summary, first
    trajectory), on the same episodes of set `split` (`seeds`).

    The summary has `metrics.summarize`'s keys plus "oracle_solve_s_median".
    """
    keys = seeds.episode_keys(split, episodes)
    runs = [run_oracle_episode(k, params, base, polish) for k in keys]
    infos = {k: np.stack([r[0][k] for r in runs]) for k in runs[0][0]}
    summary = summarize(infos)
    summary["oracle_solve_s_median"] = float(np.median(infos["solve_s"]))
    return summary, runs[0][1]
