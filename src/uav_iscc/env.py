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
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax import Array

from uav_iscc import spaces
from uav_iscc.params import EnvParams, choice_is, start_grid_cells
from uav_iscc.physics import comm, compute, energy, kinematics, mobility, radar, uplink
from uav_iscc.physics.compute import Task
from uav_iscc.runtime import traced_once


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


class MUObservation(NamedTuple):
    """Eq. (38) for the K MUs, by part, positions scaled by X; `flat` gives the vector an
    MLP sees. The last two parts are ours and empty (size 0) unless switched on
    (`obs_relative`, `obs_load`, `obs_uplink`). Shapes without batch axes."""

    index: Array  # [K, 1] k / (K - 1)
    task: Array  # [K, 5] Phi_k scaled (`task_features`)
    position: Array  # [K, 2] w_k / X
    uav_position: Array  # [K, M, 2] q_m / X of every UAV
    uav_offset: Array  # [K, M, 3] (q_m - w_k) / X and the 3-D distance / X (obs_relative)
    uav_load: Array  # [K, M, 1] share of the MUs that offloaded to m last slot (obs_load)
    uav_uplink: Array  # [K, M, 1] expected upload time u/(1 + u), u = D_k/(R_km T_k) (obs_uplink)


# What each `MUObservation` part of MU k reads of the OTHER MUs' state (docs/model.md,
# "Who knows what (observations)"): `EnvState` fields ("mu_pos", "task", "mu_speed", ...)
# and, of their last-slot action, "last_assoc", "last_rho", "last_eta". A part not named
# here reads nothing of the other MUs; a part that is off is empty and reads nothing.
# Eq. (38) allows none of them. tests/test_information.py changes one MU at a time and
# holds every part to this.
MU_PEER_INPUTS: dict[str, frozenset[str]] = {
    "uav_load": frozenset({"last_assoc"}),  # how many MUs chose each UAV last slot
    "uav_uplink": frozenset({"mu_pos", "last_assoc"}),  # last slot's offloaders interfere
}
# With `obs_uplink_source = "broadcast"` the interferers are last slot's transmitters, so
# an offloader's rho (0 or not) counts too.
BROADCAST_UPLINK_INPUTS = frozenset({"mu_pos", "last_assoc", "last_rho"})
# How each part of `MU_PEER_INPUTS`, and the association round's committed load, reaches
# MU k: a broadcast from each UAV m of what m knows under eq. (42) (its paired MUs, their
# tasks and actions) or measures at its own receiver (docs/model.md, "Who knows what").
BROADCASTS: dict[str, str] = {
    "uav_load": "UAV m's count |K_m| of the MUs it served last slot",
    "uav_uplink": (
        "UAV m's interference-plus-noise covariance at its receiver (W_R x W_R), measured"
        " over last slot's transmissions (obs_uplink_source = 'broadcast' only)"
    ),
    "committed_load": (
        "UAV m's running count and edge work of the MUs that chose it so far this slot"
        " (one broadcast per MU of the association round)"
    ),
}


class UAVOwn(NamedTuple):
    """The parts of eq. (42) about UAV m itself and the other UAVs ([M, ...])."""

    index: Array  # [M, 1] m / (M - 1)
    position: Array  # [M, 2] q_m / X
    velocity: Array  # [M, 2] v_m / v_max (ours: the UAV picks an acceleration)
    target: Array  # [M, 2] p_m / X (ours: it must meet R_min at this target)
    others: Array  # [M, M - 1, 2] q_-m / X
    target_offset: Array  # [M, 2] (p_m - q_m) / X (obs_relative, else [M, 0])


class MUSlots(NamedTuple):
    """What UAV m sees of each MU k (eq. (42)): zero unless k is in K_m ([M, K, ...])."""

    served: Array  # [M, K] alpha_{k,m}
    position: Array  # [M, K, 2] w_k / X
    task: Array  # [M, K, 5] Phi_k scaled
    rho: Array  # [M, K]
    eta: Array  # [M, K]
    offset: Array  # [M, K, 2] (w_k - q_m) / X (obs_relative, else [M, K, 0])


class UAVObservation(NamedTuple):
    own: UAVOwn
    mus: MUSlots


class Observations(NamedTuple):
    mu: MUObservation
    uav: UAVObservation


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


def _choose(pred: Any, if_true: Callable[[], Array], if_false: Callable[[], Array]) -> Array:
    """if_true() or if_false(): a Python branch for a concrete `pred` (a `choice_is` of
    concrete params), `lax.cond` for a traced one, so that one program serves both."""
    if isinstance(pred, bool):
        return if_true() if pred else if_false()
    return jax.lax.cond(pred, if_true, if_false)


def initial_uav_positions(key: Array, params: EnvParams) -> Array:
    """Fig. 11 starts: 'fixed' = a grid in the lower-left corner; 'random' = distinct
    cells of a G x G grid, jittered inside each cell so UAVs start >= d_min apart."""
    M = params.num_uavs

    def fixed() -> Array:
        n = math.ceil(math.sqrt(M))
        i = jnp.arange(M)
        grid = jnp.stack([i % n, i // n], axis=-1).astype(jnp.float32)
        return (grid + 0.5) * params.fixed_start_spacing_m

    def random() -> Array:
        g = start_grid_cells(M)
        k_cell, k_jit = jax.random.split(key)
        cells = jax.random.permutation(k_cell, g * g)[:M]
        corner = jnp.stack([cells % g, cells // g], axis=-1).astype(jnp.float32)
        size = params.area_side_m / g
        u = jax.random.uniform(k_jit, (M, 2))
        jitter = u * (size - params.d_min_m) + 0.5 * params.d_min_m
        return corner * size + jitter

    return _choose(choice_is(params, "uav_start", "fixed"), fixed, random)


def initial_mu_positions(key: Array, params: EnvParams) -> Array:
    """'uniform' over the area, or 'clustered' around num_clusters random centres.

    The centres are drawn K at a time and MU k joins centre k mod num_clusters, so
    num_clusters can be traced: under JAX's partitionable threefry (the default) the
    first n of K draws are the n draws of a draw of n."""
    K, X = params.num_mus, params.area_side_m
    k_u, k_c, k_n = jax.random.split(key, 3)

    def uniform() -> Array:
        return jax.random.uniform(k_u, (K, 2)) * X

    def clustered() -> Array:
        centres = (0.2 + 0.6 * jax.random.uniform(k_c, (K, 2))) * X
        pos = centres[jnp.arange(K) % params.num_clusters]
        pos = pos + params.cluster_std_m * jax.random.normal(k_n, (K, 2))
        return jnp.clip(pos, 0.0, X)

    return _choose(choice_is(params, "mu_layout", "uniform"), uniform, clustered)


@traced_once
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
#
# The env owns the observation layout: the named parts above, their bounds
# (`observation_space`) and their flat order (`flat`). Trainers, MADDPG's replay buffer
# and the PettingZoo wrapper read parts by name and never by offset.


def task_features(task: Task, params: EnvParams) -> Array:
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


def mu_position(state: EnvState, params: EnvParams) -> Array:
    """The MUs' positions scaled by X: [K, 2] (w_k / X of eqs. (38) and (42))."""
    return state.mu_pos / params.area_side_m


def _agent_index(n: int) -> Array:
    return jnp.arange(n) / max(n - 1, 1)


def _sized(part: Callable[[], Array], on: bool, lead: tuple[int, ...]) -> Array:
    """part(), or an empty last axis after the leading shape `lead` when the part is off.

    A part that is off is never traced, so a program without it holds none of its
    equations (the upload-time part alone is the uplink model's whole channel algebra)."""
    return part() if on else jnp.zeros((*lead, 0))


@traced_once
def mu_observation(state: EnvState, params: EnvParams) -> MUObservation:
    """Eq. (38): o_k = {k, Phi_k, q_m for all m, w_k}, positions scaled by X.

    With `obs_relative` each MU also sees every UAV's offset and distance from it, and
    with `obs_load` how many MUs offloaded to each UAV in the last slot (docs/model.md,
    item 20): what "nearest, least loaded" needs, independent of UAV indices. With
    `obs_uplink` each MU also sees how long uploading its whole task to each UAV would take,
    as a share u of its deadline squashed to u/(1 + u) (`uplink_share`).
    """
    K, M, X = params.num_mus, params.num_uavs, params.area_side_m
    uav = jnp.broadcast_to(state.uav_pos / X, (K, M, 2))

    def offset() -> Array:
        dxy = uav - mu_position(state, params)[:, None, :]
        dist = jnp.sqrt(jnp.sum(dxy**2, -1, keepdims=True) + (params.altitude_m / X) ** 2)
        return jnp.concatenate([dxy, dist], -1)

    def load() -> Array:
        serving, offloads = association(state.last_mu_action, params)
        share = jnp.sum(membership(serving, offloads, params), axis=1) / K  # [M]
        return jnp.broadcast_to(share[None, :, None], (K, M, 1))

    return MUObservation(
        index=_agent_index(K)[:, None],
        task=task_features(state.task, params),
        position=mu_position(state, params),
        uav_position=uav,
        uav_offset=_sized(offset, params.obs_relative, (K, M)),
        uav_load=_sized(load, params.obs_load, (K, M)),
        uav_uplink=_sized(
            lambda: uplink_share(state, params)[..., None], params.obs_uplink, (K, M)
        ),
    )


def uplink_share(state: EnvState, params: EnvParams) -> Array:
    """u/(1 + u) [K, M] with u = D_k / (R_km T_k): MU k's whole-task upload time to UAV m
    (eq. (21) at tau = 1) over its deadline, at an expected-channel rate proxy R_km with
    last slot's offloading MUs as the interferers, before the slot's channels are drawn.

    `obs_uplink_source = "state"`: `uplink.estimated_rates` from every MU's position and
    association, with SIC order (not an MU's knowledge under eq. (38)). "broadcast": from
    each UAV's broadcast of the interference-plus-noise covariance at its receiver
    (`uplink.interference_covariance`, last slot's transmitters, rho > 0) and MU k's own
    position (`uplink.broadcast_rates`, no SIC gain; docs/model.md, "Who knows what").

    Where the proxy is not finite it counts as no uplink (u/(1 + u) -> 1): with the UAVs
    (nearly) at one point, their radar signals at each other make the noise-plus-radar
    covariance of `uplink.uplink_model` ~1e8 and not positive definite in float32, and its
    Cholesky (`linalg.inverse_quadratic_form`) returns inf or NaN. A NaN observation once
    stopped MADDPG: one such transition in the replay buffer made every weight NaN."""
    model = uplink.uplink_model(state.mu_pos, state.uav_pos, state.target_pos, params)
    serving, offloads = association(state.last_mu_action, params)
    assoc = jnp.where(offloads, serving + 1, 0)
    if params.obs_uplink_source == "broadcast":
        transmits = offloads & (state.last_mu_action.rho > 0)
        stream = uplink.streams(model, assoc)
        heard = uplink.interference_covariance(model, stream, transmits)  # each UAV's broadcast
        rate = uplink.broadcast_rates(model, heard, stream, transmits, params)
    else:
        rate = uplink.rate_table(model, assoc, offloads, params)  # [K, M]
    rate = jnp.where(jnp.isfinite(rate), rate, 0.0)
    u = state.task.bits[:, None] / (jnp.maximum(rate, 1.0) * state.task.deadline[:, None])
    return u / (1.0 + u)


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


def uav_own_observation(state: EnvState, params: EnvParams) -> UAVOwn:
    """The MU-independent parts of eq. (42): index, position, velocity, target, others."""
    M, X = params.num_uavs, params.area_side_m
    others = jnp.array([[j for j in range(M) if j != m] for m in range(M)], dtype=jnp.int32)
    other_pos = state.uav_pos[others] / X if M > 1 else jnp.zeros((M, 0, 2))
    return UAVOwn(
        index=_agent_index(M)[:, None],
        position=state.uav_pos / X,
        velocity=state.uav_vel / params.v_max_mps,
        target=state.target_pos / X,
        others=other_pos.reshape(M, M - 1, 2),
        target_offset=_sized(
            lambda: (state.target_pos - state.uav_pos) / X, params.obs_relative, (M,)
        ),
    )


def mu_slots(own: UAVOwn, position: Array, task: Array, mu: MUAction, params: EnvParams) -> MUSlots:
    """Eq. (42)'s w_k, Phi_k, rho_k, eta_k for k in K_m, from the MUs' scaled positions
    [K, 2] and task features [K, 5] (the `MUObservation` parts of those names) and the MU
    action; zero for MUs not paired with m.

    `uav_observation` builds phase 2 with it, and MADDPG's replay buffer rebuilds stored
    UAV observations with it (it keeps only `UAVOwn` and the MU observations).
    """
    serving, offloads = association(mu, params)
    alpha = membership(serving, offloads, params)  # [M, K]
    a2 = alpha[..., None]
    return MUSlots(
        served=alpha,
        position=a2 * position[None],
        task=a2 * task[None],
        rho=alpha * jnp.clip(mu.rho, 0, 1)[None],
        eta=alpha * jnp.clip(mu.eta, 0, 1)[None],
        offset=_sized(
            lambda: a2 * (position[None, :, :] - own.position[:, None, :]),
            params.obs_relative,
            alpha.shape,
        ),
    )


@traced_once
def uav_observation(state: EnvState, mu: MUAction, params: EnvParams) -> UAVObservation:
    """Eq. (42): o_{K+m} = {m, w_k, Phi_k, q_m, q_-m, rho_k, eta_k for k in K_m}.

    Fixed shapes: a slot per MU, zeroed with served = 0 for MUs not paired with m. Added to
    the paper's list: the UAV's velocity (it chooses an acceleration) and its sensing
    target's position (it must meet R_min); with `obs_relative` also the offsets to its
    target and to its MUs.
    """
    own = uav_own_observation(state, params)
    return UAVObservation(
        own,
        mu_slots(own, mu_position(state, params), task_features(state.task, params), mu, params),
    )


def observe(state: EnvState, params: EnvParams) -> Observations:
    """Both observations, the UAV's built from the last MU action (one-slot lag)."""
    return Observations(
        mu_observation(state, params), uav_observation(state, state.last_mu_action, params)
    )


def _rows(x: Array, lead: int) -> Array:
    """Merge every axis after the first `lead` into one."""
    return x.reshape(*x.shape[:lead], -1)


def flat(obs: MUObservation | UAVObservation) -> Array:
    """The vector of each agent, [..., K or M, D]: the parts in their declared order, for
    the UAV its own parts, then one 10-wide slot per MU (served, position, task, rho, eta),
    then the optional parts. With the optional parts off this is the paper's layout:
    MU [k, Phi_k (5), w_k, q_1 .. q_M], UAV [m, q_m, v_m, p_m, q_-m, K slots]."""
    if isinstance(obs, MUObservation):
        lead = obs.index.ndim - 1  # batch axes plus the agent axis
        return jnp.concatenate(
            [obs.index, obs.task, obs.position]
            + [
                _rows(x, lead)
                for x in (obs.uav_position, obs.uav_offset, obs.uav_load, obs.uav_uplink)
            ],
            axis=-1,
        )
    own, mus = obs
    lead = own.index.ndim - 1
    parts = [own.index, own.position, own.velocity, own.target, _rows(own.others, lead)]
    parts += [_rows(_slot_rows(mus), lead), own.target_offset, _rows(mus.offset, lead)]
    return jnp.concatenate(parts, axis=-1)


def _slot_rows(mus: MUSlots) -> Array:
    """The paper's 10 features of each MU slot: served, position, task, rho, eta."""
    return jnp.concatenate(
        [mus.served[..., None], mus.position, mus.task, mus.rho[..., None], mus.eta[..., None]],
        axis=-1,
    )


def mu_parts(obs: MUObservation) -> tuple[Array, Array]:
    """(own [..., K, 8], pair [..., K, M, F]): what is about MU k itself (index, task,
    position) and what is about each (MU k, UAV m) pair (q_m, and with the optional parts
    the offset, distance, load and upload time), for actors shared over UAVs."""
    own = jnp.concatenate([obs.index, obs.task, obs.position], axis=-1)
    pair = (obs.uav_position, obs.uav_offset, obs.uav_load, obs.uav_uplink)
    return own, jnp.concatenate(pair, axis=-1)


# The association round (MAPPO's `assoc = "sequential"`, docs/learning.md): MUs choose
# their UAV one after another in index order, and UAV m broadcasts what the MUs before k
# have committed to it.
COMMITTED_FEATURES = 2  # per (MU k, UAV m): MUs so far x M / K, their edge work / f_m^max
# What MU k's `committed_load` reads of the MUs j < k (this slot's choice and the task
# features behind `edge_work`), and nothing of the MUs after it; tests/test_information.py.
COMMITTED_PEER_INPUTS = frozenset({"assoc", "rho", "task"})


def edge_work(task: Array, params: EnvParams) -> Array:
    """D_k C_k / (T_k f_max) [..., K] from the scaled task features [..., K, 5]
    (`task_features`): the share of a UAV's CPU that MU k's whole task would need if its
    edge part could use the whole deadline, a lower bound on what offloading it costs m."""
    bits = task[..., 0] * params.task_bits_max
    cycles = task[..., 1] * params.cycles_per_bit_max
    deadline = task[..., 4] * params.slot_s
    return bits * cycles / (deadline * params.uav_cpu_max_hz)


def load_features(count: Array, work: Array, params: EnvParams) -> Array:
    """[..., M, 2] from the MUs committed to each UAV [..., M] and their committed edge
    work (sum of rho_j `edge_work`_j) [..., M]."""
    scale = params.num_uavs / params.num_mus
    return jnp.stack([count * scale, work], axis=-1)


def commitment(assoc: Array, rho: Array, work: Array, params: EnvParams) -> tuple[Array, Array]:
    """What MUs commit to each UAV by their choices assoc [...] (0 local, m + 1 UAV m),
    offload ratios rho [...] and `edge_work` [...]: (one MU per chosen UAV [..., M], its
    rho x edge work there [..., M]); `load_features` of their sums is what later MUs see."""
    hot = (assoc[..., None] == jnp.arange(1, params.num_uavs + 1)).astype(jnp.float32)
    return hot, hot * (rho * work)[..., None]


def committed_load(assoc: Array, rho: Array, work: Array, params: EnvParams) -> Array:
    """What each MU sees in the association round [..., K, M, 2], from every MU's choice
    assoc [..., K], offload ratio rho [..., K] and `edge_work` [..., K]: for MU k, the
    `load_features` of the `commitment` of the MUs j < k."""
    before = lambda x: jnp.cumsum(x, axis=-2) - x  # noqa: E731  # exclusive prefix over k
    count, work_m = commitment(assoc, rho, work, params)
    return load_features(before(count), before(work_m), params)


def uav_parts(obs: UAVObservation) -> tuple[Array, Array, Array]:
    """(own [..., M, D], slots [..., M, K, F], served [..., M, K]): UAV m's own parts with
    the other UAVs' positions, and one feature row per MU slot, for actors shared over MUs."""
    o, mus = obs
    lead = o.index.ndim - 1
    own = jnp.concatenate(
        [o.index, o.position, o.velocity, o.target, o.target_offset, _rows(o.others, lead)], -1
    )
    return own, jnp.concatenate([_slot_rows(mus), mus.offset], axis=-1), mus.served


def global_state(obs: Observations) -> Array:
    """S = [O_1, ..., O_U]: the concatenation of all flat observations (Sec. III-A)."""
    return jnp.concatenate([flat(obs.mu).reshape(-1), flat(obs.uav).reshape(-1)])


def observation_space(params: EnvParams) -> tuple[spaces.Tuple, spaces.Tuple]:
    """(MU space, UAV space): a Box per named part, for all agents of the type ([K, ...],
    [M, ...]); `flat_observation_space` gives the flat Box of each agent's vector."""
    K, M = params.num_mus, params.num_uavs
    p = params
    t_lo = [
        p.task_bits_min / p.task_bits_max,
        p.cycles_per_bit_min / p.cycles_per_bit_max,
        p.compress_cycles_min / p.compress_cycles_max,
        p.compress_ratio_min,
        p.deadline_min_s / p.slot_s,
    ]
    t_hi = [1.0, 1.0, 1.0, p.compress_ratio_max, p.deadline_max_s / p.slot_s]
    rel, load, up = 3 if p.obs_relative else 0, 1 if p.obs_load else 0, 1 if p.obs_uplink else 0
    h = p.altitude_m / p.area_side_m
    box = spaces.Box.of
    mu = MUObservation(
        index=box(0.0, 1.0, (K, 1)),
        task=box(t_lo, t_hi, (K, 5)),
        position=box(0.0, 1.0, (K, 2)),
        uav_position=box(0.0, 1.0, (K, M, 2)),
        uav_offset=box(
            [-1.0, -1.0, h][:rel], [1.0, 1.0, math.sqrt(2.0 + h * h)][:rel], (K, M, rel)
        ),
        uav_load=box(0.0, 1.0, (K, M, load)),
        uav_uplink=box(0.0, 1.0, (K, M, up)),
    )
    r2 = 2 if p.obs_relative else 0
    own = UAVOwn(
        index=box(0.0, 1.0, (M, 1)),
        position=box(0.0, 1.0, (M, 2)),
        velocity=box(-1.0, 1.0, (M, 2)),  # ||v|| <= v_max, so each component
        target=box(0.0, 1.0, (M, 2)),
        others=box(0.0, 1.0, (M, M - 1, 2)),
        target_offset=box(-1.0, 1.0, (M, r2)),
    )
    slots = MUSlots(  # masked slots are all zero, so every lower bound is at most 0
        served=box(0.0, 1.0, (M, K)),
        position=box(0.0, 1.0, (M, K, 2)),
        task=box(0.0, t_hi, (M, K, 5)),
        rho=box(0.0, 1.0, (M, K)),
        eta=box(0.0, 1.0, (M, K)),
        offset=box(-1.0, 1.0, (M, K, r2)),
    )
    return (
        spaces.Tuple(mu, MUObservation),
        spaces.Tuple(
            UAVObservation(spaces.Tuple(own, UAVOwn), spaces.Tuple(slots, MUSlots)), UAVObservation
        ),
    )


def flat_observation_space(params: EnvParams) -> tuple[spaces.Box, spaces.Box]:
    """The Box of the flat vectors (`flat`), [K, D_mu] and [M, D_uav]."""
    mu, uav = observation_space(params)
    out = []
    for s in (mu, uav):
        low, high = (np.asarray(x) for x in _flat_bounds(_unpack(s, 0), _unpack(s, 1)))
        out.append(spaces.Box(low, high, low.shape))
    return out[0], out[1]


# One program per observation layout (not a compile per array operation, op by op).
_flat_bounds = jax.jit(lambda low, high: (flat(low), flat(high)))


def _unpack(space: spaces.Tuple, i: int) -> Any:
    """The NamedTuple of low (i = 0) or high (i = 1) arrays of a Tuple of Boxes."""
    parts = [
        _unpack(s, i) if isinstance(s, spaces.Tuple) else np.asarray(s[i]) for s in space.spaces
    ]
    return space.cls(*parts)


def obs_sizes(params: EnvParams) -> tuple[int, int]:
    """(D_mu, D_uav): the lengths of the flat MU and UAV vectors (from shapes alone)."""
    mu, uav = (jax.eval_shape(flat, _unpack(s, 0)) for s in observation_space(params))
    return mu.shape[-1], uav.shape[-1]


def action_space(params: EnvParams) -> tuple[spaces.Tuple, spaces.Tuple]:
    """(MU space, UAV space) for all agents of each type: MUAction(assoc in 0..M, rho and
    eta in [0, 1]) [K], UAVAction(accel in [-a_max, a_max]^2 (the env then scales the norm
    to a_max), cpu requests in [0, 1]) [M, ...]."""
    K, M, a = params.num_mus, params.num_uavs, params.a_max_mps2
    mu = MUAction(
        spaces.Discrete(M + 1, (K,)), spaces.Box.of(0.0, 1.0, (K,)), spaces.Box.of(0.0, 1.0, (K,))
    )
    uav = UAVAction(spaces.Box.of(-a, a, (M, 2)), spaces.Box.of(0.0, 1.0, (M, K)))
    return spaces.Tuple(mu, MUAction), spaces.Tuple(uav, UAVAction)


# --------------------------------------------------------------------------- one slot


def penalty(x: Array, zeta: Array | float, eta: Array | float) -> Array:
    """P(x, zeta, eta) = 2 - exp(-max((x - zeta)/eta, 0)): 1 inside the limit, -> 2 outside."""
    return 2.0 - jnp.exp(-jnp.maximum((x - zeta) / eta, 0.0))


def sanitize_actions(actions: Actions, params: EnvParams) -> tuple[Actions, Array, Array]:
    """The functional API's answer to actions outside `action_space` (docs/model.md):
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


def edge_frequencies(
    cpu: Array,
    alpha: Array,
    task: Task,
    rho: Array,
    eta: Array,
    j_uav: Array,
    t_off: Array,
    params: EnvParams,
) -> Array:
    """Each MU's edge frequency f^e_k [K] from its UAV's CPU action cpu [M, K] (item 14).

    `cpu_shares = "request"` (the paper's reading): the numbers are requests in units of
    f_m^max, scaled down together only when they oversubscribe it.
    `cpu_shares = "least_energy"` (ours, the `tuned` preset): the number r_k raises the MU's
    least-energy edge frequency L_k / y_k (its edge cycles over the edge time of
    `compute.least_energy_edge_time`, which meets the deadline): f_k = (1 + r_k) L_k / y_k,
    from just that frequency (r = 0) to twice it (r = 1, a faster edge and more time for the
    MU's compression). When they exceed f_m^max, `admit` keeps the most MUs on time.
    Entries of MUs a UAV does not serve are ignored either way.
    """
    request = jnp.clip(cpu, 0.0, 1.0) * alpha  # [M, K]
    f_max = params.uav_cpu_max_hz
    if params.cpu_shares == "least_energy":
        load = compute.edge_cycles(task, rho, eta, j_uav)  # [K]
        budget = task.deadline * (1.0 - 1e-4) - t_off
        y = compute.least_energy_edge_time(task, rho, eta, load, budget, params)
        # No edge work, or none that can finish (no time left after offloading): no CPU.
        need = jnp.where((load > 0) & (y > 0), load / jnp.where(y > 0, y, 1.0), 0.0)
        want = alpha * (1.0 + request) * jnp.minimum(need, f_max)[None, :]  # [M, K]
        return admit(want, alpha * need[None, :] * (load > 0)[None, :], f_max)
    scale = 1.0 / jnp.maximum(1.0, jnp.sum(request, axis=1, keepdims=True))
    return f_max * jnp.sum(request * scale, axis=0)


def admit(want: Array, need: Array, f_max: Array | float) -> Array:
    """Frequencies [K] from each UAV's wanted frequencies want [M, K] (0 off its MUs) when
    they may exceed f_max: MUs are admitted in order of least need (which keeps the most
    MUs on time), each getting its wanted frequency, or at least its need, while it fits;
    the rest share what is left in proportion to their need (they will be late).
    Without oversubscription every MU gets what it wanted."""
    order = jnp.argsort(jnp.where(need > 0, need, jnp.inf), axis=1)  # [M, K]
    need_s = jnp.take_along_axis(need, order, axis=1)
    want_s = jnp.take_along_axis(want, order, axis=1)
    fits = jnp.cumsum(need_s, axis=1) <= f_max * (1.0 + 1e-6)  # admitted at their need
    base = jnp.where(fits, need_s, 0.0)
    left = jnp.maximum(f_max - jnp.sum(base, axis=1, keepdims=True), 0.0)
    extra_want = jnp.where(fits, want_s - need_s, 0.0)  # admitted MUs' extra (1 + r) x
    grant = jnp.minimum(1.0, left / jnp.maximum(jnp.sum(extra_want, axis=1, keepdims=True), 1e-9))
    given = base + grant * extra_want
    left = jnp.maximum(f_max - jnp.sum(given, axis=1, keepdims=True), 0.0)
    late = jnp.where(~fits, need_s, 0.0)
    given = given + left * late / jnp.maximum(jnp.sum(late, axis=1, keepdims=True), 1e-9)
    f = jnp.zeros_like(want).at[jnp.arange(want.shape[0])[:, None], order].set(given)
    return jnp.sum(f, axis=0)


def slot_metrics(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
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
    f_edge = edge_frequencies(actions.uav.cpu, alpha, task, rho, eta, j_uav, t_off, params)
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
    e_con_k = energy.edge_compute_energy(task, rho, f_edge, params)  # MU k's term of (29)
    e_dd_k = energy.decompression_energy(task, rho, eta, j_uav, f_edge, params)  # of (30)
    e_con, e_dd = alpha @ e_con_k, alpha @ e_dd_k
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
        "latency_violation": latency > task.deadline * (1 + 1e-6),
        "radar_violation": r_rad < params.r_rad_min_bps * (1 - 1e-3),
        "collision": jnp.min(dist, axis=1) < params.d_min_m,
        "boundary_violation": flight.overshoot > 0,
        "objective": params.omega * jnp.sum(e_uav) + jnp.sum(e_mu),
        "invalid_action_mu": bad_mu,
        "invalid_action_uav": bad_uav,
    }, flight


def rewards(
    state: EnvState, info: dict[str, Array], flight: kinematics.Flight, params: EnvParams
) -> Rewards:
    """MU reward eq. (40) and UAV reward eq. (44) with penalties (41), (45)-(48)."""
    alpha = info["alpha"]  # [M, K]
    n_served = jnp.sum(alpha, axis=1)  # |K_m|
    has = n_served > 0
    inv_n = jnp.where(has, 1.0 / jnp.maximum(n_served, 1.0), 0.0)

    # (41): latency penalty per MU; an unassociated MU's local latency counts (item 13).
    p_lat = penalty(info["latency"], state.task.deadline, state.task.deadline)
    uav_energy_of_mu = jnp.sum(alpha * info["e_uav"][:, None], axis=0)  # sum_m alpha e_m
    r_mu = -(params.omega * uav_energy_of_mu + info["e_mu"]) * p_lat

    # (44): average energy, distance to the served MUs' centroid, and the penalties.
    e_bar = inv_n * (alpha @ info["e_mu"]) + params.varpi * info["e_uav"]
    centroid_served = inv_n[:, None] * (alpha @ state.mu_pos)
    centroid = jnp.where(has[:, None], centroid_served, jnp.mean(state.mu_pos, axis=0))
    pos_next = flight.pos
    d_c = jnp.linalg.norm(pos_next - centroid, axis=-1)
    p_dist = penalty(d_c, params.d_th_m, params.area_side_m)
    p_t = jnp.where(has, inv_n * (alpha @ p_lat), 1.0)  # (45)
    d_uav = kinematics.pairwise_distance(pos_next)
    p_c = 1.0 + jnp.sum(penalty(params.d_min_m - d_uav, 0.0, params.d_min_m) - 1.0, axis=1)  # (46)
    p_o = 1.0 + info["overshoot"] / params.v_max_mps  # (47)
    p_r = 1.0 + radar_shortfall(info["r_rad"], params)  # (48)
    r_uav = -(params.k1 * e_bar + params.k2 * p_dist) * p_t * p_o * p_c * p_r
    if params.reward == "tuned":
        return tuned_rewards(info, p_c, params)
    return Rewards(r_mu, r_uav)


def tuned_rewards(info: dict[str, Array], p_c: Array, params: EnvParams) -> Rewards:
    """This project's rewards (`reward = "tuned"`, docs/learning.md): the objective (37a)
    split by who controls what, with additive penalties in joules that bind.

    MU k: r_k = -(e_k + omega e^edge_k) - c_T [late_k], its own energy and the edge energy
    it causes (29)-(30); with `late_peer_weight` w the last term is c_T ([late_k] + w n_k),
    n_k the number of the other MUs of k's UAV that are late.
    UAV m: r_m = -(omega e_m + (1/M) sum_k (e_k + c_T [late_k]))
    - c_R (R_min - R_rad)^+ / R_min - c_O overshoot / v_max - c_C (P_C - 1): its own
    weighted energy, an equal share of every MU's energy and lateness (its position sets
    rates, its CPU shares deadlines; charging only its own MUs would pay a UAV to fly away
    from them), and the sensing, boundary and collision penalties.
    """
    late = info["latency_violation"].astype(jnp.float32)
    mu_cost = jnp.mean(info["e_mu"] + params.penalty_latency_j * late) * (
        params.num_mus / params.num_uavs
    )
    late_mu = late_credit(late, info["alpha"], params)
    r_mu = -(info["e_mu"] + params.omega * info["e_edge_mu"]) - params.penalty_latency_j * late_mu
    shortfall = radar_shortfall(info["r_rad"], params)
    r_uav = -(params.omega * info["e_uav"] + mu_cost)
    r_uav = r_uav - params.penalty_radar_j * shortfall
    r_uav = r_uav - params.penalty_boundary_j * info["overshoot"] / params.v_max_mps
    r_uav = r_uav - params.penalty_collision_j * (p_c - 1.0)
    return Rewards(r_mu, r_uav)


def late_credit(late: Array, alpha: Array, params: EnvParams) -> Array:
    """MU k's share of the slot's lateness [K] (`tuned_rewards`' late term, and the MU's
    latency cost of `algos.lagrangian`): its own lateness late_k (0/1) plus
    `late_peer_weight` x the number of the other MUs of its UAV that are late (at a full
    UAV, one MU's load makes another late); alpha [M, K] is the slot's membership."""
    peers = alpha.T @ (alpha @ late) - jnp.sum(alpha, axis=0) * late  # [K]
    return late + params.late_peer_weight * peers


def radar_shortfall(r_rad: Array, params: EnvParams) -> Array:
    """(R_min - R_rad)^+ / R_min per UAV [M]: 0 when the sensing constraint holds, 1 at
    R_rad = 0 (the paper's (48) less its 1, `tuned_rewards`' radar term, and the UAV's
    radar cost of `algos.lagrangian`)."""
    return jnp.maximum(params.r_rad_min_bps - r_rad, 0.0) / params.r_rad_min_bps


@traced_once
def _next_state(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[EnvState, Rewards, Array, dict[str, Array]]:
    """One slot without reset: (next state, rewards, done, info)."""
    k_ch, k_mob, k_task = jax.random.split(key, 3)
    info, flight = slot_metrics(k_ch, state, actions, params)
    actions, _, _ = sanitize_actions(actions, params)
    rew = rewards(state, info, flight, params)
    mu_pos, mu_speed, mu_dir, mu_mean_dir = mobility.move(
        k_mob, state.mu_pos, state.mu_speed, state.mu_dir, state.mu_mean_dir, params
    )
    task, j_uav = draw_task(k_task, params)
    last = actions.mu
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
    info["reward_mu"], info["reward_uav"] = rew.mu, rew.uav
    return nxt, rew, done, info


def step_env(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[Observations, EnvState, Rewards, Array, dict]:
    """One slot without auto-reset: (obs, next_state, rewards, done, info).

    `done` is a time limit (truncation after `episode_length` slots): the MDP has no
    terminal states, so a learner bootstraps from the state the slot ended in.
    """
    nxt, rew, done, info = _next_state(key, state, actions, params)
    return observe(nxt, params), nxt, rew, done, info


def step_states(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[EnvState, EnvState, Rewards, Array, dict]:
    """One slot with auto-reset, keeping the state it ended in:
    (final state, next state, rewards, done, info). The next state is a fresh episode's
    when `done` (a truncation), else the final state; same keys and values as `step`."""
    k_step, k_reset = jax.random.split(key)
    final, rew, done, info = _next_state(k_step, state, actions, params)
    _, state_r = reset(k_reset, params)
    return final, _restart(done, state_r, final), rew, done, info


def _restart(done: Array, fresh: EnvState, final: EnvState) -> EnvState:
    """The fresh episode's state where `done`, else the final state."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), fresh, final)


def step(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[Observations, EnvState, Rewards, Array, dict]:
    """One slot with auto-reset: when the episode ends (a truncation), the returned obs and
    state are those of a fresh episode; rewards, done and info belong to the finished slot."""
    _, nxt, rew, done, info = step_states(key, state, actions, params)
    return observe(nxt, params), nxt, rew, done, info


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
    return batch_reset_keys(jax.random.split(key, num_envs), params)


def batch_reset_keys(keys: Array, params: EnvParams) -> tuple[Observations, EnvState]:
    """`reset` with one key per environment: keys [N]."""
    return jax.vmap(reset, in_axes=(0, None))(keys, params)


def batch_step(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[Observations, EnvState, Rewards, Array, dict[str, Any]]:
    """`step` (auto-reset) for a batch of environments: every input has a leading axis N."""
    _, nxt, rew, done, info = batch_step_states(key, state, actions, params)
    return jax.vmap(observe, in_axes=(0, None))(nxt, params), nxt, rew, done, info


def batch_step_states(
    key: Array, state: EnvState, actions: Actions, params: EnvParams
) -> tuple[EnvState, EnvState, Rewards, Array, dict[str, Any]]:
    """`step_states` for a batch of environments (leading axis N), with the same keys and
    values. The fresh episodes are drawn only in a slot where some environment is done
    (`lax.cond`): an episode's other slots skip the reset, which `step_states` draws every
    slot under `vmap`."""
    n = state.t.shape[0]
    k_step, k_reset = jnp.moveaxis(jax.vmap(jax.random.split)(jax.random.split(key, n)), 1, 0)
    final, rew, done, info = jax.vmap(_next_state, in_axes=(0, 0, 0, None))(
        k_step, state, actions, params
    )

    def restart() -> EnvState:
        _, fresh = batch_reset_keys(k_reset, params)
        return jax.vmap(_restart)(done, fresh, final)

    nxt = jax.lax.cond(jnp.any(done), restart, lambda: final)
    return final, nxt, rew, done, info
