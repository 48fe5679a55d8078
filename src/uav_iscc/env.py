"""The multi-agent MDP of Sec. III-A as pure functions (Gymnax / JaxMARL style): the
environment's surface.

    obs, state = env.reset(key, params)
    obs, state, rewards, done, info = env.step(key, state, env.Actions(mu, uav), params)

and their batch forms `batch_reset` / `batch_step` (a leading axis N). `step` resets an
episode that ends (a truncation after `episode_length` slots); `step_env`, as in Gymnax,
is the same slot without the reset. `batch_step_states` is the trainers' form: it also
returns the state each episode ended in, to bootstrap from, and leaves the two-phase
observations to the trainer. The state and action types are `mdp`'s, named here too.

Everything a slot is made of has a module of its own: `mdp` (state, actions, the action
space), `slot` (one slot's physics, `slot_metrics`), `observations` (what each agent sees,
the observation spaces) and `rewards`. This module draws episodes and tasks and moves
the state from one slot to the next.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc import mdp, observations, rewards, slot
from uav_iscc.design import EnvSpec
from uav_iscc.mdp import Actions, EnvState, MUAction, UAVAction
from uav_iscc.observations import Observations
from uav_iscc.params import choice_is, start_grid_cells
from uav_iscc.physics import mobility
from uav_iscc.physics.compute import Task
from uav_iscc.rewards import Rewards
from uav_iscc.runtime import traced_once

__all__ = [
    "Actions",
    "EnvState",
    "MUAction",
    "UAVAction",
    "batch_reset",
    "batch_step",
    "batch_step_states",
    "reset",
    "step",
    "step_env",
]

# --------------------------------------------------------------------------- reset


def _draw_task(key: Array, params: EnvSpec) -> tuple[Task, Array]:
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


def _initial_uav_positions(key: Array, params: EnvSpec) -> Array:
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


def _initial_mu_positions(key: Array, params: EnvSpec) -> Array:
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
def reset(key: Array, params: EnvSpec) -> tuple[Observations, EnvState]:
    """A new episode: (observations, state). The UAV observation sees no association yet."""
    K, M = params.num_mus, params.num_uavs
    k_uav, k_tgt, k_mu, k_dir, k_task = jax.random.split(key, 5)
    direction = jax.random.uniform(k_dir, (K,)) * 2 * jnp.pi
    task, j_uav = _draw_task(k_task, params)
    state = EnvState(
        t=jnp.zeros((), jnp.int32),
        uav_pos=_initial_uav_positions(k_uav, params),
        uav_vel=jnp.zeros((M, 2)),
        target_pos=(0.1 + 0.8 * jax.random.uniform(k_tgt, (M, 2))) * params.area_side_m,
        mu_pos=_initial_mu_positions(k_mu, params),
        mu_speed=jnp.full((K,), params.gm_mean_speed_mps, dtype=jnp.float32),
        mu_dir=direction,
        mu_mean_dir=direction,
        task=task,
        uav_decompress_cycles=j_uav,
        last_mu_action=mdp.idle_mu_action(params),
    )
    return observations.observe(state, params), state


@traced_once
def _next_state(
    key: Array, state: EnvState, actions: Actions, params: EnvSpec
) -> tuple[EnvState, Rewards, Array, dict[str, Array]]:
    """One slot without reset: (next state, rewards, done, info)."""
    k_ch, k_mob, k_task = jax.random.split(key, 3)
    info, flight = slot.slot_metrics(k_ch, state, actions, params)
    actions, _, _ = slot.sanitize_actions(actions, params)
    rew = rewards.rewards(state, info, flight, params)
    mu_pos, mu_speed, mu_dir, mu_mean_dir = mobility.move(
        k_mob, state.mu_pos, state.mu_speed, state.mu_dir, state.mu_mean_dir, params
    )
    task, j_uav = _draw_task(k_task, params)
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


def step(
    key: Array, state: EnvState, actions: Actions, params: EnvSpec
) -> tuple[Observations, EnvState, Rewards, Array, dict]:
    """One slot with auto-reset: when the episode ends (a truncation), the returned obs and
    state are those of a fresh episode; rewards, done and info belong to the finished slot."""
    k_step, k_reset = jax.random.split(key)
    final, rew, done, info = _next_state(k_step, state, actions, params)
    _, fresh = reset(k_reset, params)
    nxt = _restart(done, fresh, final)
    return observations.observe(nxt, params), nxt, rew, done, info


def step_env(
    key: Array, state: EnvState, actions: Actions, params: EnvSpec
) -> tuple[Observations, EnvState, Rewards, Array, dict]:
    """One slot without auto-reset (Gymnax's `step_env`): (obs, next_state, rewards, done,
    info), the next state the one the slot ended in, even when `done`.

    `done` is a time limit (truncation after `episode_length` slots): the MDP has no
    terminal states, so a learner bootstraps from the state the slot ended in. The
    evaluation, the oracle and the PettingZoo wrapper step with it.
    """
    nxt, rew, done, info = _next_state(key, state, actions, params)
    return observations.observe(nxt, params), nxt, rew, done, info


def _restart(done: Array, fresh: EnvState, final: EnvState) -> EnvState:
    """The fresh episode's state where `done`, else the final state."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), fresh, final)


def batch_reset(key: Array, params: EnvSpec, num_envs: int) -> tuple[Observations, EnvState]:
    """`reset` for num_envs environments at once (leading axis N)."""
    return _reset_each(jax.random.split(key, num_envs), params)


def _reset_each(keys: Array, params: EnvSpec) -> tuple[Observations, EnvState]:
    """`reset` with one key per environment: keys [N]."""
    return jax.vmap(reset, in_axes=(0, None))(keys, params)


def batch_step(
    key: Array, state: EnvState, actions: Actions, params: EnvSpec
) -> tuple[Observations, EnvState, Rewards, Array, dict[str, Any]]:
    """`step` (auto-reset) for a batch of environments: every input has a leading axis N."""
    _, nxt, rew, done, info = batch_step_states(key, state, actions, params)
    return jax.vmap(observations.observe, in_axes=(0, None))(nxt, params), nxt, rew, done, info


def batch_step_states(
    key: Array, state: EnvState, actions: Actions, params: EnvSpec
) -> tuple[EnvState, EnvState, Rewards, Array, dict[str, Any]]:
    """The trainers' form of `batch_step`: (final state, next state, rewards, done, info)
    for a batch of environments (leading axis N), without observations (a trainer builds
    the two phases' observations itself). The final state is the one each slot ended in,
    to bootstrap from when `done` (a truncation); the next state is a fresh episode's where
    `done`, else the final state. Same keys and values as `batch_step`.

    The fresh episodes are drawn only in a slot where some environment is done
    (`lax.cond`): an episode's other slots skip the reset, which a `vmap` of `step` draws
    every slot."""
    n = state.t.shape[0]
    k_step, k_reset = jnp.moveaxis(jax.vmap(jax.random.split)(jax.random.split(key, n)), 1, 0)
    final, rew, done, info = jax.vmap(_next_state, in_axes=(0, 0, 0, None))(
        k_step, state, actions, params
    )

    def restart() -> EnvState:
        _, fresh = _reset_each(k_reset, params)
        return jax.vmap(_restart)(done, fresh, final)

    nxt = jax.lax.cond(jnp.any(done), restart, lambda: final)
    return final, nxt, rew, done, info
