"""Kickstarting (Schmitt et al. 2018; docs/learning.md): a heuristic of `algos.heuristics`
labels the states the rollout visits (as DAgger does), and the PPO loss adds
bc_coef x -log pi(teacher's action), the weight constant or falling linearly to 0 over the
first `bc_steps` env steps (`weight`).

The teacher labels the rollout's slots t = 0, k, 2k, .. (k = `teacher_every`), every env at
each (`labelled_slots`). With k > 1 each epoch's minibatches are stratified
(`minibatch_order`): each starts with the same number of labelled samples (`label_layout`),
so that the kickstart term (`loss`) runs on a static slice of every minibatch.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc import env
from uav_iscc.algos.actions import motion_units
from uav_iscc.algos.association import mu_outputs
from uav_iscc.algos.common import Nets
from uav_iscc.algos.heads import motion_log_prob, mu_policy
from uav_iscc.algos.mappo_config import MAPPOConfig
from uav_iscc.design import EnvSpec

# The config fields of kickstarting, inert without a teacher.
KICKSTART = ("teacher", "bc_coef", "bc_steps", "teacher_labels", "teacher_every")


class KickstartConfig(Protocol):
    """What the kickstart's shared pieces (`weight`, `teacher`, `teacher_x`,
    `labelled_slots`, `labelling`) read of a trainer config: `MAPPOConfig` and
    `MADDPGConfig` both have it. The minibatch layout and `loss` are MAPPO's own."""

    teacher: str
    bc_coef: float
    bc_steps: int
    teacher_labels: str
    teacher_every: int
    num_envs: int
    rollout_steps: int
    compress_head: str
    uav_motion: str


BC_EPS = 1e-2  # a teacher's rho, eta are kept in [BC_EPS, 1 - BC_EPS] (finite Beta log-prob)


def weight(cfg: KickstartConfig, hyper: dict, update: Array) -> dict:
    """bc_coef at update `update`: falling linearly from its base to 0 over the first
    B = bc_steps / (num_envs * rollout_steps) updates (update 0 at the full base, update
    B and later at 0); constant when bc_steps = 0."""
    if not cfg.bc_steps:
        return hyper
    b = max(1, cfg.bc_steps // (cfg.num_envs * cfg.rollout_steps))
    f = jnp.clip(1.0 - update.astype(jnp.float32) / b, 0.0, 1.0)
    return {**hyper, "bc_coef": hyper["bc_coef"] * f}


def teacher_x(cfg: KickstartConfig, rho: Array, eta: Array) -> Array:
    """A teacher's (rho, eta) as a label [.., 2] of the MU head: kept in [BC_EPS, 1 - BC_EPS]
    (a finite Beta log-prob), except that with the gated head an eta of exactly 0 stays 0
    (the gate's "do not compress") and with the levels head eta stays as it is (`Levels`
    takes the nearest level)."""
    x = jnp.clip(jnp.stack([rho, eta], axis=-1), BC_EPS, 1.0 - BC_EPS)
    if cfg.compress_head == "gated":
        x = x.at[..., 1].set(jnp.where(eta == 0, 0.0, x[..., 1]))
    if cfg.compress_head == "levels":
        x = x.at[..., 1].set(eta)
    return x


def teacher(cfg: KickstartConfig, params: EnvSpec) -> Any:
    """`teach(states, mu_actions, key, on)`: the teacher's labels of a batch of states, as
    (MU (assoc, x), UAV motion) in the actors' units; the UAV rule sees the MUs' actual
    actions (the states the learner visits are labelled, as in DAgger). Computed only
    while `on` (zeros after the kickstart); () without a teacher."""
    if not cfg.teacher:
        return lambda states, mu_actions, key, on: ()
    from uav_iscc.algos import heuristics

    rule = heuristics.get(cfg.teacher)
    p_t = heuristics.policy_params(cfg.teacher, params)
    N = cfg.num_envs

    def label(states: env.EnvState, mu_actions: env.MUAction, key: Array) -> tuple:
        k_mu, k_uav = jax.random.split(key)
        keys = jax.random.split(k_mu, N)
        if cfg.teacher_labels == "reactive":
            react = heuristics.REACTIVE[cfg.teacher]
            mu = jax.vmap(react, in_axes=(0, 0, 0, None))(keys, states, mu_actions, p_t)
        else:
            mu = jax.vmap(rule.mu, in_axes=(0, 0, None))(keys, states, p_t)
        uav = jax.vmap(rule.uav, in_axes=(0, 0, 0, None))(
            jax.random.split(k_uav, N), states, mu_actions, p_t
        )
        x = teacher_x(cfg, mu.rho, mu.eta)
        motion = motion_units(cfg, uav.accel, states.uav_vel, params)
        return (mu.assoc.astype(jnp.int32), x), motion

    def teach(states: env.EnvState, mu_actions: env.MUAction, key: Array, on: Array) -> tuple:
        zeros = lambda: jax.tree_util.tree_map(  # noqa: E731
            jnp.zeros_like, jax.eval_shape(label, states, mu_actions, key)
        )
        return jax.lax.cond(on, lambda: label(states, mu_actions, key), zeros)

    return teach


def labelled_slots(cfg: KickstartConfig) -> tuple[int, ...]:
    """The rollout slots the teacher labels: 0, k, 2k, .. < rollout_steps (k =
    `teacher_every`)."""
    return tuple(range(0, cfg.rollout_steps, cfg.teacher_every))


def stratified(cfg: MAPPOConfig) -> bool:
    """Whether the teacher labels only some slots (`teacher_every` > 1), so that minibatches
    hold the labelled samples in a slice of their own (`minibatch_order`)."""
    return bool(cfg.teacher) and cfg.teacher_every > 1


def label_layout(cfg: MAPPOConfig) -> tuple[int, Array | None]:
    """(n, w): the kickstart term of a minibatch runs on its first n samples (`minibatch_order`),
    weighted by w [num_minibatches] (None: every minibatch by 1). With every slot labelled,
    n is the whole minibatch; with L labelled samples per update and B minibatches, n =
    L // B (the L mod B left over are unlabelled for that epoch); if L < B, n = 1 and only
    the first L minibatches start with a labelled sample (w = 1 there, 0 elsewhere)."""
    N, T, n_mb = cfg.num_envs, cfg.rollout_steps, cfg.num_minibatches
    if not stratified(cfg):
        return T * N // n_mb, None
    labelled = len(labelled_slots(cfg)) * N
    if labelled >= n_mb:
        return labelled // n_mb, None
    return 1, (jnp.arange(n_mb) < labelled).astype(jnp.float32)


def minibatch_order(cfg: MAPPOConfig, key: Array) -> Array:
    """One epoch's order of the update's T N samples (slot-major, sample t N + n), as
    [num_minibatches, T N / num_minibatches] indices: a random partition. With
    `teacher_every` > 1 it is stratified: every minibatch starts with the same number n of
    labelled samples (`label_layout`; a random partition of them), then the others, so
    that the kickstart term runs on a static slice of each minibatch."""
    N, T, n_mb = cfg.num_envs, cfg.rollout_steps, cfg.num_minibatches
    if not stratified(cfg):
        return jax.random.permutation(key, T * N).reshape(n_mb, -1)
    slots = jnp.asarray(labelled_slots(cfg))
    lab = (slots[:, None] * N + jnp.arange(N)[None, :]).reshape(-1)
    unl = jnp.setdiff1d(jnp.arange(T * N), lab, size=T * N - lab.size)
    k1, k2 = jax.random.split(key)
    pool = jnp.concatenate([jax.random.permutation(k1, lab), jax.random.permutation(k2, unl)])
    head = label_layout(cfg)[0] * n_mb
    return jnp.concatenate([pool[:head].reshape(n_mb, -1), pool[head:].reshape(n_mb, -1)], axis=1)


def labelling(cfg: KickstartConfig, bc_on: Array, t: Array) -> Array:
    """Whether the teacher labels rollout slot t: while the kickstart is on, at the slots
    of `labelled_slots`."""
    every = cfg.teacher_every
    return bc_on if every == 1 else bc_on & (t % every == 0)


def loss(
    cfg: MAPPOConfig, nets: Nets, params: EnvSpec, w: dict, hyper: dict, batch: Any,
    out_mu: dict, out_uav: dict, n_lab: int, bc_w: Array | float,
) -> tuple[Array, dict]:  # fmt: skip
    """(the kickstart term bc_coef x bc_w x (-log pi_MU - log pi_UAV-motion) of a minibatch,
    its log): on the minibatch's first n_lab samples, its labelled ones (`label_layout`),
    at the actors' outputs `out_mu`, `out_uav` on the whole minibatch. The parallel head
    does not depend on the choices, and reactive labels answer the actual ones, so those
    outputs serve; joint labels with the association round are teacher-forced (the MU
    actor runs again under the teacher's choices)."""
    lab = lambda x: jax.tree_util.tree_map(lambda a: a[:n_lab], x)  # noqa: E731
    teach_mu, teach_uav = lab(batch.teach_mu), lab(batch.teach_uav)
    out_t = (
        lab(out_mu)
        if cfg.assoc == "parallel" or cfg.teacher_labels == "reactive"
        else mu_outputs(cfg, nets, w["actor_mu"], lab(batch.mu_obs), params, teach_mu)
    )
    bc_mu = -jnp.mean(mu_policy(cfg, out_t, None, teach_mu).logp)
    bc_uav = -jnp.mean(motion_log_prob(cfg, lab(out_uav), teach_uav))
    on = (hyper["bc_coef"] > 0) & (bc_w > 0)  # after the kickstart the labels are 0
    log = {"losses/bc_mu": jnp.where(on, bc_mu, jnp.nan)}
    log["losses/bc_uav"] = jnp.where(on, bc_uav, jnp.nan)
    return hyper["bc_coef"] * bc_w * (bc_mu + bc_uav), log
