"""The multi-agent MDP of Sec. III-A as pure functions (Gymnax / JaxMARL style).

K MU agents and M UAV agents act in two phases per slot (Algorithm 1):

1. every MU observes `mu_observation(state)` and picks (association, rho, eta);
2. every UAV observes `uav_observation(state, mu_action)`, which holds the rho and eta
   of its paired MUs, and picks (acceleration, CPU shares).

`step(key, state, Actions(mu, uav), params)` then plays the slot. All shapes are fixed
by (K, M): per-UAV quantities over "its" MUs are [M, K] arrays masked by association.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax import Array

from uav_iscc.params import EnvParams, start_grid_cells
from uav_iscc.physics import comm, compute, energy, kinematics, mobility, radar
from uav_iscc.physics.compute import Task

MU_OBS_BASE = 8  # index, task (5), own position (2); then 2 per UAV
UAV_OBS_BASE = 7  # index, position (2), velocity (2), target (2); then 2 per other UAV
UAV_OBS_PER_MU = 10  # mask, position (2), task (5), rho, eta


class MUAction(NamedTuple):
    """assoc: [K] int, 0 = compute locally, m = offload to UAV m-1; rho, eta: [K] in [0, 1]."""

    assoc: Array
    rho: Array
    eta: Array


class UAVAction(NamedTuple):
    """accel: [M, 2] m/s^2 (norm clipped to a_max); cpu: [M, K] in [0, 1], share requests."""

    accel: Array
    cpu: Array


class Actions(NamedTuple):
    mu: MUAction
    uav: UAVAction


class Observations(NamedTuple):
    mu: Array  # [K, mu_obs_size]
    uav: Array  # [M, uav_obs_size]


class Rewards(NamedTuple):
    mu: Array  # [K]
    uav: Array  # [M]


@struct.dataclass
class EnvState:
    t: Array  # slot index within the episode
    uav_pos: Array  # [M, 2] m
    uav_vel: Array  # [M, 2] m/s
    target_pos: Array  # [M, 2] m, each UAV's sensing target
    mu_pos: Array  # [K, 2] m
    mu_speed: Array  # [K] m/s
    mu_dir: Array  # [K] rad
    mu_mean_dir: Array  # [K] rad, theta_bar of eq. (3)
    task: Task  # current task tuple Phi_k
    uav_decompress_cycles: Array  # [M] J_m, cycles/bit
    last_mu_action: MUAction  # previous slot's MU action (for the lagged UAV observation)


def mu_obs_size(params: EnvParams) -> int:
    return MU_OBS_BASE + 2 * params.num_uavs


def uav_obs_size(params: EnvParams) -> int:
    return UAV_OBS_BASE + 2 * (params.num_uavs - 1) + UAV_OBS_PER_MU * params.num_mus


# --------------------------------------------------------------------------- reset


def draw_task(key: Array, params: EnvParams) -> tuple[Task, Array]:
    """A fresh task tuple Phi_k per MU and decompression cost J_m per UAV (redrawn each slot)."""
    K, M = params.num_mus, params.num_uavs
    u = jax.random.uniform(key, (6, max(K, M)))

    def lerp(x: Array, lo: float, hi: float) -> Array:
        return lo + (hi - lo) * x

    task = Task(
        bits=lerp(u[0, :K], params.task_bits_min, params.task_bits_max),
        cycles_per_bit=lerp(u[1, :K], params.cycles_per_bit_min, params.cycles_per_bit_max),
        compress_cycles=lerp(u[2, :K], params.compress_cycles_min, params.compress_cycles_max),
        ratio=lerp(u[3, :K], params.compress_ratio_min, params.compress_ratio_max),
        deadline=lerp(u[4, :K], params.deadline_min_s, params.deadline_max_s),
    )
    j_uav = lerp(u[5, :M], params.decompress_cycles_min, params.decompress_cycles_max)
    return task, j_uav


def initial_uav_positions(key: Array, params: EnvParams) -> Array:
    """Fig. 11 starts: 'fixed' = a grid in the lower-left corner; 'random' = distinct
    cells of a G x G grid, jittered inside each cell so UAVs start >= d_min apart."""
    M = params.num_uavs
    if params.uav_start == "fixed":
        n = math.ceil(math.sqrt(M))
        i = jnp.arange(M)
        grid = jnp.stack([i % n, i // n], axis=-1).astype(jnp.float32)
        return (grid + 0.5) * params.fixed_start_spacing_m
    g = start_grid_cells(M)
    k_cell, k_jit = jax.random.split(key)
    cells = jax.random.permutation(k_cell, g * g)[:M]
    corner = jnp.stack([cells % g, cells // g], axis=-1).astype(jnp.float32)
    size = params.area_side_m / g
    jitter = jax.random.uniform(k_jit, (M, 2)) * (size - params.d_min_m) + 0.5 * params.d_min_m
    return corner * size + jitter


def initial_mu_positions(key: Array, params: EnvParams) -> Array:
    """'uniform' over the area, or 'clustered' around num_clusters random centres."""
    K, X = params.num_mus, params.area_side_m
    k_u, k_c, k_n = jax.random.split(key, 3)
    if params.mu_layout == "uniform":
        return jax.random.uniform(k_u, (K, 2)) * X
    centres = (0.2 + 0.6 * jax.random.uniform(k_c, (params.num_clusters, 2))) * X
    pos = centres[jnp.arange(K) % params.num_clusters]
    pos = pos + params.cluster_std_m * jax.random.normal(k_n, (K, 2))
    return jnp.clip(pos, 0.0, X)


def reset(key: Array, params: EnvParams) -> tuple[Observations, EnvState]:
    """A new episode: (observations, state). The UAV observation sees no association yet."""
    K, M = params.num_mus, params.num_uavs
    k_uav, k_tgt, k_mu, k_dir, k_task = jax.random.split(key, 5)
    direction = jax.random.uniform(k_dir, (K,)) * 2 * jnp.pi
    task, j_uav = draw_task(k_task, params)
    state = EnvState(
        t=jnp.zeros((), jnp.int32),
        uav_pos=initial_uav_positions(k_uav, params),
        uav_vel=jnp.zeros((M, 2)),
        target_pos=(0.1 + 0.8 * jax.random.uniform(k_tgt, (M, 2))) * params.area_side_m,
        mu_pos=initial_mu_positions(k_mu, params),
        mu_speed=jnp.full((K,), params.gm_mean_speed_mps, dtype=jnp.float32),
        mu_dir=direction,
        mu_mean_dir=direction,
        task=task,
        uav_decompress_cycles=j_uav,
        last_mu_action=idle_mu_action(params),
    )
    return observe(state, params), state


def idle_mu_action(params: EnvParams) -> MUAction:
    """Every MU local, nothing offloaded."""
    K = params.num_mus
    return MUAction(jnp.zeros((K,), jnp.int32), jnp.zeros((K,)), jnp.zeros((K,)))


# --------------------------------------------------------------------------- observations


def _task_features(task: Task, params: EnvParams) -> Array:
    """Task tuple scaled to about [0, 1]: [K, 5]."""
    return jnp.stack(
        [
            task.bits / params.task_bits_max,
            task.cycles_per_bit / params.cycles_per_bit_max,
            task.compress_cycles / params.compress_cycles_max,
            task.ratio,
            task.deadline / params.slot_s,
        ],
        axis=-1,
    )


def _agent_index(n: int) -> Array:
    return jnp.arange(n) / max(n - 1, 1)


def mu_observation(state: EnvState, params: EnvParams) -> Array:
    """Eq. (38): o_k = {k, Phi_k, q_m for all m, w_k}, positions scaled by X: [K, 8 + 2M]."""
    K, X = params.num_mus, params.area_side_m
    uavs = jnp.broadcast_to(state.uav_pos.reshape(-1) / X, (K, 2 * params.num_uavs))
    return jnp.concatenate(
        [_agent_index(K)[:, None], _task_features(state.task, params), state.mu_pos / X, uavs],
        axis=-1,
    )


def association(mu: MUAction, params: EnvParams) -> tuple[Array, Array]:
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


def membership(serving: Array, offloads: Array, params: EnvParams) -> Array:
    """alpha_{k,m} as an [M, K] float mask."""
    return ((jnp.arange(params.num_uavs)[:, None] == serving[None, :]) & offloads[None, :]).astype(
        jnp.float32
    )


def uav_observation(state: EnvState, mu: MUAction, params: EnvParams) -> Array:
    """Eq. (42): o_{K+m} = {m, w_k, Phi_k, q_m, q_-m, rho_k, eta_k for k in K_m}.

    Fixed shape [M, 7 + 2(M-1) + 10K]: a slot per MU, zeroed and mask = 0 for MUs not
    paired with m. Added to the paper's list: the UAV's velocity (it chooses an
    acceleration) and its sensing target's position (it must meet R_min).
    """
    M, X = params.num_uavs, params.area_side_m
    serving, offloads = association(mu, params)
    alpha = membership(serving, offloads, params)  # [M, K]
    per_mu = jnp.concatenate(
        [
            state.mu_pos / X,
            _task_features(state.task, params),
            jnp.clip(mu.rho, 0, 1)[:, None],
            jnp.clip(mu.eta, 0, 1)[:, None],
        ],
        axis=-1,
    )  # [K, 9]
    slots = jnp.concatenate([alpha[..., None], alpha[..., None] * per_mu[None]], axis=-1).reshape(
        M, -1
    )
    others = jnp.array([[j for j in range(M) if j != m] for m in range(M)], dtype=jnp.int32)
    other_pos = state.uav_pos[others].reshape(M, -1) / X if M > 1 else jnp.zeros((M, 0))
    own = jnp.concatenate(
        [
            _agent_index(M)[:, None],
            state.uav_pos / X,
            state.uav_vel / params.v_max_mps,
            state.target_pos / X,
        ],
        axis=-1,
    )
    return jnp.concatenate([own, other_pos, slots], axis=-1)


def observe(state: EnvState, params: EnvParams) -> Observations:
    """Both observations, the UAV's built from the last MU action (one-slot lag)."""
    return Observations(
        mu_observation(state, params), uav_observation(state, state.last_mu_action, params)
    )


def global_state(obs: Observations) -> Array:
    """S = [O_1, ..., O_U]: the concatenation of all observations (Sec. III-A)."""
    return jnp.concatenate([obs.mu.reshape(-1), obs.uav.reshape(-1)])


# --------------------------------------------------------------------------- one slot


def penalty(x: Array, zeta: Array | float, eta: Array | float) -> Array:
    """P(x, zeta, eta) = 2 - exp(-max((x - zeta)/eta, 0)): 1 inside the limit, -> 2 outside."""
    return 2.0 - jnp.exp(-jnp.maximum((x - zeta) / eta, 0.0))


def slot_metrics(key: Array, state: EnvState, actions: Actions, params: EnvParams) -> dict:
    """Play one slot's physics: every rate, latency, energy and violation, as a flat dict."""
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
    request = jnp.clip(actions.uav.cpu, 0.0, 1.0) * alpha  # [M, K]
    scale = 1.0 / jnp.maximum(1.0, jnp.sum(request, axis=1, keepdims=True))
    f_edge = params.uav_cpu_max_hz * jnp.sum(request * scale, axis=0)  # [K]
    j_uav = state.uav_decompress_cycles[serving]

    # Latencies, eqs. (19)-(24): the offloaded branch first, then the MU's DVFS meets the
    # deadline on both branches (item 12).
    t_off = compute.offload_latency(task, rho, eta, rate)
    t_dd = compute.decompression_latency(task, rho, eta, j_uav, f_edge)
    t_com = compute.edge_latency(task, rho, f_edge)
    t_edge = compute.edge_branch_latency(t_off, t_dd, t_com)
    f_mu = compute.mu_frequency(task, rho, eta, t_edge, params)
    t_loc = compute.local_latency(task, rho, f_mu)
    t_dc = compute.compression_latency(task, rho, eta, f_mu)
    latency = compute.total_latency(t_dc, t_loc, t_off, t_dd, t_com)

    # Energies, eqs. (25)-(30), (34)-(36).
    e_dc = energy.compression_energy(task, rho, eta, f_mu, params)
    e_loc = energy.local_energy(task, rho, f_mu, params)
    e_off = energy.transmit_energy(t_off, params)
    e_mu = e_loc + e_dc + e_off
    e_con = alpha @ energy.edge_compute_energy(task, rho, f_edge, params)
    e_dd = alpha @ energy.decompression_energy(task, rho, eta, j_uav, f_edge, params)
    flight = kinematics.fly(state.uav_pos, state.uav_vel, actions.uav.accel, params)
    e_fly = energy.flight_energy(flight.mean_speed, params)
    e_rad = energy.radar_energy(p_rad, params)
    e_uav = e_fly + e_dd + e_con + e_rad

    dist = kinematics.pairwise_distance(flight.pos)
    return {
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
        "latency_violation": latency > task.deadline * (1 + 1e-6),
        "radar_violation": r_rad < params.r_rad_min_bps * (1 - 1e-3),
        "collision": jnp.min(dist, axis=1) < params.d_min_m,
        "boundary_violation": flight.overshoot > 0,
        "objective": params.omega * jnp.sum(e_uav) + jnp.sum(e_mu),
        "_flight": flight,
    }


def rewards(state: EnvState, m: dict, params: EnvParams) -> Rewards:
    """MU reward eq. (40) and UAV reward eq. (44) with penalties (41), (45)-(48)."""
    alpha = m["alpha"]  # [M, K]
    n_served = jnp.sum(alpha, axis=1)  # |K_m|
    has = n_served > 0
    inv_n = jnp.where(has, 1.0 / jnp.maximum(n_served, 1.0), 0.0)

    # (41): latency penalty per MU; an unassociated MU's local latency counts (item 13).
    p_lat = penalty(m["latency"], state.task.deadline, state.task.deadline)
    uav_energy_of_mu = jnp.sum(alpha * m["e_uav"][:, None], axis=0)  # sum_m alpha e_m
    r_mu = -(params.omega * uav_energy_of_mu + m["e_mu"]) * p_lat

    # (44): average energy, distance to the served MUs' centroid, and the penalties.
    e_bar = inv_n * (alpha @ m["e_mu"]) + params.varpi * m["e_uav"]
    centroid_served = inv_n[:, None] * (alpha @ state.mu_pos)
    centroid = jnp.where(has[:, None], centroid_served, jnp.mean(state.mu_pos, axis=0))
    pos_next = m["_flight"].pos
    d_c = jnp.linalg.norm(pos_next - centroid, axis=-1)
    p_dist = penalty(d_c, params.d_th_m, params.area_side_m)
    p_t = jnp.where(has, inv_n * (alpha @ p_lat), 1.0)  # (45)
    d_uav = kinematics.pairwise_distance(pos_next)
    p_c = 1.0 + jnp.sum(penalty(params.d_min_m - d_uav, 0.0, params.d_min_m) - 1.0, axis=1)  # (46)
    p_o = 1.0 + m["overshoot"] / params.v_max_mps  # (47)
    shortfall = jnp.maximum(params.r_rad_min_bps - m["r_rad"], 0.0)
    p_r = 1.0 + shortfall / params.r_rad_min_bps  # (48)
    r_uav = -(params.k1 * e_bar + params.k2 * p_dist) * p_t * p_o * p_c * p_r
    return Rewards(r_mu, r_uav)


def step_env(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[Observations, EnvState, Rewards, Array, dict]:
    """One slot without auto-reset: (obs, next_state, rewards, done, info)."""
    k_ch, k_mob, k_task = jax.random.split(key, 3)
    m = slot_metrics(k_ch, state, actions, params)
    rew = rewards(state, m, params)
    flight = m.pop("_flight")
    mu_pos, mu_speed, mu_dir, mu_mean_dir = mobility.move(
        k_mob, state.mu_pos, state.mu_speed, state.mu_dir, state.mu_mean_dir, params
    )
    task, j_uav = draw_task(k_task, params)
    last = MUAction(
        jnp.asarray(actions.mu.assoc, jnp.int32),
        jnp.clip(actions.mu.rho, 0.0, 1.0),
        jnp.clip(actions.mu.eta, 0.0, 1.0),
    )
    nxt = EnvState(
        t=state.t + 1,
        uav_pos=flight.pos,
        uav_vel=flight.vel,
        target_pos=state.target_pos,
        mu_pos=mu_pos,
        mu_speed=mu_speed,
        mu_dir=mu_dir,
        mu_mean_dir=mu_mean_dir,
        task=task,
        uav_decompress_cycles=j_uav,
        last_mu_action=last,
    )
    done = nxt.t >= params.episode_length
    m["reward_mu"], m["reward_uav"] = rew.mu, rew.uav
    return observe(nxt, params), nxt, rew, done, m


def step(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[Observations, EnvState, Rewards, Array, dict]:
    """One slot with auto-reset: when the episode ends, the returned obs and state are
    those of a fresh episode; rewards, done and info belong to the finished slot."""
    k_step, k_reset = jax.random.split(key)
    obs, nxt, rew, done, info = step_env(k_step, state, actions, params)
    obs_r, state_r = reset(k_reset, params)
    pick = lambda a, b: jnp.where(done, a, b)  # noqa: E731
    return (
        jax.tree_util.tree_map(pick, obs_r, obs),
        jax.tree_util.tree_map(pick, state_r, nxt),
        rew,
        done,
        info,
    )


def random_actions(key: Array, params: EnvParams) -> Actions:
    """Uniformly random valid actions (bounds included with positive probability)."""
    K, M = params.num_mus, params.num_uavs
    ks = jax.random.split(key, 5)
    return Actions(
        MUAction(
            jax.random.randint(ks[0], (K,), 0, M + 1),
            jax.random.uniform(ks[1], (K,)),
            jax.random.uniform(ks[2], (K,)),
        ),
        UAVAction(
            kinematics.clip_norm(
                jax.random.uniform(ks[3], (M, 2), minval=-1, maxval=1) * params.a_max_mps2,
                params.a_max_mps2,
            ),
            jax.random.uniform(ks[4], (M, K)),
        ),
    )


def batch_reset(key: Array, params: EnvParams, num_envs: int) -> tuple[Observations, EnvState]:
    """`reset` for num_envs environments at once (leading axis N)."""
    return jax.vmap(reset, in_axes=(0, None))(jax.random.split(key, num_envs), params)


def batch_step(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[Observations, EnvState, Rewards, Array, dict[str, Any]]:
    """`step` (auto-reset) for a batch of environments: every input has a leading axis N."""
    n = state.t.shape[0]
    return jax.vmap(step, in_axes=(0, 0, 0, None))(jax.random.split(key, n), state, actions, params)
