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

from uav_iscc import env, mdp, slot
from uav_iscc.algos.policy import Policy
from uav_iscc.design import EnvSpec
from uav_iscc.physics import compute, energy, kinematics, uplink
from uav_iscc.physics.compute import Task
from uav_iscc.runtime import traced_once


def nearest_uav(state: env.EnvState) -> Array:
    """Index of the horizontally nearest UAV of each MU: [K]."""
    d = jnp.linalg.norm(state.mu_pos[:, None, :] - state.uav_pos[None, :, :], axis=-1)
    return jnp.argmin(d, axis=1)


def _seek(state: env.EnvState, goal: Array, params: EnvSpec, gain: float = 0.2) -> Array:
    """PD acceleration towards goal [M, 2], braking so the UAV stops there."""
    return kinematics.clip_norm(
        gain * (goal - state.uav_pos) - 2.0 * jnp.sqrt(gain) * state.uav_vel, params.a_max_mps2
    )


def served_centroid(state: env.EnvState, mu: env.MUAction, params: EnvSpec) -> Array:
    """Centroid of each UAV's associated MUs, or the UAV's own position if it has none."""
    serving, offloads = slot.association(mu, params)
    alpha = slot.membership(serving, offloads, params)
    n = jnp.sum(alpha, axis=1, keepdims=True)
    c = (alpha @ state.mu_pos) / jnp.maximum(n, 1.0)
    return jnp.where(n > 0, c, state.uav_pos)


def demand_shares(state: env.EnvState, mu: env.MUAction, params: EnvSpec) -> Array:
    """CPU requests proportional to each served MU's edge cycles rho D (C + eta J_m): [M, K]."""
    serving, offloads = slot.association(mu, params)
    alpha = slot.membership(serving, offloads, params)
    t = state.task
    cycles = compute.edge_cycles(t, mu.rho, mu.eta, state.uav_decompress_cycles[serving])
    w = alpha * cycles[None, :]
    return w / jnp.maximum(jnp.sum(w, axis=1, keepdims=True), 1e-9)


def even_shares(state: env.EnvState, mu: env.MUAction, params: EnvSpec) -> Array:
    """CPU requests 1/|K_m| for each of UAV m's associated MUs: [M, K]."""
    serving, offloads = slot.association(mu, params)
    alpha = slot.membership(serving, offloads, params)
    return alpha / jnp.maximum(jnp.sum(alpha, axis=1, keepdims=True), 1.0)


def cpu_action(shares: Array, params: EnvSpec) -> Array:
    """A scheme's UAV CPU action [M, K] from its requests `shares` (units of f_m^max).

    Under `cpu_shares = "request"` the requests are the action. Under "least_energy" the
    action r raises each MU's least-energy edge frequency by (1 + r) (`slot._edge_frequencies`);
    a scheme that only knows requests asks for nothing more, r = 0, so that it runs under
    the same rule as a learner of that environment.
    """
    return shares if params.design.cpu_shares == "request" else jnp.zeros_like(shares)


def _nearest_mu(key: Array, state: env.EnvState, params: EnvSpec) -> env.MUAction:
    """Offload to the nearest UAV just enough that the local share meets the deadline."""
    t = state.task
    local_cap = params.mu_cpu_max_hz * t.deadline * 0.5 / (t.bits * t.cycles_per_bit)
    rho = jnp.clip(1.0 - local_cap, 0.0, 1.0)
    zero = jnp.zeros(params.num_mus)
    return env.MUAction(nearest_uav(state) + 1, rho, zero)


def _centroid_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvSpec
) -> env.UAVAction:
    goal = served_centroid(state, mu, params)
    return env.UAVAction(
        _seek(state, goal, params), cpu_action(demand_shares(state, mu, params), params)
    )


def _random_mu(key: Array, state: env.EnvState, params: EnvSpec) -> env.MUAction:
    return mdp.random_actions(key, params).mu


def _random_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvSpec
) -> env.UAVAction:
    return mdp.random_actions(jax.random.fold_in(key, 1), params).uav


# --------------------------------------------------------------------------- energy-min

# Option grid of the energy-minimisation MU rule: local, or (rho, eta) on this grid.
RHO_GRID: tuple[float, ...] = tuple(i / 20 for i in range(1, 21))  # 0.05, 0.10, ..., 1
ETA_GRID: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
# SINR margin of the rate proxy (`estimated_rates`). The proxy is median-unbiased on the
# default scenario (actual/proxy SINR: median +0.3 dB, 10 % quantile -1.1 dB), so the
# energies use it as is and the deadlines are guarded by time slack instead.
RATE_MARGIN_DB: float = 0.0
# Time the edge plan keeps in hand before each deadline, for errors of the rate proxy:
# EDGE_SLACK_S plus OFFLOAD_SLACK times the estimated offloading time.
EDGE_SLACK_S: float = 0.02
OFFLOAD_SLACK: float = 1.0
# Energy-min UAVs stay within this fraction of `sensing_radius` of their target (the
# rest of the power budget is left for clutter from the other UAVs). On `default`, 0.8
# left 47 % of UAV-slots below R_min (clutter from a UAV at full power cascades through
# the power control); 0.5 leaves 29 % at the same weighted energy (docs/baselines.md).
SENSING_TETHER: float = 0.5
# Least CPU share of an MU that cannot meet its deadline (keeps its latency finite).
LATE_FLOOR: float = 0.01
# Gauss-Seidel best-response sweeps over the MUs (each MU re-chooses given the others).
SWEEPS: int = 2
# Phase-2 prices on a UAV's CPU frequency (J/Hz): 0, then 1e-13 ... 1e-8.
PRICE_GRID: tuple[float, ...] = (0.0, *(10.0 ** (-13 + i / 3) for i in range(16)))
_DEADLINE_TOL = 1e-6  # the env's latency tolerance (info["latency_violation"])
_BIG = 1e4  # score per deadline violation in phase 2 (J)


class Rule(NamedTuple):
    """Energy-min's planning constants: its compression grid and the time slack it keeps
    for errors of the rate proxy (`_plan`). A scheme's rule is static (hashable)."""

    eta_grid: tuple[float, ...] = ETA_GRID
    offload_slack: float = OFFLOAD_SLACK
    edge_slack_s: float = EDGE_SLACK_S


REQUEST_RULE = Rule()  # planned for CPU requests fixed before the slot's rates are known


def uplink_model(state: env.EnvState, params: EnvSpec) -> uplink.UplinkModel:
    """The slot's `uplink.UplinkModel` at the state's positions."""
    return uplink.uplink_model(state.mu_pos, state.uav_pos, state.target_pos, params)


def estimated_rates(
    k: Array, model: uplink.UplinkModel, assoc: Array, transmits: Array, params: EnvSpec
) -> Array:
    """`uplink.estimated_rates` with the heuristics' margin `RATE_MARGIN_DB`: [M] bit/s."""
    return uplink.estimated_rates(k, model, assoc, transmits, params, RATE_MARGIN_DB)


def _option_grid(eta_grid: tuple[float, ...] = ETA_GRID) -> tuple[Array, Array]:
    """rho and eta of the C = 1 + R E options: option 0 is local, then the (rho, eta) grid."""
    R, E = len(RHO_GRID), len(eta_grid)
    rho = jnp.concatenate([jnp.zeros(1), jnp.repeat(jnp.asarray(RHO_GRID), E)])
    eta = jnp.concatenate([jnp.zeros(1), jnp.tile(jnp.asarray(eta_grid), R)])
    return rho, eta


class _Plan(NamedTuple):
    """An MU's options (all [..., C]) under the edge-DVFS plan of `_plan`."""

    e_mu: Array  # e_loc + e_dc + e_off, eqs. (25)-(28)
    load: Array  # edge cycles rho D (C + eta J_m); 0 for local
    freq: Array  # edge frequency that finishes the load within the budget (0 if not ok)
    e_edge: Array  # the UAV energy it causes, eqs. (29)-(30) (`energy.edge_energy`)
    ok: Array  # meets the deadline on its own (f <= f_max, MU time within T)
    t_off: Array


def _plan(
    task: Task,
    rho: Array,
    eta: Array,
    j_m: Array,
    rate: Array,
    p: EnvSpec,
    rule: Rule = REQUEST_RULE,
) -> _Plan:
    """Energies and times of offloading (rho, eta) at rate `rate` to a UAV with cost j_m.

    The offloading time is planned with slack for errors of the rate proxy,
    t_pre = (1 + rule.offload_slack) t_off + rule.edge_slack_s. The edge work gets the time y of the
    rest that `compute.least_energy_edge_time` picks, at f = load / y (edge DVFS), and the
    MU frequency is the env's DVFS
    (`compute.mu_frequency`) at the planned offloaded branch t_pre + y. All arguments
    broadcast together.
    """
    t_off = compute.offload_latency(task, rho, eta, rate)
    load = compute.edge_cycles(task, rho, eta, j_m)
    offl = load > 0
    t_pre = jnp.where(offl, t_off * (1.0 + rule.offload_slack) + rule.edge_slack_s, 0.0)
    budget = task.deadline - t_pre
    y = jnp.where(offl, compute.least_energy_edge_time(task, rho, eta, load, budget, p), 0.0)
    f_mu = compute.mu_frequency(task, rho, eta, t_pre + y, p)
    t_loc = compute.local_latency(task, rho, f_mu)
    t_dc = compute.compression_latency(task, rho, eta, f_mu)
    e_mu = (
        energy.local_energy(task, rho, f_mu, p)
        + energy.compression_energy(task, rho, eta, f_mu, p)
        + energy.transmit_energy(t_off, p)
    )
    freq = compute.edge_frequency(load, y)
    mu_ok = compute.task_latency(t_dc, t_loc, t_pre + y) <= task.deadline * (1.0 + _DEADLINE_TOL)
    ok = mu_ok & (~offl | ((budget > 0) & (y > 0) & (freq <= p.uav_cpu_max_hz * (1 + 1e-6))))
    freq = jnp.where(ok, freq, 0.0)
    e_edge = energy.edge_energy(load, freq, p)
    return _Plan(*jnp.broadcast_arrays(e_mu, load, freq, e_edge, ok, t_off))


def _latency_at(o: _Plan, task: Task, rho: Array, eta: Array, f_edge: Array, p: EnvSpec):
    """Eq. (24) with the edge work run at f_edge instead of the planned frequency, the MU
    at the env's DVFS for that branch."""
    t_edge = jnp.where(o.load > 0, compute.offloaded_branch(o.t_off, o.load, f_edge), 0.0)
    f_mu = compute.mu_frequency(task, rho, eta, t_edge, p)
    t_loc = compute.local_latency(task, rho, f_mu)
    t_dc = compute.compression_latency(task, rho, eta, f_mu)
    return compute.task_latency(t_dc, t_loc, t_edge)


class _Choice(NamedTuple):
    """Energy-min's per-MU decision during the sweeps (all [K])."""

    assoc: Array  # 0 = local, m = UAV m - 1
    option: Array  # index into `_option_grid`
    freq: Array  # edge frequency it takes from its UAV (0 if local or infeasible)


def _best_response(
    k: Array,
    state: env.EnvState,
    rates: Array,
    choice: _Choice,
    params: EnvSpec,
    rule: Rule = REQUEST_RULE,
) -> _Choice:
    """Phase 1: MU k's least-cost feasible (UAV m, option) given the others' choices.

    Cost e_k + omega e_edge; feasible if k meets its deadline and its edge frequency
    fits into what the other MUs of m leave of f_max. If nothing is feasible: the
    least latency with the UAV's leftover frequency.
    """
    M, C = params.num_uavs, len(RHO_GRID) * len(rule.eta_grid) + 1
    f_max = params.uav_cpu_max_hz
    task_k = Task(*(x[k] for x in state.task))
    rho, eta = _option_grid(rule.eta_grid)
    o = _plan(task_k, rho, eta, state.uav_decompress_cycles[:, None], rates[:, None], params, rule)

    others = jnp.arange(params.num_mus) != k
    on_m = (choice.assoc[None, :] == jnp.arange(1, M + 1)[:, None]) & others[None, :]
    used = jnp.sum(jnp.where(on_m, choice.freq[None, :], 0.0), axis=1)[:, None]  # [M, 1]
    ok = o.ok & (used + o.freq <= f_max * (1.0 + _DEADLINE_TOL))
    cost = o.e_mu + params.omega * o.e_edge
    latency = _latency_at(o, task_k, rho, eta, jnp.maximum(f_max - used, 0.0), params)
    ok, cost, latency = ok.reshape(-1), cost.reshape(-1), latency.reshape(-1)
    feasible = jnp.any(ok)
    best = jnp.where(feasible, jnp.argmin(jnp.where(ok, cost, jnp.inf)), jnp.argmin(latency))
    m, c = best // C, best % C
    offloads = o.load[m, c] > 0
    return _Choice(
        choice.assoc.at[k].set(jnp.where(offloads, m + 1, 0)),
        choice.option.at[k].set(c),
        choice.freq.at[k].set(jnp.where(feasible, o.freq[m, c], 0.0)),
    )


def _reallocate(
    state: env.EnvState,
    assoc: Array,
    option: Array,
    rates: Array,
    params: EnvSpec,
    rule: Rule = REQUEST_RULE,
) -> Array:
    """Phase 2: per UAV, re-pick its MUs' options jointly; returns the option index [K].

    For each price lam on CPU frequency (`PRICE_GRID`), every MU of UAV m takes its
    feasible option of least e_k + omega e_edge + lam f (else its least latency: a
    violation). A price is admissible if the MUs' frequencies fit into f_max. The UAV
    keeps the admissible price of fewest violations, then least cost, unless its
    phase-1 options score at least as well. MUs that chose local in phase 1 stay local.
    """
    K, M = params.num_mus, params.num_uavs
    f_max = params.uav_cpu_max_hz
    own = jnp.clip(assoc - 1, 0, M - 1)
    task = Task(*(x[:, None] for x in state.task))
    rho, eta = _option_grid(rule.eta_grid)
    j_m = state.uav_decompress_cycles[own][:, None]
    o = _plan(task, rho, eta, j_m, rates[:, None], params, rule)  # [K, C]
    A = (assoc[None, :] == jnp.arange(1, M + 1)[:, None]).astype(jnp.float32)  # [M, K]
    cost = o.e_mu + params.omega * o.e_edge
    fallback = jnp.argmin(_latency_at(o, task, rho, eta, f_max, params), axis=-1)  # [K]
    per_uav = lambda x: jnp.einsum("...k,mk->...m", x, A)  # noqa: E731

    def score(pick: Array) -> Array:  # option per MU [..., K] -> [..., M]
        take = lambda x: jnp.take_along_axis(  # noqa: E731
            jnp.broadcast_to(x, (*pick.shape, x.shape[-1])), pick[..., None], axis=-1
        )[..., 0]
        viol = ~take(o.ok)
        fits = per_uav(take(o.freq)) <= f_max * (1.0 + _DEADLINE_TOL)
        total = per_uav(viol.astype(jnp.float32)) * _BIG + per_uav(take(cost))
        return jnp.where(fits, total, jnp.inf)

    lam = jnp.asarray(PRICE_GRID)[:, None, None]
    priced = jnp.where(o.ok, cost + lam * o.freq, jnp.inf)  # [L, K, C]
    pick = jnp.where(jnp.any(o.ok, axis=-1), jnp.argmin(priced, axis=-1), fallback)  # [L, K]
    score2 = score(pick)  # [L, M]
    score1 = score(option)  # [M]
    best = jnp.argmin(score2, axis=0)
    use2 = jnp.min(score2, axis=0) < score1
    return jnp.where((assoc > 0) & use2[own], pick[best[own], jnp.arange(K)], option)


def _phase1(
    state: env.EnvState,
    model: uplink.UplinkModel,
    params: EnvSpec,
    rule: Rule = REQUEST_RULE,
) -> _Choice:
    """Energy-min's phase 1: `SWEEPS` Gauss-Seidel passes of `_best_response` over the MUs
    in index order from all-local, with rates from `estimated_rates`."""
    K = params.num_mus

    def step(choice: _Choice, k: Array) -> tuple[_Choice, None]:
        rates = estimated_rates(k, model, choice.assoc, choice.assoc > 0, params)
        return _best_response(k, state, rates, choice, params, rule), None

    zeros = jnp.zeros(K, jnp.int32)
    final, _ = jax.lax.scan(
        step, _Choice(zeros, zeros, jnp.zeros(K)), jnp.tile(jnp.arange(K), SWEEPS)
    )
    return final


def _own_rates(model: uplink.UplinkModel, assoc: Array, params: EnvSpec) -> Array:
    """Each MU's `estimated_rates` at its own UAV [K] when the MUs choose `assoc`."""
    K = params.num_mus
    rates = uplink.rate_table(model, assoc, assoc > 0, params, RATE_MARGIN_DB)
    return rates[jnp.arange(K), jnp.clip(assoc - 1, 0, params.num_uavs - 1)]


def _action(assoc: Array, option: Array, rule: Rule = REQUEST_RULE) -> env.MUAction:
    rho, eta = _option_grid(rule.eta_grid)
    rho, eta = rho[option], eta[option]
    return env.MUAction(jnp.where(rho > 0, assoc, 0), rho, eta)


def _energy_min(rule: Rule) -> Callable[..., env.MUAction]:
    """Energy-min's MU rule planned by `rule`."""

    def mu(key: Array, state: env.EnvState, params: EnvSpec) -> env.MUAction:
        """Least weighted energy e_k + omega e_edge that meets the deadline
        (docs/baselines.md). Phase 1, association: `_phase1`. Phase 2: `_reallocate`
        re-picks (rho, eta) per UAV."""
        model = uplink_model(state, params)
        final = _phase1(state, model, params, rule)
        own_rate = _own_rates(model, final.assoc, params)
        option = _reallocate(state, final.assoc, final.option, own_rate, params, rule)
        return _action(final.assoc, option, rule)

    return mu


NO_COMPRESSION: tuple[float, ...] = (0.0,)  # energy-min-nc's eta grid (docs/baselines.md)
NO_COMPRESSION_RULE = Rule(eta_grid=NO_COMPRESSION)
# Energy-min re-planned for `cpu_shares = "least_energy"`, where the env sets each MU's
# edge frequency from the realised upload time: the (offload, edge) slack of least
# weighted energy on the validation episodes among {0, 0.25, 0.5, 1} x {0, 0.02 s} whose
# lateness is at most REQUEST_RULE's there (docs/baselines.md, "energy-min-le").
LEAST_ENERGY_RULE = Rule(offload_slack=0.0, edge_slack_s=0.02)
_energy_min_mu = _energy_min(REQUEST_RULE)
_energy_min_nc_mu = _energy_min(NO_COMPRESSION_RULE)
_energy_min_le_mu = _energy_min(LEAST_ENERGY_RULE)


def _as_choice(
    state: env.EnvState,
    mu: env.MUAction,
    model: uplink.UplinkModel,
    params: EnvSpec,
    rule: Rule = REQUEST_RULE,
) -> tuple[_Choice, Array]:
    """An MU action as a `_Choice`: the nearest offloading option of the grid, and the edge
    frequency its `_plan` takes (an infeasible plan still occupies its UAV: its
    just-in-time frequency, at most f_max). Also returns the `_own_rates` it planned with."""
    rho, eta = _option_grid(rule.eta_grid)
    offl = (mu.assoc > 0) & (mu.rho > 0)
    assoc = jnp.where(offl, mu.assoc, 0).astype(jnp.int32)
    dist = (mu.rho[:, None] - rho[None, 1:]) ** 2 + (mu.eta[:, None] - eta[None, 1:]) ** 2
    option = jnp.where(offl, 1 + jnp.argmin(dist, axis=1), 0)
    serving = jnp.clip(assoc - 1, 0, params.num_uavs - 1)
    rate = _own_rates(model, assoc, params)
    o = _plan(
        state.task, rho[option], eta[option], state.uav_decompress_cycles[serving], rate, params,
        rule,
    )  # fmt: skip
    late = jnp.minimum(
        compute.edge_frequency(o.load, jnp.maximum(state.task.deadline - o.t_off, 1e-3)),
        params.uav_cpu_max_hz,
    )
    return _Choice(assoc, option, jnp.where(offl, jnp.where(o.ok, o.freq, late), 0.0)), rate


def _energy_min_reactive(rule: Rule) -> Callable[..., env.MUAction]:
    """`energy_min_reactive` planned by `rule`."""

    def reactive(
        key: Array, state: env.EnvState, actual: env.MUAction, params: EnvSpec
    ) -> env.MUAction:
        """Energy-min's action for each MU given what the MUs actually chose (the labels
        of `MAPPOConfig.teacher_labels = "reactive"`, docs/learning.md).

        MU k's association is its `_best_response` to the actual choices (`_as_choice`)
        of the MUs before it in index order and energy-min's own (`_phase1`) of those
        after it: what an MU of the sequential association round can react to. Where
        that is the UAV it actually chose, its (rho, eta) are `_reallocate`'s given
        everyone's actual association, so that a crowded UAV's MUs learn to offload
        less; elsewhere the best response's.
        """
        K = params.num_mus
        model = uplink_model(state, params)
        joint = _phase1(state, model, params, rule)
        act, own = _as_choice(state, actual, model, params, rule)

        def respond(k: Array) -> tuple[Array, Array]:
            before = jnp.arange(K) < k
            choice = _Choice(*(jnp.where(before, a, j) for a, j in zip(act, joint, strict=True)))
            rates = estimated_rates(k, model, choice.assoc, choice.assoc > 0, params)
            r = _best_response(k, state, rates, choice, params, rule)
            return r.assoc[k], r.option[k]

        assoc, option = jax.vmap(respond)(jnp.arange(K))
        given = _reallocate(state, act.assoc, act.option, own, params, rule)
        keep = (assoc == act.assoc) & (assoc > 0)
        return _action(assoc, jnp.where(keep, given, option), rule)

    return reactive


energy_min_reactive = _energy_min_reactive(REQUEST_RULE)


@traced_once
def deadline_shares(state: env.EnvState, mu: env.MUAction, params: EnvSpec) -> Array:
    """Edge DVFS: CPU requests [M, K] that finish each MU's edge work just in time.

    MU k of UAV m gets f = load / (T - t_dc - (1 + OFFLOAD_SLACK) t_off - EDGE_SLACK_S)
    (`_plan`), with t_off at the `estimated_rates` proxy; if these exceed f_max they are
    scaled down together. MUs that cannot make their deadline share the leftover
    frequency in proportion to their load, but get at least LATE_FLOOR f_max (then all
    requests are rescaled to sum to at most 1, as the env would).
    """
    K = params.num_mus
    f_max = params.uav_cpu_max_hz
    serving, offloads = slot.association(mu, params)
    alpha = slot.membership(serving, offloads, params)
    rho = jnp.where(offloads, jnp.clip(mu.rho, 0.0, 1.0), 0.0)
    eta = jnp.where(offloads, jnp.clip(mu.eta, 0.0, 1.0), 0.0)
    model = uplink_model(state, params)
    rates = uplink.rate_table(model, mu.assoc, offloads & (rho > 0), params, RATE_MARGIN_DB)
    rate = rates[jnp.arange(K), serving]
    o = _plan(state.task, rho, eta, state.uav_decompress_cycles[serving], rate, params)
    need = alpha * o.freq  # [M, K]; 0 where infeasible
    need = need * jnp.minimum(1.0, f_max / jnp.maximum(jnp.sum(need, axis=1, keepdims=True), 1.0))
    late = alpha * ((o.load > 0) & ~o.ok) * o.load
    left = jnp.maximum(f_max - jnp.sum(need, axis=1, keepdims=True), 0.0)
    extra = left * late / jnp.maximum(jnp.sum(late, axis=1, keepdims=True), 1e-9)
    extra = jnp.where(late > 0, jnp.maximum(extra, LATE_FLOOR * f_max), 0.0)
    request = (need + extra) / f_max
    return request / jnp.maximum(1.0, jnp.sum(request, axis=1, keepdims=True))


def sensing_radius(params: EnvSpec) -> Array:
    """Largest horizontal UAV-target distance at which P_rad^max meets R_min without clutter.

    The per-watt echo SINR is |phi|^2 (rho/d^2)^2 W_R^2 / sigma^2 (`radar.echo_signature`),
    so d^4 = P_max |phi|^2 rho^2 W_R^2 / (sigma^2 gamma_th); the radius is sqrt(d^2 - H^2).
    About 366 m with the default parameters.
    """
    d4 = (
        params.radar_power_max_w
        * params.target_gain
        * params.channel_gain**2
        * params.uav_antennas**2
        / (params.noise_w * params.radar_snr_threshold)
    )
    return jnp.sqrt(jnp.maximum(jnp.sqrt(d4) - params.altitude_m**2, 0.0))


def tethered_centroid(state: env.EnvState, mu: env.MUAction, params: EnvSpec) -> Array:
    """The served MUs' centroid, pulled back to within SENSING_TETHER x `sensing_radius`
    of the UAV's target, so that the radar can still meet R_min: [M, 2]."""
    offset = served_centroid(state, mu, params) - state.target_pos
    leash = SENSING_TETHER * sensing_radius(params)
    return state.target_pos + kinematics.clip_norm(offset, leash)


def _energy_min_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvSpec
) -> env.UAVAction:
    """Fly to the served MUs' centroid, tethered to the target (`tethered_centroid`);
    CPU by edge DVFS (`deadline_shares`, through `cpu_action`)."""
    goal = tethered_centroid(state, mu, params)
    cpu = cpu_action(deadline_shares(state, mu, params), params)
    return env.UAVAction(_seek(state, goal, params), cpu)


# --------------------------------------------------------------------------- other schemes


def _local_mu(key: Array, state: env.EnvState, params: EnvSpec) -> env.MUAction:
    """Every MU computes locally: assoc 0, rho 0, eta 0."""
    return mdp.idle_mu_action(params)


def _full_offload_nearest_mu(key: Array, state: env.EnvState, params: EnvSpec) -> env.MUAction:
    """Full offload without compression (rho = 1, eta = 0) to the nearest UAV."""
    K = params.num_mus
    return env.MUAction(nearest_uav(state) + 1, jnp.ones(K), jnp.zeros(K))


def _target_idle_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvSpec
) -> env.UAVAction:
    """Fly to the sensing target and hold there; no edge CPU at all."""
    cpu = jnp.zeros((params.num_uavs, params.num_mus))
    return env.UAVAction(_seek(state, state.target_pos, params), cpu)


def _target_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvSpec
) -> env.UAVAction:
    """Fly to the sensing target and hold there; CPU by edge DVFS (`deadline_shares`)."""
    cpu = cpu_action(deadline_shares(state, mu, params), params)
    return env.UAVAction(_seek(state, state.target_pos, params), cpu)


def _hover_uav(key: Array, state: env.EnvState, mu: env.MUAction, params: EnvSpec) -> env.UAVAction:
    """Brake to a stop where the UAV is and hover; no edge CPU."""
    cpu = jnp.zeros((params.num_uavs, params.num_mus))
    return env.UAVAction(_seek(state, state.uav_pos, params), cpu)


def _centroid_even_uav(
    key: Array, state: env.EnvState, mu: env.MUAction, params: EnvSpec
) -> env.UAVAction:
    """Fly to the served MUs' centroid; split the CPU evenly among them."""
    goal = served_centroid(state, mu, params)
    return env.UAVAction(
        _seek(state, goal, params), cpu_action(even_shares(state, mu, params), params)
    )


POLICIES: dict[str, Policy] = {
    # Nearest UAV, partial offload sized to the local deadline, UAVs to their MUs' centroid.
    "greedy": Policy(_nearest_mu, _centroid_uav),
    "random": Policy(_random_mu, _random_uav),
    # Paper, Sec. IV "Energy Minimization": least-energy feasible choices, greedily.
    "energy-min": Policy(_energy_min_mu, _energy_min_uav),
    # The same re-planned for least-energy CPU shares (LEAST_ENERGY_RULE); under CPU
    # requests it keeps too little time in hand.
    "energy-min-le": Policy(_energy_min_le_mu, _energy_min_uav),
    # The same without partial compression (eta = 0): what compression is worth.
    "energy-min-nc": Policy(_energy_min_nc_mu, _energy_min_uav),
    # Paper, Sec. IV "Without Computation": UAVs sense (and relay), never compute.
    "no-computation": Policy(_local_mu, _target_idle_uav),
    # Paper, Sec. IV "Accuracy Maximization": at the targets, full radar power
    # (evaluate with POLICY_PARAMS["accuracy-max"]), MUs offload as energy-min.
    "accuracy-max": Policy(_energy_min_mu, _target_uav),
    # Diagnostic bounds: everything local (UAVs hover); everything offloaded to the nearest.
    "local-only": Policy(_local_mu, _hover_uav),
    "nearest-offload": Policy(_full_offload_nearest_mu, _centroid_even_uav),
}


# Teachers' labels given the MUs' actual actions (`energy_min_reactive`), by policy name.
REACTIVE: dict[str, Callable[[Array, env.EnvState, env.MUAction, EnvSpec], env.MUAction]] = {
    "energy-min": energy_min_reactive,
    "energy-min-nc": _energy_min_reactive(NO_COMPRESSION_RULE),
}


def accuracy_max_params(params: EnvSpec) -> EnvSpec:
    """Accuracy maximisation's environment: radar always at P_rad^max."""
    return params.replace(radar_full_power=True)


def _identity(params: EnvSpec) -> EnvSpec:
    """The environment as it is: every scheme runs under its CPU rule (`cpu_action`)."""
    return params


# Params transform each scheme must be evaluated with (identity unless listed).
POLICY_PARAMS: dict[str, Callable[[EnvSpec], EnvSpec]] = {name: _identity for name in POLICIES} | {
    "accuracy-max": accuracy_max_params
}


def policy_params(name: str, params: EnvSpec) -> EnvSpec:
    """The params to evaluate policy `name` with: `POLICY_PARAMS[name](params)`."""
    get(name)
    return POLICY_PARAMS.get(name, _identity)(params)


def get(name: str) -> Policy:
    """The registered policy `name` (ValueError listing the names if unknown)."""
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; allowed: {', '.join(POLICIES)}")
    return POLICIES[name]
