"""What the agents observe (eqs. (38), (42)) and the observation spaces.

K MU agents and M UAV agents act in two phases per slot (Algorithm 1):

1. every MU observes `mu_observation(state)` and picks (association, rho, eta);
2. every UAV observes `uav_observation(state, mu_action)`, which holds the rho and eta
   of its paired MUs, and picks (acceleration, CPU shares).

This module owns the observation layout: the named parts, their bounds
(`observation_space`) and their flat order (`flat`, `mu_parts`, `uav_parts`). Trainers,
MADDPG's replay buffer and the PettingZoo wrapper read parts by name and never by
offset, so adding a part touches this module alone. All shapes are fixed by (K, M):
per-UAV quantities over "its" MUs are [M, K] arrays masked by association.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from uav_iscc import spaces
from uav_iscc.design import EnvSpec
from uav_iscc.mdp import EnvState, MUAction
from uav_iscc.physics import uplink
from uav_iscc.physics.compute import Task
from uav_iscc.runtime import traced_once
from uav_iscc.slot import association, membership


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
# How each part of `MU_PEER_INPUTS`, and the association round's committed load
# (`algos.association.committed_load`), reaches MU k: a broadcast from each UAV m of what
# m knows under eq. (42) (its paired MUs, their tasks and actions) or measures at its own
# receiver (docs/model.md, "Who knows what").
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


def task_features(task: Task, params: EnvSpec) -> Array:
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


def _mu_position(state: EnvState, params: EnvSpec) -> Array:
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
def mu_observation(state: EnvState, params: EnvSpec) -> MUObservation:
    """Eq. (38): o_k = {k, Phi_k, q_m for all m, w_k}, positions scaled by X.

    With `obs_relative` each MU also sees every UAV's offset and distance from it, and
    with `obs_load` how many MUs offloaded to each UAV in the last slot (docs/model.md,
    item 20): what "nearest, least loaded" needs, independent of UAV indices. With
    `obs_uplink` each MU also sees how long uploading its whole task to each UAV would take,
    as a share u of its deadline squashed to u/(1 + u) (`_uplink_share`).
    """
    K, M, X = params.num_mus, params.num_uavs, params.area_side_m
    uav = jnp.broadcast_to(state.uav_pos / X, (K, M, 2))

    def offset() -> Array:
        dxy = uav - _mu_position(state, params)[:, None, :]
        dist = jnp.sqrt(jnp.sum(dxy**2, -1, keepdims=True) + (params.altitude_m / X) ** 2)
        return jnp.concatenate([dxy, dist], -1)

    def load() -> Array:
        serving, offloads = association(state.last_mu_action, params)
        share = jnp.sum(membership(serving, offloads, params), axis=1) / K  # [M]
        return jnp.broadcast_to(share[None, :, None], (K, M, 1))

    return MUObservation(
        index=_agent_index(K)[:, None],
        task=task_features(state.task, params),
        position=_mu_position(state, params),
        uav_position=uav,
        uav_offset=_sized(offset, params.design.obs_relative, (K, M)),
        uav_load=_sized(load, params.design.obs_load, (K, M)),
        uav_uplink=_sized(
            lambda: _uplink_share(state, params)[..., None], params.design.obs_uplink, (K, M)
        ),
    )


def _uplink_share(state: EnvState, params: EnvSpec) -> Array:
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
    if params.design.obs_uplink_source == "broadcast":
        transmits = offloads & (state.last_mu_action.rho > 0)
        stream = uplink.streams(model, assoc)
        heard = uplink.interference_covariance(model, stream, transmits)  # each UAV's broadcast
        rate = uplink.broadcast_rates(model, heard, stream, transmits, params)
    else:
        rate = uplink.rate_table(model, assoc, offloads, params)  # [K, M]
    rate = jnp.where(jnp.isfinite(rate), rate, 0.0)
    u = state.task.bits[:, None] / (jnp.maximum(rate, 1.0) * state.task.deadline[:, None])
    return u / (1.0 + u)


def uav_own_observation(state: EnvState, params: EnvSpec) -> UAVOwn:
    """The MU-independent parts of eq. (42): index, position, velocity, target, others."""
    M, X = params.num_uavs, params.area_side_m
    # Row m: every UAV index but m, ascending (j < m as is, j >= m shifted up by one);
    # built in numpy, not from a Python list of M (M - 1) ints.
    j = np.arange(max(M - 1, 0), dtype=np.int32)[None, :]
    others = j + (j >= np.arange(M, dtype=np.int32)[:, None])
    other_pos = state.uav_pos[others] / X if M > 1 else jnp.zeros((M, 0, 2))
    return UAVOwn(
        index=_agent_index(M)[:, None],
        position=state.uav_pos / X,
        velocity=state.uav_vel / params.v_max_mps,
        target=state.target_pos / X,
        others=other_pos.reshape(M, M - 1, 2),
        target_offset=_sized(
            lambda: (state.target_pos - state.uav_pos) / X, params.design.obs_relative, (M,)
        ),
    )


def mu_slots(own: UAVOwn, position: Array, task: Array, mu: MUAction, params: EnvSpec) -> MUSlots:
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
            params.design.obs_relative,
            alpha.shape,
        ),
    )


@traced_once
def uav_observation(state: EnvState, mu: MUAction, params: EnvSpec) -> UAVObservation:
    """Eq. (42): o_{K+m} = {m, w_k, Phi_k, q_m, q_-m, rho_k, eta_k for k in K_m}.

    Fixed shapes: a slot per MU, zeroed with served = 0 for MUs not paired with m. Added to
    the paper's list: the UAV's velocity (it chooses an acceleration) and its sensing
    target's position (it must meet R_min); with `obs_relative` also the offsets to its
    target and to its MUs.
    """
    own = uav_own_observation(state, params)
    return UAVObservation(
        own,
        mu_slots(own, _mu_position(state, params), task_features(state.task, params), mu, params),
    )


def observe(state: EnvState, params: EnvSpec) -> Observations:
    """Both observations, the UAV's built from the last MU action (one-slot lag)."""
    return Observations(
        mu_observation(state, params), uav_observation(state, state.last_mu_action, params)
    )


# The per-env observations over a leading env axis (states [N, ...], params shared): the
# trainers' batched forms.
batch_mu_observation = jax.vmap(mu_observation, in_axes=(0, None))
batch_uav_observation = jax.vmap(uav_observation, in_axes=(0, 0, None))
batch_uav_own_observation = jax.vmap(uav_own_observation, in_axes=(0, None))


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


def observation_space(params: EnvSpec) -> tuple[spaces.Tuple, spaces.Tuple]:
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
    rel, load, up = (
        3 if p.design.obs_relative else 0,
        1 if p.design.obs_load else 0,
        1 if p.design.obs_uplink else 0,
    )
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
    r2 = 2 if p.design.obs_relative else 0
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


def flat_observation_space(params: EnvSpec) -> tuple[spaces.Box, spaces.Box]:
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


def obs_sizes(params: EnvSpec) -> tuple[int, int]:
    """(D_mu, D_uav): the lengths of the flat MU and UAV vectors (from shapes alone)."""
    mu, uav = (jax.eval_shape(flat, _unpack(s, 0)) for s in observation_space(params))
    return mu.shape[-1], uav.shape[-1]
