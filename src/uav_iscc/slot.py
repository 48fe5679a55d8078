"""One slot's physics (Algorithm 1, step 3): from the state and the actions to every
rate, latency, energy and violation of the slot (`slot_metrics`), with what it needs on
the way: repairing actions outside their space, resolving the MUs' choices into an
association, and sharing each UAV's CPU.

Its own module, below the observations and the rewards, because more than the env's
step reads it: the observations and the heuristics resolve MU choices with `association`
and `membership`, and the oracles score candidate allocations of one slot by
`slot_metrics` itself, without stepping the env. The equations are `physics/`'s; this
module only wires them together for one slot.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from uav_iscc.design import EnvSpec
from uav_iscc.mdp import Actions, EnvState, MUAction, UAVAction
from uav_iscc.physics import comm, compute, energy, kinematics, radar
from uav_iscc.physics.compute import Task


def association(mu: MUAction, params: EnvSpec) -> tuple[Array, Array]:
    """Resolve MU choices into (serving UAV index [K] in 0..M-1, offloads [K] bool).

    Each MU has at most one UAV (model notes, item 1). With `max_mus_per_uav` > 0, MUs past
    a UAV's cap (in index order) compute locally instead.
    """
    M = params.num_uavs
    choice = jnp.clip(mu.assoc, 0, M)
    offloads = choice > 0
    serving = jnp.clip(choice - 1, 0, M - 1)
    if params.max_mus_per_uav > 0:
        onehot = (serving[:, None] == jnp.arange(M)) & offloads[:, None]
        rank = jnp.cumsum(onehot, axis=0) - 1  # position of MU in its UAV's queue
        offloads = offloads & (jnp.sum(rank * onehot, axis=1) < params.max_mus_per_uav)
    return serving, offloads


def membership(serving: Array, offloads: Array, params: EnvSpec) -> Array:
    """alpha_{k,m} as an [M, K] float mask."""
    return ((jnp.arange(params.num_uavs)[:, None] == serving[None, :]) & offloads[None, :]).astype(
        jnp.float32
    )


def sanitize_actions(actions: Actions, params: EnvSpec) -> tuple[Actions, Array, Array]:
    """The functional API's answer to actions outside `mdp.action_space` (docs/model.md):
    NaN entries become 0, an association is clipped into 0..M, rho, eta and the CPU
    numbers into [0, 1]; a non-finite acceleration becomes 0 (a finite one keeps its
    direction: the kinematics scale its norm to a_max, eq. (33)). Returns (repaired
    actions, MUs [K] and UAVs [M] whose action was outside its space), which
    `slot_metrics` reports as info["invalid_action_mu"] / info["invalid_action_uav"]. The
    PettingZoo wrapper rejects such actions with an error instead."""
    mu, uav = actions
    a_max = params.a_max_mps2

    def fix(x: Array, lo: float, hi: float) -> tuple[Array, Array]:
        x = jnp.asarray(x, jnp.float32)
        bad = ~jnp.isfinite(x) | (x < lo) | (x > hi)
        return jnp.clip(jnp.where(jnp.isnan(x), 0.0, x), lo, hi), bad

    assoc = jnp.asarray(mu.assoc)
    bad_assoc = (assoc < 0) | (assoc > params.num_uavs)
    rho, bad_rho = fix(mu.rho, 0.0, 1.0)
    eta, bad_eta = fix(mu.eta, 0.0, 1.0)
    accel = jnp.asarray(uav.accel, jnp.float32)
    bad_acc = ~jnp.isfinite(accel) | (jnp.abs(accel) > a_max)
    accel = jnp.where(jnp.isfinite(accel), accel, 0.0)
    cpu, bad_cpu = fix(uav.cpu, 0.0, 1.0)
    repaired = Actions(
        MUAction(jnp.clip(assoc, 0, params.num_uavs).astype(jnp.int32), rho, eta),
        UAVAction(accel, cpu),
    )
    bad_mu = bad_assoc | bad_rho | bad_eta
    bad_uav = jnp.any(bad_acc, axis=-1) | jnp.any(bad_cpu, axis=-1)
    return repaired, bad_mu, bad_uav


class EdgeJob(NamedTuple):
    """What the edge CPU shares and the latencies of one slot read of its MUs (all [K]):
    the tasks, the offloading and compression ratios, the serving UAV's decompression
    cycles per bit J_m and the upload times."""

    task: Task
    rho: Array
    eta: Array
    j_uav: Array
    t_off: Array


class EdgeDemand(NamedTuple):
    """What the UAVs' CPU actions ask of their CPUs ([M, K], 0 off a UAV's MUs): the
    requests clip(cpu) alpha, and under least-energy shares each MU's wanted frequency
    (1 + r_k) L_k / y_k and its need L_k / y_k (`_least_energy_demand`; None under
    requests)."""

    request: Array
    want: Array | None
    need: Array | None


def edge_demand(cpu: Array, alpha: Array, job: EdgeJob, params: EnvSpec) -> EdgeDemand:
    """The slot's `EdgeDemand`, which `_edge_frequencies` and `shares_without` share."""
    request = jnp.clip(cpu, 0.0, 1.0) * alpha  # [M, K]
    if params.design.cpu_shares == "least_energy":
        return EdgeDemand(request, *_least_energy_demand(request, alpha, job, params))
    return EdgeDemand(request, None, None)


def _edge_frequencies(demand: EdgeDemand, params: EnvSpec) -> Array:
    """Each MU's edge frequency f^e_k [K] from its UAV's CPU action (item 14), through the
    slot's `edge_demand`.

    `cpu_shares = "request"` (the paper's reading): the numbers are requests in units of
    f_m^max, scaled down together only when they oversubscribe it.
    `cpu_shares = "least_energy"` (ours, the `tuned` preset): the number r_k raises the MU's
    least-energy edge frequency L_k / y_k (its edge cycles over the edge time of
    `compute.least_energy_edge_time`, which meets the deadline): f_k = (1 + r_k) L_k / y_k,
    from just that frequency (r = 0) to twice it (r = 1, a faster edge and more time for the
    MU's compression). When they exceed f_m^max, `admit` keeps the most MUs on time.
    Entries of MUs a UAV does not serve are ignored either way.
    """
    f_max = params.uav_cpu_max_hz
    if params.design.cpu_shares == "least_energy":
        return admit(demand.want, demand.need, f_max)
    scale = 1.0 / jnp.maximum(1.0, jnp.sum(demand.request, axis=1, keepdims=True))
    return f_max * jnp.sum(demand.request * scale, axis=0)


def _least_energy_demand(
    request: Array, alpha: Array, job: EdgeJob, params: EnvSpec
) -> tuple[Array, Array]:
    """(want, need) [M, K] of the least-energy shares: each MU's (1 + r_k) L_k / y_k and its
    L_k / y_k at its UAV, 0 elsewhere (`_edge_frequencies`)."""
    task, rho, eta, j_uav, t_off = job
    load = compute.edge_cycles(task, rho, eta, j_uav)  # [K]
    budget = task.deadline * (1.0 - 1e-4) - t_off
    y = compute.least_energy_edge_time(task, rho, eta, load, budget, params)
    # No edge work, or none that can finish (no time left after offloading): no CPU.
    need = compute.edge_frequency(load, y)
    want = alpha * (1.0 + request) * jnp.minimum(need, params.uav_cpu_max_hz)[None, :]
    return want, alpha * need[None, :] * (load > 0)[None, :]


def admit(want: Array, need: Array, f_max: Array | float) -> Array:
    """Frequencies [K] from each UAV's wanted frequencies want [M, K] (0 off its MUs) when
    they may exceed f_max: MUs are admitted in order of least need (which keeps the most
    MUs on time), each getting its wanted frequency, or at least its need, while it fits;
    the rest share what is left in proportion to their need (they will be late).
    Without oversubscription every MU gets what it wanted."""
    order = _admission_order(need)
    need_s = jnp.take_along_axis(need, order, axis=1)
    given = _admit_sorted(need_s, jnp.take_along_axis(want, order, axis=1), f_max)
    f = jnp.zeros_like(want).at[jnp.arange(want.shape[0])[:, None], order].set(given)
    return jnp.sum(f, axis=0)


def _admission_order(need: Array) -> Array:
    """Each UAV's MUs [M, K] in order of least need, those without need last."""
    return jnp.argsort(jnp.where(need > 0, need, jnp.inf), axis=1)


def _admit_sorted(need_s: Array, want_s: Array, f_max: Array | float) -> Array:
    """`admit` on rows [..., K] already in admission order: the frequencies given, in that
    order."""
    fits = jnp.cumsum(need_s, axis=-1) <= f_max * (1.0 + 1e-6)  # admitted at their need
    base = jnp.where(fits, need_s, 0.0)
    left = jnp.maximum(f_max - jnp.sum(base, axis=-1, keepdims=True), 0.0)
    extra_want = jnp.where(fits, want_s - need_s, 0.0)  # admitted MUs' extra (1 + r) x
    extra = jnp.maximum(jnp.sum(extra_want, axis=-1, keepdims=True), 1e-9)
    given = base + jnp.minimum(1.0, left / extra) * extra_want
    left = jnp.maximum(f_max - jnp.sum(given, axis=-1, keepdims=True), 0.0)
    late = jnp.where(~fits, need_s, 0.0)
    return given + left * late / jnp.maximum(jnp.sum(late, axis=-1, keepdims=True), 1e-9)


def shares_without(demand: EdgeDemand, alpha: Array, params: EnvSpec) -> Array:
    """f[k, j] [K, K]: MU j's edge frequency (`_edge_frequencies`) if MU k's load left k's
    UAV, for j at that UAV (other entries are not meaningful). Only k's UAV is shared
    again: under requests its scale without k's request; under least-energy shares
    `_admit_sorted` on its row in the admission order with k's need and want set to 0
    (the order of the others does not change), read back by each MU's rank."""
    K = params.num_mus
    f_max = params.uav_cpu_max_hz
    request, want, need = demand
    uav = jnp.argmax(alpha, axis=0)  # k's UAV (any, for a local MU: its row is unused)
    if params.design.cpu_shares == "least_energy":
        order = _admission_order(need)
        rank = jnp.argsort(order, axis=1)  # [M, K]: MU j's position in its UAV's order
        pos = rank[uav, jnp.arange(K)]  # [K]: k's own position
        keep = jnp.arange(K)[None, :] != pos[:, None]  # [k, position]
        need_s = jnp.take_along_axis(need, order, axis=1)[uav] * keep
        want_s = jnp.take_along_axis(want, order, axis=1)[uav] * keep
        given = _admit_sorted(need_s, want_s, f_max)  # [k, position]
        return jnp.take_along_axis(given, rank[uav], axis=1)
    total = jnp.sum(request, axis=1)[uav] - request[uav, jnp.arange(K)]  # [K]
    return f_max * request[uav] / jnp.maximum(1.0, total)[:, None]


def _latencies(
    job: EdgeJob, f_edge: Array, p: EnvSpec
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """Eqs. (19)-(24) from the edge frequencies: (t_dd, t_com, f_mu, t_loc, t_dc, latency),
    the offloaded branch first, then the MU's DVFS meets the deadline on both branches
    (item 12)."""
    task, rho, eta, j_uav, t_off = job
    t_dd = compute.decompression_latency(task, rho, eta, j_uav, f_edge)
    t_com = compute.edge_latency(task, rho, f_edge)
    t_edge = compute.edge_branch_latency(t_off, t_dd, t_com)
    f_mu = compute.mu_frequency(task, rho, eta, t_edge, p)
    t_loc = compute.local_latency(task, rho, f_mu)
    t_dc = compute.compression_latency(task, rho, eta, f_mu)
    return t_dd, t_com, f_mu, t_loc, t_dc, compute.total_latency(t_dc, t_loc, t_off, t_dd, t_com)


def _late(latency: Array, task: Task) -> Array:
    """The deadline constraint (37c) violated, with a relative tolerance for float32."""
    return latency > task.deadline * (1 + 1e-6)


def late_caused(
    alpha: Array, late: Array, demand: EdgeDemand, job: EdgeJob, params: EnvSpec
) -> Array:
    """The lateness MU k's own edge load causes [K]: the number of the other MUs of its UAV
    that are late (`late`, [K]) and would be on time if k's load left the UAV, its CPU
    shared again among the rest (`shares_without`) and every rate held (the uplink
    interference k adds is not undone). 0 for an MU that computes locally. A
    counterfactual ("difference") credit: Wolpert and Tumer 2002; Foerster et al. 2018
    (COMA) for MARL. `rewards.late_credit` charges it under `late_credit = "caused"`.
    Cost: one re-share of one UAV's CPU row per MU and slot."""
    K = params.num_mus
    f = shares_without(demand, alpha, params)  # [k, j]
    without = _late(_latencies(job, f, params)[-1], job.task)  # [k, j]
    peers = (alpha.T @ alpha > 0) & ~jnp.eye(K, dtype=bool)  # [k, j]: j another MU of k's UAV
    return jnp.sum(peers & late[None, :] & ~without, axis=1).astype(jnp.float32)


def slot_metrics(
    key: Array, state: EnvState, actions: Actions, params: EnvSpec
) -> tuple[dict[str, Array], kinematics.Flight]:
    """Play one slot's physics: (info, flight). info holds every rate, latency, energy and
    violation of the slot as a flat dict; flight is the UAVs' motion (`kinematics.fly`).
    Actions outside their space are repaired first and flagged (`sanitize_actions`)."""
    actions, bad_mu, bad_uav = sanitize_actions(actions, params)
    task = state.task
    serving, offloads = association(actions.mu, params)
    alpha = membership(serving, offloads, params)  # [M, K]
    rho = jnp.where(offloads, jnp.clip(actions.mu.rho, 0.0, 1.0), 0.0)
    eta = jnp.where(offloads, jnp.clip(actions.mu.eta, 0.0, 1.0), 0.0)

    # Radar: beams towards the targets, least feasible power, eqs. (9), (15)-(18).
    echo = radar.echo_signature(state.uav_pos, state.target_pos, params)
    beams = radar.beam_direction(state.uav_pos, state.target_pos, params)
    clutter = radar.clutter_signatures(state.uav_pos, beams, params)
    p_rad = radar.radar_power(echo, clutter, params)
    sinr_rad = radar.sensing_sinr(p_rad, echo, clutter, params)
    r_rad = radar.estimation_rate(sinr_rad, params)

    # Uplink with MMSE-SIC, eqs. (7), (11)-(14); radar signals interfere.
    radar_cov = radar.covariance(radar.received_radar_signals(p_rad, echo, clutter))
    g = comm.effective_channels(key, state.mu_pos, state.uav_pos, serving, params)
    transmits = offloads & (rho > 0)  # an MU that sends nothing neither interferes nor decodes
    sinr = comm.sic_sinr(g, serving, transmits, params, radar_cov)
    rate = comm.shannon_rate(sinr, params)

    # Edge CPU: requested shares, scaled so each UAV gives at most f_m^max (item 14).
    j_uav = state.uav_decompress_cycles[serving]

    # Latencies, eqs. (19)-(24): the offloaded branch first, then the MU's DVFS meets the
    # deadline on both branches (item 12).
    t_off = compute.offload_latency(task, rho, eta, rate)
    job = EdgeJob(task, rho, eta, j_uav, t_off)
    demand = edge_demand(actions.uav.cpu, alpha, job, params)
    f_edge = _edge_frequencies(demand, params)
    t_dd, t_com, f_mu, t_loc, t_dc, latency = _latencies(job, f_edge, params)
    late = _late(latency, task)

    # Energies, eqs. (25)-(30), (34)-(36).
    e_dc = energy.compression_energy(task, rho, eta, f_mu, params)
    e_loc = energy.local_energy(task, rho, f_mu, params)
    e_off = energy.transmit_energy(t_off, params)
    e_mu = e_loc + e_dc + e_off
    e_con_k = energy.edge_compute_energy(task, rho, f_edge, params)  # MU k's term of (29)
    e_dd_k = energy.decompression_energy(task, rho, eta, j_uav, f_edge, params)  # of (30)
    e_con, e_dd = alpha @ e_con_k, alpha @ e_dd_k
    flight = kinematics.fly(state.uav_pos, state.uav_vel, actions.uav.accel, params)
    e_fly = energy.flight_energy(flight.mean_speed, params)
    e_rad = energy.radar_energy(p_rad, params)
    e_uav = e_fly + e_dd + e_con + e_rad

    dist = kinematics.pairwise_distance(flight.pos)
    extra = {}
    if params.design.late_credit == "caused":
        extra["late_caused"] = late_caused(alpha, late, demand, job, params)
    return extra | {
        "serving": serving,
        "offloads": offloads,
        "alpha": alpha,
        "rho": rho,
        "eta": eta,
        "f_mu": f_mu,
        "f_edge": f_edge,
        "rate": rate,
        "sinr": sinr,
        "t_loc": t_loc,
        "t_dc": t_dc,
        "t_off": t_off,
        "t_dd": t_dd,
        "t_com": t_com,
        "latency": latency,
        "e_loc": e_loc,
        "e_dc": e_dc,
        "e_off": e_off,
        "e_mu": e_mu,
        "e_fly": e_fly,
        "e_edge_mu": e_con_k + e_dd_k,
        "e_con": e_con,
        "e_dd": e_dd,
        "e_rad": e_rad,
        "e_uav": e_uav,
        "p_rad": p_rad,
        "sinr_rad": sinr_rad,
        "r_rad": r_rad,
        "uav_speed": flight.mean_speed,
        "overshoot": flight.overshoot,
        "min_uav_distance": jnp.min(dist, axis=1),
        "latency_violation": late,
        "radar_violation": r_rad < params.r_rad_min_bps * (1 - 1e-3),
        "collision": jnp.min(dist, axis=1) < params.d_min_m,
        "boundary_violation": flight.overshoot > 0,
        "objective": params.omega * jnp.sum(e_uav) + jnp.sum(e_mu),
        "invalid_action_mu": bad_mu,
        "invalid_action_uav": bad_uav,
    }, flight
