"""Optimisation reference ("oracle"): the least weighted energy of one slot's allocation.

Given the UAV positions, the association and the slot's fading, `solve_slot` chooses the
MUs' offloading and compression shares (rho, eta) and the edge-CPU requests of every UAV
so that the slot's weighted energy (37a) is least under the deadlines (37j). It returns
env actions, and its objective is the env's own (`env.slot_metrics` at those actions and
the same fading key), so it is an achievable value for that slot, not a model estimate.
docs/baselines.md, "Optimisation reference (oracle)", states what is fixed, what is
relaxed and how the solver works.

What the solver uses (all verified in `env.slot_metrics`):

* The uplink rate of an offloading MU depends on the transmit set (MUs with assoc > 0 and
  rho > 0), the association, the positions and the fading key, not on the values of rho
  or eta. With the association fixed and every associated MU given rho > 0, the rates are
  constants; the oracle reads them from `env.slot_metrics` (it sees the slot's fading:
  a reference, not a causal policy).
* The MU CPU frequency is the env's DVFS, f_k = min(f_max, D (rho eta J + (1 - rho) C)/T)
  (`compute.mu_frequency`); no action sets it, so the oracle does not either.
* The edge frequency of MU k is f_max r_k / max(1, sum_k r_k) for requests r. Any
  f >= 0 with sum_{k in K_m} f_k <= f_max is reachable (r = f / f_max), so the oracle
  chooses frequencies and returns r = f / f_max.
* Flight and radar energy do not depend on (rho, eta, r); the UAV accelerations come
  from outside (the base policy) and are passed through.

Per UAV the problem is then: minimise sum_k e_k(rho_k, eta_k) + omega kappa_2 f_k^2 L_k
subject to t_dc + t_off + L_k / f_k <= T_k, the MU's own work within T_k at f_max, and
sum_k f_k <= f_max, with L_k = rho D (C + eta J_m) the edge cycles. For given (rho, eta)
the least f_k that meets the deadline is optimal (energy grows with f), so f_k = L_k / b_k
with b_k = T_k - t_dc - t_off ("edge DVFS"). The solver:

1. evaluates every MU on a (rho, eta) grid (`RHO_GRID_N` x `ETA_GRID_N` points);
2. keeps as many MUs feasible as possible (sorting by least needed edge frequency, which
   maximises the count exactly for the grid); the rest are "late";
3. solves the coupling sum_k f_k <= cap by Lagrangian bisection on a price per Hz;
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

from uav_iscc import env
from uav_iscc.algos import heuristics
from uav_iscc.params import EnvParams

RHO_MIN: float = 1e-4  # least rho of an associated MU (rho = 0 would change the transmit set)
RHO_GRID_N: int = 100  # rho grid 0.01, 0.02, ..., 1
ETA_GRID_N: int = 51  # eta grid 0, 0.02, ..., 1
TIME_MARGIN: float = 1e-5  # relative time kept in hand for float32 rounding in the env
LATE_FLOOR: float = 0.01  # least share of f_max given to a late MU (keeps latency finite)
BISECTION_STEPS: int = 60
POLISH: bool = True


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
def _metrics(key: Array, state: env.EnvState, actions: env.Actions, params: EnvParams) -> dict:
    m = env.slot_metrics(key, state, actions, params)
    m.pop("_flight")
    return m


def effective_assoc(mu: env.MUAction, params: EnvParams) -> np.ndarray:
    """The association as the env resolves it, with rho = 0 MUs turned local: [K] in 0..M.

    An MU with assoc > 0 but rho = 0 sends nothing and computes everything locally, which
    is exactly assoc = 0; the per-UAV cap (`max_mus_per_uav`) is applied as in the env.
    """
    serving, offloads = env.association(mu, params)
    rho = np.asarray(mu.rho)
    active = np.asarray(offloads) & (rho > 0)
    return np.where(active, np.asarray(serving) + 1, 0).astype(np.int32)


def _as_assoc(assoc: Any, params: EnvParams) -> np.ndarray:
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
        self.D, self.C, self.J = col(t.bits), col(t.cycles_per_bit), col(t.compress_cycles)
        self.beta, self.T = col(t.ratio), col(t.deadline)
        self.Jm = np.asarray(state.uav_decompress_cycles, np.float64)[serving[idx]][:, None]
        self.R = np.asarray(rate, np.float64)[idx][:, None]
        self.f_mu = float(p.mu_cpu_max_hz)
        self.f_uav = float(p.uav_cpu_max_hz)
        self.k1, self.k2 = float(p.kappa_mu), float(p.kappa_uav)
        self.P, self.omega = float(p.mu_power_w), float(p.omega)

    def take(self, i: int) -> _MU:
        out = object.__new__(_MU)
        out.__dict__ = {
            k: (v[i : i + 1] if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()
        }
        return out


def _model(u: _MU, rho: np.ndarray, eta: np.ndarray) -> dict[str, np.ndarray]:
    """The env's equations (19)-(30) for the MU side, the edge load and the edge budget.

    Mirrors `compute` and `energy` (float64). budget = T (1 - TIME_MARGIN) - t_dc - t_off
    is the time left for the edge work; the edge DVFS frequency is load / budget.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        work = u.D * (rho * eta * u.J + (1.0 - rho) * u.C)  # MU cycles
        f = np.minimum(u.f_mu, work / u.T)
        t_mu = np.where(work > 0, work / np.where(f > 0, f, 1.0), 0.0)  # t_dc + t_loc
        t_dc = np.where(work > 0, rho * eta * u.D * u.J / np.where(f > 0, f, 1.0), 0.0)
        tau = rho * (eta * u.beta + 1.0 - eta)
        t_off = np.where(u.R > 0, tau * u.D / np.where(u.R > 0, u.R, 1.0), np.inf)
        e_mu = u.k1 * work * f**2 + u.P * t_off
        load = rho * u.D * (u.C + eta * u.Jm)
        budget = u.T * (1.0 - TIME_MARGIN) - t_dc - t_off
        mu_ok = work <= u.f_mu * u.T  # DVFS not capped: t_dc + t_loc = T (else > T)
        fe = np.where(budget > 0, load / np.where(budget > 0, budget, 1.0), np.inf)
        ok = mu_ok & (budget > 0) & (fe <= u.f_uav)
        cost = e_mu + u.omega * u.k2 * fe**2 * load
    return {
        "work": work,
        "t_mu": t_mu,
        "t_dc": t_dc,
        "t_off": t_off,
        "e_mu": e_mu,
        "load": load,
        "budget": budget,
        "fe": fe,
        "ok": ok,
        "cost": np.where(ok, cost, np.inf),
    }


def _latency(m: dict[str, np.ndarray], f_edge: np.ndarray | float, u: _MU) -> np.ndarray:
    """Eq. (24) with the edge work at f_edge: t_dc + max(t_loc, t_off + load / f_edge)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        edge = m["t_off"] + np.where(m["load"] > 0, m["load"] / f_edge, 0.0)
    t_loc = m["t_mu"] - m["t_dc"]
    return m["t_dc"] + np.maximum(t_loc, edge)


@functools.cache
def _grid() -> tuple[np.ndarray, np.ndarray]:
    rho = np.linspace(0.0, 1.0, RHO_GRID_N + 1)[1:]
    eta = np.linspace(0.0, 1.0, ETA_GRID_N)
    r, e = np.meshgrid(rho, eta, indexing="ij")
    return r.reshape(1, -1), e.reshape(1, -1)


# --------------------------------------------------------------------------- per-UAV solver


def _dual(cost: np.ndarray, fe: np.ndarray, cap: float) -> tuple[np.ndarray, float]:
    """argmin_g cost + lam fe per MU (rows), least lam >= 0 with sum fe <= cap."""

    def pick(lam: float) -> np.ndarray:
        return np.argmin(cost + lam * np.where(np.isfinite(fe), fe, 0.0), axis=1)

    rows = np.arange(cost.shape[0])
    total = lambda g: float(np.sum(fe[rows, g]))  # noqa: E731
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


def _polish(u: _MU, rho: np.ndarray, eta: np.ndarray, cap: float) -> tuple[np.ndarray, ...] | None:
    """SLSQP in (rho, eta, f / f_max) from a feasible start; None if it fails to improve.

    Derivatives: analytic in f and in the linear terms (edge load, MU cycles), central
    differences of the model for the MU energy and the edge budget (one vectorised model
    call per Jacobian). MUs that start on the full-offload corner (rho = 1, eta = 0), where
    t_dc jumps from 0 to T, keep eta = 0 (the edge along which the model is smooth).
    """
    n = rho.shape[0]
    m0 = _model(u, rho[:, None], eta[:, None])
    c0 = float(np.sum(m0["cost"]))
    scale = max(c0, 1e-12)
    corner = (rho >= 1.0) & (eta <= 0.0)
    T, D, f_max = u.T[:, 0], u.D[:, 0], u.f_uav
    w = u.omega * u.k2 * f_max**2 / scale  # objective weight of phi^2 load
    h = 1e-6

    def evaluate(x: np.ndarray) -> dict[str, np.ndarray]:
        r, e, phi = x[:n], x[n : 2 * n], x[2 * n :]
        rp, rm = np.minimum(r + h, 1.0), np.maximum(r - h, RHO_MIN)
        ep, em = np.minimum(e + h, 1.0), np.maximum(e - h, 0.0)
        cols_r = np.stack([r, rp, rm, r, r], axis=1)
        cols_e = np.stack([e, e, e, ep, em], axis=1)
        m = _model(u, cols_r, cols_e)
        d_r = lambda q: (q[:, 1] - q[:, 2]) / (rp - rm)  # noqa: E731
        d_e = lambda q: np.where(corner, 0.0, (q[:, 3] - q[:, 4]) / np.maximum(ep - em, 1e-30))  # noqa: E731
        load = m["load"][:, 0]
        dload_r, dload_e = D * (u.C[:, 0] + e * u.Jm[:, 0]), r * D * u.Jm[:, 0]
        budget = m["budget"][:, 0]
        obj = float(np.sum(m["e_mu"][:, 0])) / scale + float(np.sum(w * phi**2 * load))
        g_obj = np.concatenate(
            [
                d_r(m["e_mu"]) / scale + w * phi**2 * dload_r,
                d_e(m["e_mu"]) / scale + w * phi**2 * dload_e,
                2.0 * w * phi * load,
            ]
        )
        deadline = (phi * f_max * budget - load) / (f_max * T)
        mu_side = 1.0 - m["work"][:, 0] / (u.f_mu * T)
        coupling = (cap - f_max * np.sum(phi)) / f_max
        con = np.concatenate([deadline, mu_side, [coupling]])
        J = np.zeros((2 * n + 1, 3 * n))
        i = np.arange(n)
        J[i, i] = (phi * f_max * d_r(m["budget"]) - dload_r) / (f_max * T)
        J[i, n + i] = np.where(
            corner, 0.0, (phi * f_max * d_e(m["budget"]) - dload_e) / (f_max * T)
        )
        J[i, 2 * n + i] = budget / T
        J[n + i, i] = -D * (e * u.J[:, 0] - u.C[:, 0]) / (u.f_mu * T)
        J[n + i, n + i] = np.where(corner, 0.0, -D * r * u.J[:, 0] / (u.f_mu * T))
        J[2 * n, 2 * n :] = -1.0
        return {"obj": obj, "g_obj": g_obj, "con": con, "J": J}

    cache: dict[bytes, dict[str, np.ndarray]] = {}

    def get(x: np.ndarray) -> dict[str, np.ndarray]:
        k = x.tobytes()
        if k not in cache:
            cache.clear()
            with np.errstate(all="ignore"):
                cache[k] = evaluate(x)
        return cache[k]

    phi0 = np.where(m0["ok"][:, 0], m0["fe"][:, 0], 0.0) / f_max
    x0 = np.concatenate([rho, eta, phi0])
    bounds = (
        [(RHO_MIN, 1.0)] * n
        + [(0.0, 0.0) if c else (0.0, 1.0) for c in corner]
        + [(0.0, min(1.0, cap / f_max))] * n
    )
    try:
        with _one_blas_thread():
            res = optimize.minimize(
                lambda x: get(x)["obj"],
                x0,
                jac=lambda x: get(x)["g_obj"],
                method="SLSQP",
                bounds=bounds,
                constraints=[
                    {"type": "ineq", "fun": lambda x: get(x)["con"], "jac": lambda x: get(x)["J"]}
                ],
                options={"maxiter": 100, "ftol": 1e-10},
            )
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(res.x)):
        return None
    r, e, _ = np.split(np.clip(res.x, [b[0] for b in bounds], [b[1] for b in bounds]), 3)
    m = _model(u, r[:, None], e[:, None])
    if not np.all(m["ok"]) or np.sum(m["fe"]) > cap * (1.0 + 1e-9):
        return None
    if float(np.sum(m["cost"])) >= c0:
        return None
    return r, e


def _solve_uav(u: _MU, polish: bool) -> dict[str, Any]:
    """Allocation for one UAV's n offloading MUs: rho, eta, f [n], late [n] bool."""
    n = u.D.shape[0]
    rg, eg = _grid()
    m = _model(u, rg, eg)  # [n, G]
    f_max = u.f_uav
    feasible_any = np.any(m["ok"], axis=1)
    need = np.where(feasible_any, np.min(np.where(m["ok"], m["fe"], np.inf), axis=1), np.inf)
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
        g, lam = _dual(m["cost"][idx], m["fe"][idx], cap)
        rho[idx], eta[idx] = rg[0, g], eg[0, g]
        if polish:
            sub = _MU.__new__(_MU)
            sub.__dict__ = {
                k: (v[idx] if isinstance(v, np.ndarray) else v) for k, v in u.__dict__.items()
            }
            better = _polish(sub, rho[idx], eta[idx], cap)
            if better is not None:
                rho[idx], eta[idx] = better
                polished = True
        mi = _model(u, rho[:, None], eta[:, None])
        f[idx] = mi["fe"][idx, 0]
    if late.any():
        share = max(f_max - float(np.sum(f)), 0.0) / late.sum()
        for i in np.flatnonzero(late):
            ui = u.take(i)
            mi = _model(ui, rg, eg)
            lat = _latency(mi, share, ui)[0]
            e = mi["e_mu"][0] + ui.omega * ui.k2 * share**2 * mi["load"][0]
            g = np.lexsort((e, lat))[0]
            rho[i], eta[i], f[i] = rg[0, g], eg[0, g], share
    return {"rho": rho, "eta": eta, "f": f, "late": late, "lam": lam, "polished": polished}


# --------------------------------------------------------------------------- public API


def solve_slot(
    state: env.EnvState,
    assoc: Any,
    params: EnvParams,
    key: Array,
    accel: Array | None = None,
    *,
    polish: bool = POLISH,
) -> tuple[env.MUAction, Array, dict[str, Any]]:
    """Least weighted energy allocation of one slot for a fixed association.

    state: the slot's state (positions, tasks); assoc: [K] ints in 0..M (0 = local) or an
    `MUAction` (its rho = 0 MUs count as local, see `effective_assoc`); key: the key that
    `env.slot_metrics` gets in this slot (in `env.step_env`: the first of
    `jax.random.split(k_env, 3)`); accel: the UAV accelerations [M, 2] (zeros if None),
    only for the flight energy of the reported objective.

    Returns (mu_action, cpu [M, K], info) with info["objective"] the env's objective of
    the slot at these actions, info["metrics"] all of `env.slot_metrics` (numpy),
    info["late"] [K] the MUs the solver could not fit on time, info["lam"] [M] the
    CPU price of each UAV, info["solve_s"] the wall time.
    """
    t0 = time.perf_counter()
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
    """The fading key `env.step_env(k_env, ...)` hands to `env.slot_metrics`."""
    return jax.random.split(k_env, 3)[0]


@functools.partial(jax.jit, static_argnums=2)
def _base_actions(k: Array, state: env.EnvState, policy: heuristics.Policy, params: EnvParams):
    k_mu, k_uav, k_env = jax.random.split(k, 3)
    mu = policy.mu(k_mu, state, params)
    uav = policy.uav(k_uav, state, mu, params)
    return mu, uav, k_env


@jax.jit
def _step(k_env: Array, state: env.EnvState, actions: env.Actions, params: EnvParams):
    _, nxt, _, _, info = env.step_env(k_env, state, actions, params)
    return nxt, info


_reset = jax.jit(env.reset)


def oracle_policy(base: str = "energy-min") -> heuristics.Policy:
    """The base heuristic whose association and UAV motion the oracle keeps."""
    return heuristics.get(base)


def run_episode(
    key: Array, params: EnvParams, base: str = "energy-min", polish: bool = POLISH
) -> tuple[dict, dict]:
    """One episode of the oracle policy, host-side, slot by slot; like
    `evaluation.run_episode` (same keys): association and UAV accelerations from `base`,
    (rho, eta, CPU) from `solve_slot` with the slot's fading key. Returns (infos, traj)
    with numpy arrays and a leading time axis; infos also hold "solve_s" [T] and
    "oracle_late" [T, K] (the MUs `solve_slot` could not fit on time)."""
    policy = oracle_policy(base)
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


def evaluate(
    params: EnvParams, episodes: int, seed: int, base: str = "energy-min", polish: bool = POLISH
) -> tuple[dict, dict]:
    """`evaluation.evaluate` for the oracle policy: (summary, first trajectory), same seeds.

    The summary has `evaluation.summarize`'s keys plus "oracle_solve_s_median".
    """
    from uav_iscc import evaluation

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    runs = [run_episode(k, params, base, polish) for k in keys]
    infos = {k: np.stack([r[0][k] for r in runs]) for k in runs[0][0]}
    summary = evaluation.summarize(infos, params)
    summary["oracle_solve_s_median"] = float(np.median(infos["solve_s"]))
    return summary, runs[0][1]
