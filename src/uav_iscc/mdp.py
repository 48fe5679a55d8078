"""The MDP's vocabulary (Sec. III-A): the environment state and the two agent types'
actions, their space, and the actions every caller builds (idle, uniformly random).

Every other env module (the slot's physics, the observations, the rewards, `env`
itself) speaks in these types, so they sit below all of them; `env` names the state and
action types again as part of its surface (`env.EnvState`, `env.Actions`, ...).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax import Array

from uav_iscc import spaces
from uav_iscc.params import EnvParams
from uav_iscc.physics import kinematics
from uav_iscc.physics.compute import Task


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


def idle_mu_action(params: EnvParams) -> MUAction:
    """Every MU local, nothing offloaded."""
    K = params.num_mus
    return MUAction(jnp.zeros((K,), jnp.int32), jnp.zeros((K,)), jnp.zeros((K,)))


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
