"""Hand-written reference policies with full state access (centralised rules).

A policy is a pair of pure functions for the two phases of a slot:
`mu(key, state, params) -> MUAction` and `uav(key, state, mu_action, params) -> UAVAction`.

Besides `greedy` and `random`, this module holds the paper's heuristic benchmarks of
Sec. IV ("Energy Minimization", "Without Computation", "Accuracy Maximization") and two
diagnostic bounds (`local-only`, `nearest-offload`); docs/baselines.md defines each one.
Some schemes need an environment setting that no action controls (the radar power of
accuracy maximisation): `POLICY_PARAMS` / `policy_params` give the params to evaluate
them with.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc import env
from uav_iscc.params import EnvParams
from uav_iscc.physics import channel, comm, compute, energy, kinematics, radar
from uav_iscc.physics.compute import Task
from uav_iscc.physics.linalg import abs2, inverse_quadratic_form, outer, scale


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


def even_shares(state: env.EnvState, mu: env.MUAction, params: EnvParams) -> Array:
    """CPU requests 1/|K_m| for each of UAV m's associated MUs: [M, K]."""
    serving, offloads = env.association(mu, params)
    alpha = env.membership(serving, offloads, params)
    return alpha / jnp.maximum(jnp.sum(alpha, axis=1, keepdims=True), 1.0)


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


# --------------------------------------------------------------------------- energy-min

# Candidate grid of the energy-minimisation MU rule (local is a separate candidate).
RHO_GRID: tuple[float, ...] = tuple(i / 20 for i in range(1, 21))  # 0.05, 0.10, ..., 1
ETA_GRID: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
# SINR margin of the rate proxy (see `UplinkModel`), calibrated on the default scenario.
RATE_MARGIN_DB: float = 3.0
# Gauss-Seidel best-response sweeps over the MUs (each MU re-chooses given the others).
SWEEPS: int = 2
# Phase-2 grids: UAV edge finish time tau (s) and price on edge load lam (J/cycle).
TAU_GRID: tuple[float, ...] = tuple(0.05 * i for i in range(1, 20))  # 0.05, ..., 0.95
PRICE_GRID: tuple[float, ...] = (0.0, *(10.0 ** (-11 + 0.3 * i) for i in range(11)))
_DEADLINE_TOL = 1e-6  # the env's latency tolerance (info["latency_violation"])


class UplinkModel(NamedTuple):
    """Deterministic expected-channel uplink model of one slot, in noise units.

    MU i served by UAV s sends along its LOS transmit steering vector v = a_T/sqrt(W_T).
    At UAV j its stream has the expected covariance
    P rho/d^2 (c_los^2 |a_T,ij^H v|^2 a_R a_R^H + c_nlos^2 I), with c_los^2 = e/(e+1)
    (the NLOS part H~ v is CN(0, I)); its useful signal at its own UAV is the LOS vector
    sqrt(P rho/d^2) c_los sqrt(W_T) a_R.
    """

    cov: Array  # [K, M (serving s), M (receiver j), W_R, W_R]
    signal: Array  # [K, M, W_R]
    strength: Array  # [K, M] path gain, the SIC order (strongest decoded first)
    base: Array  # [M, W_R, W_R] noise (identity) plus the radar signals at each UAV


def uplink_model(state: env.EnvState, params: EnvParams) -> UplinkModel:
    """The slot's `UplinkModel`, with the radar at the env's power rule (`radar.radar_power`)."""
    WR, WT = params.uav_antennas, params.mu_antennas
    eps = params.rician_k
    c_los2, c_nlos2 = eps / (eps + 1.0), 1.0 / (eps + 1.0)
    d2, u_uav, u_mu = channel.mu_uav_geometry(state.mu_pos, state.uav_pos, params)
    snr = params.mu_power_w * channel.path_gain(d2, params) / params.noise_w  # [K, M]
    a_r = channel.steering_vector(u_uav, WR)  # [K, M, WR]
    a_t = channel.steering_vector(u_mu, WT)  # [K, M, WT]
    cross = abs2(jnp.sum(jnp.conj(a_t)[:, None, :, :] * a_t[:, :, None, :], axis=-1)) / WT
    los = outer(a_r, a_r)[:, None]  # [K, 1, M, WR, WR]
    cov = scale(los, (c_los2 * cross * snr[:, None, :])[..., None, None])
    cov = cov + (c_nlos2 * snr)[:, None, :, None, None] * jnp.eye(WR)
    signal = scale(a_r, jnp.sqrt(snr * c_los2 * WT)[..., None])

    echo = radar.echo_signature(state.uav_pos, state.target_pos, params)
    beams = radar.beam_direction(state.uav_pos, state.target_pos, params)
    clutter = radar.clutter_signatures(state.uav_pos, beams, params)
    p_rad = radar.radar_power(echo, clutter, params)
    radar_cov = radar.covariance(radar.received_radar_signals(p_rad, echo, clutter))
    base = radar_cov / params.noise_w + jnp.eye(WR)
    return UplinkModel(cov, signal, snr, base)


def estimated_rates(
    k: Array,
    model: UplinkModel,
    assoc: Array,
    transmits: Array,
    params: EnvParams,
    margin_db: float = RATE_MARGIN_DB,
) -> Array:
    """Expected-SINR rate proxy of MU k at every UAV given the others' choices: [M] bit/s.

    SINR_{k,m} = s^H N^{-1} s (MMSE) with N the noise, the radar signals at UAV m, and the
    expected covariances of every other transmitting MU, except the MUs of UAV m that are
    decoded before k (stronger path gain). R = B log2(1 + SINR / margin).
    """
    K, M = params.num_mus, params.num_uavs
    serving = jnp.clip(assoc - 1, 0, M - 1)
    c = model.cov[jnp.arange(K), serving]  # [K, M (receiver), W, W]
    stronger = model.strength > model.strength[k][None, :]  # [K, M]
    decoded_first = (serving[:, None] == jnp.arange(M)[None, :]) & stronger
    w = (transmits & (jnp.arange(K) != k))[:, None] & ~decoded_first  # [K, M]
    N = model.base + jnp.sum(scale(c, w.astype(jnp.float32)[..., None, None]), axis=0)
    sinr = inverse_quadratic_form(N, model.signal[k])
    return comm.shannon_rate(sinr * 10.0 ** (-margin_db / 10.0), params)


def _option_grid() -> tuple[Array, Array]:
    """rho and eta of the C = 1 + R E options: option 0 is local, then the (rho, eta) grid."""
    R, E = len(RHO_GRID), len(ETA_GRID)
    rho = jnp.concatenate([jnp.zeros(1), jnp.repeat(jnp.asarray(RHO_GRID), E)])
    eta = jnp.concatenate([jnp.zeros(1), jnp.tile(jnp.asarray(ETA_GRID), R)])
    return rho, eta


class _Options(NamedTuple):
    """An MU's options (all [..., C]): its energy and the times that fix its latency."""

    e_mu: Array  # e_loc + e_dc + e_off, eqs. (25)-(28)
    load: Array  # edge cycles rho D (C + eta J_m); 0 for local
    t_dc: Array  # eq. (20)
    t_loc: Array  # eq. (19)
    t_off: Array  # eq. (21), at the rate proxy

    def latency(self, t_edge: Array) -> Array:
        """Eq. (24) when the UAV finishes this MU's edge work t_edge after the slot start."""
        edge = jnp.where(self.load > 0, self.t_off + t_edge, 0.0)
        return self.t_dc + jnp.maximum(self.t_loc, edge)


def _options(task: Task, j_m: Array, rate: Array, params: EnvParams) -> _Options:
    """Every option of the grid under the env's DVFS rule (`compute.mu_frequency`).

    task fields, j_m and rate broadcast against the option axis (last, length C).
    """
    rho, eta = _option_grid()
    f_mu = compute.mu_frequency(task, rho, eta, params)
    t_loc = compute.local_latency(task, rho, f_mu)
    t_dc = compute.compression_latency(task, rho, eta, f_mu)
    t_off = compute.offload_latency(task, rho, eta, rate)
    e_mu = (
        energy.local_energy(task, rho, f_mu, params)
        + energy.compression_energy(task, rho, eta, f_mu, params)
        + energy.transmit_energy(t_off, params)
    )
    load = rho * task.bits * (task.cycles_per_bit + eta * j_m)
    return _Options(*jnp.broadcast_arrays(e_mu, load, t_dc, t_loc, t_off))


def _edge_energy(cubes_g: Array, total_g: Array, params: EnvParams) -> Array:
    """A UAV's edge energy (29)-(30) under the proportional split: kappa_2 f_max^2 sum w^3/W^2.

    Loads in gigacycles (sum of cubes, total), which keeps w^3 well inside float32.
    """
    k = params.kappa_uav * params.uav_cpu_max_hz**2 * 1e9
    return jnp.where(total_g > 0, k * cubes_g / jnp.maximum(total_g, 1e-12) ** 2, 0.0)


class _Choice(NamedTuple):
    """Energy-min's per-MU decision during the sweeps (all [K])."""

    assoc: Array  # 0 = local, m = UAV m - 1
    option: Array  # index into `_option_grid`
    load: Array  # edge cycles it puts on its UAV
    budget: Array  # edge-time budget T - t_dc - t_off (inf when nothing is offloaded)


def _best_response(
    k: Array, state: env.EnvState, rates: Array, choice: _Choice, params: EnvParams
) -> _Choice:
    """MU k's least-cost feasible (UAV m, option) given the others' choices (phase 1).

    Edge model: the proportional split of `demand_shares`, under which UAV m with total
    load W finishes every MU's edge work W / f_max after the slot start. Cost:
    e_k + omega (change of UAV m's edge energy caused by k's load). Feasible: k's latency
    <= T_k, and the other MUs of m keep theirs (W / f_max <= their budgets). If nothing
    is feasible, the least latency.
    """
    M, C = params.num_uavs, len(RHO_GRID) * len(ETA_GRID) + 1
    task_k = Task(*(x[k] for x in state.task))
    deadline = task_k.deadline * (1.0 + _DEADLINE_TOL)
    o = _options(task_k, state.uav_decompress_cycles[:, None], rates[:, None], params)  # [M, C]

    others = jnp.arange(params.num_mus) != k
    on_m = (choice.assoc[None, :] == jnp.arange(1, M + 1)[:, None]) & others[None, :]
    lg = jnp.where(on_m, choice.load[None, :] / 1e9, 0.0)  # [M, K]
    L, S = jnp.sum(lg, axis=1), jnp.sum(lg**3, axis=1)
    B = jnp.min(jnp.where(on_m, choice.budget[None, :], jnp.inf), axis=1)

    w = o.load / 1e9
    W = L[:, None] + w
    t_edge = W * 1e9 / params.uav_cpu_max_hz
    latency = o.latency(t_edge)
    caused = _edge_energy(S[:, None] + w**3, W, params) - _edge_energy(S, L, params)[:, None]
    cost = o.e_mu + params.omega * jnp.where(w > 0, caused, 0.0)
    ok = (latency <= deadline) & ((w == 0) | (t_edge <= B[:, None] * (1.0 + _DEADLINE_TOL)))
    ok, cost, latency = ok.reshape(-1), cost.reshape(-1), latency.reshape(-1)
    best = jnp.where(jnp.any(ok), jnp.argmin(jnp.where(ok, cost, jnp.inf)), jnp.argmin(latency))
    m, c = best // C, best % C
    load = o.load[m, c]
    budget = jnp.where(load > 0, task_k.deadline - o.t_dc[m, c] - o.t_off[m, c], jnp.inf)
    return _Choice(
        choice.assoc.at[k].set(jnp.where(load > 0, m + 1, 0)),
        choice.option.at[k].set(c),
        choice.load.at[k].set(load),
        choice.budget.at[k].set(budget),
    )


def _reallocate(
    state: env.EnvState, assoc: Array, option: Array, rates: Array, params: EnvParams
) -> Array:
    """Phase 2: per UAV, re-pick its MUs' options jointly; returns the option index [K].

    For each edge finish time tau (`TAU_GRID`) and load price lam (`PRICE_GRID`), every MU
    of UAV m takes its option of least e_k + omega kappa_2 w^3/tau^2 + lam w that meets
    its deadline with the edge done at tau (else its least latency, a violation); the
    pair is admissible if the UAV's load fits, sum w <= f_max tau. The UAV keeps the
    admissible pair of fewest violations, then least estimated cost (MU energy plus
    omega times its exact proportional-split edge energy), unless the phase-1 options
    score better. MUs that chose local in phase 1 stay local.
    """
    K, M = params.num_mus, params.num_uavs
    f_max, BIG = params.uav_cpu_max_hz, 1e4
    own = jnp.clip(assoc - 1, 0, M - 1)
    task = Task(*(x[:, None] for x in state.task))
    deadline = task.deadline * (1.0 + _DEADLINE_TOL)  # [K, 1]
    o = _options(task, state.uav_decompress_cycles[own][:, None], rates[:, None], params)
    A = (assoc[None, :] == jnp.arange(1, M + 1)[:, None]).astype(jnp.float32)  # [M, K]

    def uav_score(e: Array, w: Array, viol: Array) -> Array:  # [..., K] -> [..., M]
        wg = w / 1e9
        cubes, total = jnp.einsum("...k,mk->...m", wg**3, A), jnp.einsum("...k,mk->...m", wg, A)
        cost = jnp.einsum("...k,mk->...m", e, A) + params.omega * _edge_energy(cubes, total, params)
        return jnp.einsum("...k,mk->...m", viol.astype(jnp.float32), A) * BIG + cost

    # Phase-1 options, scored with the same model.
    take = lambda x, i: jnp.take_along_axis(x, i[..., None], axis=-1)[..., 0]  # noqa: E731
    w1 = take(o.load, option)
    t_edge1 = (A @ w1)[own] / f_max
    viol1 = take(o.latency(t_edge1[:, None]), option) > deadline[:, 0]
    score1 = uav_score(take(o.e_mu, option), w1, viol1)  # [M]

    # Joint re-pick over (tau, lam): [Tn, Ln, K, C].
    tau = jnp.asarray(TAU_GRID)[:, None, None, None]
    lam = jnp.asarray(PRICE_GRID)[None, :, None, None]
    allowed = (o.t_dc + o.t_loc <= deadline) & (
        (o.load == 0) | (o.t_dc + o.t_off + tau <= deadline)
    )
    score = o.e_mu + params.omega * params.kappa_uav * o.load**3 / tau**2 + lam * o.load
    any_ok = jnp.any(allowed, axis=-1)
    pick = jnp.where(
        any_ok,
        jnp.argmin(jnp.where(allowed, score, jnp.inf), axis=-1),
        jnp.argmin(o.latency(tau), axis=-1),
    )  # [Tn, Ln, K]
    w2 = take(jnp.broadcast_to(o.load, allowed.shape), pick)
    fits = jnp.einsum("tlk,mk->tlm", w2, A) <= f_max * tau[..., 0] * (1.0 + _DEADLINE_TOL)
    score2 = jnp.where(
        fits, uav_score(take(jnp.broadcast_to(o.e_mu, allowed.shape), pick), w2, ~any_ok), jnp.inf
    )
    score2 = score2.reshape(-1, M)
    best = jnp.argmin(score2, axis=0)  # [M]
    use2 = jnp.min(score2, axis=0) < score1
    option2 = pick.reshape(-1, K)[best[own], jnp.arange(K)]
    return jnp.where((assoc > 0) & use2[own], option2, option)


def _energy_min_mu(key: Array, state: env.EnvState, params: EnvParams) -> env.MUAction:
    """Least weighted energy e_k + omega * (caused edge energy) that meets the deadline.

    Phase 1, association: `SWEEPS` Gauss-Seidel passes over the MUs in index order from
    all-local, each MU taking its `_best_response` to the others' current choices, with
    rates from `estimated_rates`. Phase 2: `_reallocate` re-picks (rho, eta) per UAV.
    """
    K = params.num_mus
    model = uplink_model(state, params)

    def rates_given(choice: _Choice) -> Callable[[Array], Array]:
        tx = choice.load > 0
        return lambda k: estimated_rates(k, model, choice.assoc, tx, params)

    def step(choice: _Choice, k: Array) -> tuple[_Choice, None]:
        return _best_response(k, state, rates_given(choice)(k), choice, params), None

    zeros = jnp.zeros(K)
    start = _Choice(jnp.zeros(K, jnp.int32), jnp.zeros(K, jnp.int32), zeros, jnp.full(K, jnp.inf))
    final, _ = jax.lax.scan(step, start, jnp.tile(jnp.arange(K), SWEEPS))
    rates = jax.vmap(rates_given(final))(jnp.arange(K))  # [K, M]
    own_rate = rates[jnp.arange(K), jnp.clip(final.assoc - 1, 0, params.num_uavs - 1)]
    option = _reallocate(state, final.assoc, final.option, own_rate, params)
    rho, eta = _option_grid()
    rho, eta = rho[option], eta[option]
    return env.MUAction(jnp.where(rho > 0, final.assoc, 0), rho, eta)


# --------------------------------------------------------------------------- other schemes


def _local_mu(key: Array, state: env.EnvState, params: EnvParams) -> env.MUAction:
    """Every MU computes locally: assoc 0, rho 0, eta 0."""
    return env.idle_mu_action(params)


def _full_offload_nearest_mu(key: Array, state: env.EnvState, params: EnvParams) -> env.MUAction:
    """Full offload without compression (rho = 1, eta = 0) to the nearest UAV."""
    K = params.num_mus
    return env.MUAction(nearest_uav(state) + 1, jnp.ones(K), jnp.zeros(K))


def _target_idle_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvParams
) -> env.UAVAction:
    """Fly to the sensing target and hold there; no edge CPU at all."""
    cpu = jnp.zeros((params.num_uavs, params.num_mus))
    return env.UAVAction(_seek(state, state.target_pos, params), cpu)


def _target_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvParams
) -> env.UAVAction:
    """Fly to the sensing target and hold there; CPU in proportion to demand."""
    return env.UAVAction(_seek(state, state.target_pos, params), demand_shares(state, mu, params))


def _hover_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvParams
) -> env.UAVAction:
    """Brake to a stop where the UAV is and hover; no edge CPU."""
    cpu = jnp.zeros((params.num_uavs, params.num_mus))
    return env.UAVAction(_seek(state, state.uav_pos, params), cpu)


def _centroid_even_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvParams
) -> env.UAVAction:
    """Fly to the served MUs' centroid; split the CPU evenly among them."""
    goal = served_centroid(state, mu, params)
    return env.UAVAction(_seek(state, goal, params), even_shares(state, mu, params))


POLICIES: dict[str, Policy] = {
    # Nearest UAV, partial offload sized to the local deadline, UAVs to their MUs' centroid.
    "greedy": Policy(_nearest_mu, _centroid_uav),
    "random": Policy(_random_mu, _random_uav),
    # Paper, Sec. IV "Energy Minimization": least-energy feasible choices, greedily.
    "energy-min": Policy(_energy_min_mu, _centroid_uav),
    # Paper, Sec. IV "Without Computation": UAVs sense (and relay), never compute.
    "no-computation": Policy(_local_mu, _target_idle_uav),
    # Paper, Sec. IV "Accuracy Maximization": at the targets, full radar power
    # (evaluate with POLICY_PARAMS["accuracy-max"]), MUs offload as energy-min.
    "accuracy-max": Policy(_energy_min_mu, _target_uav),
    # Diagnostic bounds: everything local (UAVs hover); everything offloaded to the nearest.
    "local-only": Policy(_local_mu, _hover_uav),
    "nearest-offload": Policy(_full_offload_nearest_mu, _centroid_even_uav),
}


def accuracy_max_params(params: EnvParams) -> EnvParams:
    """Accuracy maximisation's environment: radar always at P_rad^max."""
    return params.replace(radar_full_power=True)


def _identity(params: EnvParams) -> EnvParams:
    return params


# Params transform each scheme must be evaluated with (identity unless listed).
POLICY_PARAMS: dict[str, Callable[[EnvParams], EnvParams]] = {
    name: _identity for name in POLICIES
} | {"accuracy-max": accuracy_max_params}


def policy_params(name: str, params: EnvParams) -> EnvParams:
    """The params to evaluate policy `name` with: `POLICY_PARAMS[name](params)`."""
    get(name)
    return POLICY_PARAMS.get(name, _identity)(params)


def get(name: str) -> Policy:
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; allowed: {', '.join(POLICIES)}")
    return POLICIES[name]
