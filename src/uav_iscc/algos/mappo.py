"""MAPPO for the two agent types (Sec. III-B/C, Algorithm 1): ATB-, Beta- and Pure-MAPPO.

One shared actor per type (MU, UAV) and one critic per type; training is centralised,
execution decentralised (each actor sees only its agent's observation). The variants are
configurations of this one trainer:

    atb-mappo   Beta actor + attention critic
    beta-mappo  Beta actor + MLP critic on the global state
    pure-mappo  Gaussian actor (clipped to the bounds) + MLP critic

`arch = "paper"` gives the actors of Table III (MLPs on the flat observations);
`arch = "structured"` this project's actors shared over UAVs and over MU slots
(`PairwiseMUActor`, `SlotUAVActor`; docs/learning.md). `uav_motion = "velocity"` makes the
UAV actor command a velocity, turned into the acceleration that reaches it within (33).

`algos.make_train(config, params)` returns `train(key)`, jitted once: the rollout is a
`lax.scan` over N vectorised environments, GAE is a reverse scan, and PPO epochs and
minibatches are scans. `make_trainer` exposes the same pieces chunk-wise (init / update)
for checkpointing.
Numeric hyperparameters live in the runner state (`hyper`), so configs that differ only
in them share one compilation (`MAPPOConfig.compile_key`). `constraints = "lagrangian"`
prices the deadline and radar constraints by learned multipliers instead of the env's
fixed penalties (`algos.lagrangian`: cost value heads, a PID step, combined advantages).

The trainer composes pieces of their own: `mappo_config` (the config), `heads` (what the
actors are applied to and the distributions of their outputs), `association` (the
association round), `kickstart` (the teacher's labels and imitation term) and
`lagrangian` (the constraints). `update` is `rollout`, `advantages` and `epochs` of
`losses`; `make_trainer` binds them to a config.

Each update: rollout, then GAE per agent type with the time limit as a truncation (the
episode's last slot bootstraps from the state it ended in, the UAV critic from the phase-2
observation under the current MU policy), then PPO with the (rho, eta) log-prob of a
local MU and the CPU shares of unserved MUs masked out.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import Array

from uav_iscc import env, observations
from uav_iscc.agents.distributions import Categorical
from uav_iscc.agents.networks import (
    Actor,
    AttentionCritic,
    MLPCritic,
    PairwiseMUActor,
    SlotUAVActor,
)
from uav_iscc.algos import kickstart, lagrangian
from uav_iscc.algos.actions import mu_action, uav_action
from uav_iscc.algos.association import (
    COMMITTED_FEATURES,
    mu_outputs,
    mu_sample,
    sequential_choice,
)
from uav_iscc.algos.common import (
    EpisodeStats,
    Nets,
    Trainer,
    init_envs,
    joint_state,
    optimizer,
    slot_log,
)
from uav_iscc.algos.heads import (  # actor_inputs: the trainer interface `registry` calls
    actor_inputs,  # noqa: F401
    at_choice,
    continuous,
    gates,
    mu_continuous,
    mu_inputs,
    mu_policy,
    per_choice,
    point,
    uav_inputs,
    uav_policy,
)
from uav_iscc.algos.mappo_config import MAPPOConfig
from uav_iscc.algos.policy import Policy
from uav_iscc.design import EnvSpec

ADAM_EPS = 1e-5  # MAPPO's usual Adam epsilon


# What `anneal_steps` anneals.
ANNEALED = ("actor_lr", "critic_lr", "ent_coef")


def annealed(cfg: MAPPOConfig, hyper: dict, update: Array) -> dict:
    """The hyperparameters of update `update` (0-based): over the last A = anneal_steps /
    (num_envs * rollout_steps) updates of N, `ANNEALED` are scaled by
    min(1, (N - update) / A), so the last update runs at 1/A of the base values and every
    update before the last A runs at exactly the base (PureJaxRL's `anneal_lr`, applied
    to the tail of training only). A run shorter than anneal_steps anneals over all of its
    N updates from the base values. Off (the paper) when anneal_steps = 0. The kickstart
    weight bc_coef follows its own schedule first (`kickstart.weight`)."""
    hyper = kickstart.weight(cfg, hyper, update)
    if not cfg.anneal_steps:
        return hyper
    a = min(max(1, cfg.anneal_steps // (cfg.num_envs * cfg.rollout_steps)), cfg.num_updates)
    f = jnp.clip((cfg.num_updates - update).astype(jnp.float32) / a, 0.0, 1.0)
    return {k: v * f if k in ANNEALED else v for k, v in hyper.items()}


# ----------------------------------------------------------------------------- networks


def make_nets(cfg: MAPPOConfig, params: EnvSpec) -> Nets:
    """MU actor: association (M+1 choices) + (rho, eta); UAV actor: 2-D motion + K shares."""
    M, K = params.num_uavs, params.num_mus
    if cfg.arch == "structured":
        committed = COMMITTED_FEATURES if cfg.assoc == "sequential" else 0
        a_mu = PairwiseMUActor(
            cfg.hidden, cfg.embed, cfg.dist, cfg.gaussian_log_std, committed, gates(cfg)
        )
        a_uav = SlotUAVActor(cfg.hidden, cfg.embed, cfg.dist, cfg.gaussian_log_std)
    else:
        a_mu = Actor(cfg.hidden, M + 1, 2, cfg.dist, cfg.gaussian_log_std, gates(cfg))
        a_uav = Actor(cfg.hidden, 0, 2 + K, cfg.dist, cfg.gaussian_log_std)
    # One value per agent, or with constraints = "lagrangian" also one per cost.
    out_mu, out_uav = (lagrangian.value_outputs(cfg, t) for t in ("mu", "uav"))
    if cfg.algo == "atb-mappo":
        c_mu = AttentionCritic(cfg.hidden, cfg.features, cfg.heads, "mu", out_mu)
        c_uav = AttentionCritic(cfg.hidden, cfg.features, cfg.heads, "uav", out_uav)
    else:
        c_mu, c_uav = MLPCritic(cfg.hidden, out_mu), MLPCritic(cfg.hidden, out_uav)
    return Nets(a_mu, a_uav, c_mu, c_uav)


def critic_values(
    nets: Nets,
    cfg: MAPPOConfig,
    w: dict,
    mu_obs: observations.MUObservation,
    uav_lag: observations.UAVObservation,
    uav_obs: observations.UAVObservation,
) -> tuple[Array, Array]:
    """Normalised values of every MU [.., K] and UAV [.., M] ([.., K, 1 + C] and
    [.., M, 1 + C], the reward's then the costs', with constraints = "lagrangian").

    The MU critic sees the slot's state before the MUs act (UAV observations with the
    previous MU actions); the UAV critic sees it after (with this slot's rho, eta).
    """
    mu, lag, uav = observations.flat(mu_obs), observations.flat(uav_lag), observations.flat(uav_obs)
    if cfg.algo == "atb-mappo":
        return (
            nets.critic_mu.apply(w["critic_mu"], mu, lag),
            nets.critic_uav.apply(w["critic_uav"], mu, uav),
        )
    return (
        nets.critic_mu.apply(w["critic_mu"], joint_state(mu, lag), mu),
        nets.critic_uav.apply(w["critic_uav"], joint_state(mu, uav), uav),
    )


# ----------------------------------------------------------------------------- value norm


class ValueNorm(NamedTuple):
    """Running mean / second moment of returns with debiasing (MAPPO's ValueNorm). With a
    `shape` (C,) it keeps C of them, one per value head: returns [.., C], each normalised
    by its own statistics."""

    mean: Array
    mean_sq: Array
    debias: Array

    @staticmethod
    def init(shape: tuple[int, ...] = ()) -> ValueNorm:
        z = jnp.zeros(shape)
        return ValueNorm(z, z, jnp.zeros(()))

    def stats(self) -> tuple[Array, Array]:
        d = jnp.maximum(self.debias, 1e-5)
        mu = self.mean / d
        var = jnp.maximum(self.mean_sq / d - mu**2, 1e-2)
        return mu, jnp.sqrt(var)

    def update(self, x: Array, beta: float = 0.99999) -> ValueNorm:
        axes = None if self.mean.ndim == 0 else tuple(range(x.ndim - self.mean.ndim))
        return ValueNorm(
            beta * self.mean + (1 - beta) * jnp.mean(x, axis=axes),
            beta * self.mean_sq + (1 - beta) * jnp.mean(x**2, axis=axes),
            beta * self.debias + (1 - beta),
        )

    def normalize(self, x: Array) -> Array:
        mu, sd = self.stats()
        return (x - mu) / sd

    def denormalize(self, x: Array) -> Array:
        mu, sd = self.stats()
        return x * sd + mu


# ----------------------------------------------------------------------------- GAE


def gae(
    rewards: Array, values: Array, next_values: Array, dones: Array, gamma: Array, lam: Array
) -> tuple[Array, Array]:
    """Generalised advantage estimation by a reverse scan.

    rewards, values, next_values, dones: [T, ...]. next_values[t] is the value of the state
    slot t ended in: the next slot's value, or, where slot t ended an episode (done = 1, a
    time limit), the value of that episode's final state (0 for a true terminal). The
    advantage trace does not cross an episode boundary:
    delta_t = r_t + gamma next_values_t - V_t, A_t = delta_t + gamma lam (1 - d_t) A_{t+1}.
    Returns (advantages, returns = advantages + values).
    """
    deltas = rewards + gamma * next_values - values

    def body(adv_next: Array, x: tuple[Array, Array]) -> tuple[Array, Array]:
        delta, d = x
        adv = delta + gamma * lam * (1.0 - d) * adv_next
        return adv, adv

    _, adv = jax.lax.scan(body, jnp.zeros_like(values[0]), (deltas, dones), reverse=True)
    return adv, adv + values


def next_values(values: Array, last_value: Array, boot: Array, dones: Array) -> Array:
    """`gae`'s next_values: values shifted by one slot with `last_value` after the last, and
    the final-state value `boot` [T, ...] where a slot ended its episode."""
    shifted = jnp.concatenate([values[1:], last_value[None]], axis=0)
    return jnp.where(dones > 0, boot, shifted)


def explained_variance(values: Array, returns: Array) -> Array:
    """1 - Var(returns - values) / Var(returns) (1: perfect, 0: no better than the mean)."""
    var = jnp.var(returns)
    return jnp.where(var > 1e-12, 1.0 - jnp.var(returns - values) / var, jnp.nan)


# ----------------------------------------------------------------------------- trainer


class RunnerState(NamedTuple):
    weights: dict
    opt_state: Any
    vnorm_mu: ValueNorm
    vnorm_uav: ValueNorm
    env_state: env.EnvState
    stats: EpisodeStats
    hyper: dict
    key: Array
    update: Array
    lagrange: Any = None  # `lagrangian.Multipliers` with constraints = "lagrangian"


class Transition(NamedTuple):
    mu_obs: observations.MUObservation
    uav_lag: observations.UAVObservation
    uav_obs: observations.UAVObservation
    mu_raw: Any
    uav_raw: Array
    logp_mu: Array
    logp_uav: Array
    value_mu: Array
    value_uav: Array
    boot_mu: Array  # final-state values where the slot ended its episode (else 0)
    boot_uav: Array
    reward_mu: Array
    reward_uav: Array
    done: Array
    metrics: dict
    teach_mu: Any = None  # the teacher's (assoc, x) per MU, with `cfg.teacher`
    teach_uav: Any = None  # the teacher's motion [.., M, 2] in [0, 1] units
    cost_mu: Any = None  # the constraints' costs [.., K, 1] (`lagrangian.slot_costs`)
    cost_uav: Any = None  # [.., M, 2]


def _norm(tree: Any) -> Array:
    """Global L2 norm of a pytree (a gradient, before clipping)."""
    return jnp.sqrt(sum(jnp.sum(x**2) for x in jax.tree_util.tree_leaves(tree)))


def init_runner(
    cfg: MAPPOConfig, params: EnvSpec, nets: Nets, key: Array, hyper: dict | None = None
) -> RunnerState:
    """A fresh runner: weights, optimiser state, value norms, N envs, multipliers."""
    hyper = cfg.hyper() if hyper is None else hyper
    N = cfg.num_envs
    (k_a1, k_a2, k_c1, k_c2, key), env_state, obs0 = init_envs(key, params, N)
    mu0, uav0 = observations.flat(obs0.mu), observations.flat(obs0.uav)
    w = {
        "actor_mu": nets.actor_mu.init(k_a1, *mu_inputs(cfg, obs0.mu)),
        "actor_uav": nets.actor_uav.init(k_a2, *uav_inputs(cfg, obs0.uav)),
    }
    if cfg.algo == "atb-mappo":
        w["critic_mu"] = nets.critic_mu.init(k_c1, mu0, uav0)
        w["critic_uav"] = nets.critic_uav.init(k_c2, mu0, uav0)
    else:
        g = joint_state(mu0, uav0)
        w["critic_mu"] = nets.critic_mu.init(k_c1, g, mu0)
        w["critic_uav"] = nets.critic_uav.init(k_c2, g, uav0)
    return RunnerState(
        w,
        optimizer(hyper, eps=ADAM_EPS).init(w),
        ValueNorm.init(lagrangian.value_shape(cfg, "mu")),
        ValueNorm.init(lagrangian.value_shape(cfg, "uav")),
        env_state,
        EpisodeStats.init(N),
        hyper,
        key,
        jnp.zeros((), jnp.int32),
        lagrangian.init(cfg, hyper),
    )


def act(cfg: MAPPOConfig, params: EnvSpec, nets: Nets, w: dict, state: env.EnvState, key: Array):
    """Both phases of a slot for a batch of states: (MU obs, lagged UAV obs, MU sample,
    UAV obs, UAV sample, env actions)."""
    k_mu, k_uav = jax.random.split(key)
    mu_obs = observations.batch_mu_observation(state, params)
    uav_lag = observations.batch_uav_observation(state, state.last_mu_action, params)
    mu = mu_sample(cfg, nets, w["actor_mu"], mu_obs, params, k_mu)
    mu_act = mu_action(cfg, mu.raw)
    uav_obs = observations.batch_uav_observation(state, mu_act, params)
    out = nets.actor_uav.apply(w["actor_uav"], *uav_inputs(cfg, uav_obs))
    uav = uav_policy(cfg, out, uav_obs.mus.served, k_uav)
    actions = env.Actions(mu_act, uav_action(cfg, uav.raw, uav_obs, params))
    return mu_obs, uav_lag, mu, uav_obs, uav, actions


def values_at(
    cfg: MAPPOConfig, params: EnvSpec, nets: Nets, w: dict, state: env.EnvState, key: Array
) -> tuple[Array, Array]:
    """V of a batch of states: the MU critic before phase 1, the UAV critic on the
    phase-2 observation under MU actions sampled from the current policy."""
    mu_obs, uav_lag, _, uav_obs, _, _ = act(cfg, params, nets, w, state, key)
    return critic_values(nets, cfg, w, mu_obs, uav_lag, uav_obs)


def rollout(
    cfg: MAPPOConfig, params: EnvSpec, nets: Nets, teach: Any, runner: RunnerState
) -> tuple[Transition, env.EnvState, EpisodeStats, tuple]:
    """The update's T slots of the N envs: (trajectory [T, N, ...], env states and episode
    stats after them, the update's remaining keys (runner, PPO, last value)). `teach` is
    `kickstart.teacher`'s labeller."""

    def step(carry: tuple, xs: tuple[Array, Array]) -> tuple[tuple, Transition]:
        w, env_state, stats, bc_on = carry
        key, t = xs
        k_act, k_env, k_boot = jax.random.split(key, 3)
        mu_obs, uav_lag, mu, uav_obs, uav, actions = act(cfg, params, nets, w, env_state, k_act)
        on = kickstart.labelling(cfg, bc_on, t)
        labels = teach(env_state, actions.mu, jax.random.fold_in(k_act, 1), on)
        v_mu, v_uav = critic_values(nets, cfg, w, mu_obs, uav_lag, uav_obs)
        final, env_state, rew, done, info = env.batch_step_states(k_env, env_state, actions, params)
        # A time limit: bootstrap from the state the episode ended in (computed only in
        # slots where some episode ends; all envs end together when started together).
        boot_mu, boot_uav = jax.lax.cond(
            jnp.any(done),
            lambda: values_at(cfg, params, nets, w, final, k_boot),
            lambda: (jnp.zeros_like(v_mu), jnp.zeros_like(v_uav)),
        )
        tr = Transition(
            mu_obs,
            uav_lag,
            uav_obs,
            mu.raw,
            uav.raw,
            mu.logp,
            uav.logp,
            v_mu,
            v_uav,
            boot_mu,
            boot_uav,
            rew.mu,
            rew.uav,
            done.astype(jnp.float32),
            slot_log(info),
            *labels,
        )._replace(**lagrangian.transition_costs(cfg, info, params))
        return (w, env_state, stats.add(rew.mu, rew.uav, done), bc_on), tr

    T = cfg.rollout_steps
    key, k_roll, k_perm, k_last = jax.random.split(runner.key, 4)
    bc_on = annealed(cfg, runner.hyper, runner.update)["bc_coef"] > 0
    (_, env_state, stats, _), traj = jax.lax.scan(
        step,
        (runner.weights, runner.env_state, runner.stats, bc_on),
        (jax.random.split(k_roll, T), jnp.arange(T)),
    )
    return traj, env_state, stats, (key, k_perm, k_last)


def _ppo(logp: Array, old: Array, adv: Array, clip: Array) -> tuple[Array, dict]:
    """PPO's clipped surrogate loss, with its approximate KL and clip fraction."""
    log_ratio = logp - old
    ratio = jnp.exp(log_ratio)
    clipped = jnp.clip(ratio, 1 - clip, 1 + clip)
    loss = -jnp.mean(jnp.minimum(ratio * adv, clipped * adv))
    return loss, {
        "approx_kl": jnp.mean((ratio - 1.0) - log_ratio),
        "clip_frac": jnp.mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32)),
    }


def _value_loss(cfg: MAPPOConfig, hyper: dict, v: Array, old: Array, tgt: Array) -> Array:
    """The Huber value loss per value head, clipped around the old values when value_clip > 0."""
    l1 = optax.huber_loss(v, tgt, delta=hyper["huber_delta"])
    vc = hyper["value_clip"]
    v_clip = old + jnp.clip(v - old, -vc, vc)
    l2 = optax.huber_loss(v_clip, tgt, delta=hyper["huber_delta"])
    return lagrangian.per_head(cfg, jnp.mean, jnp.where(vc > 0, jnp.maximum(l1, l2), l1))


def losses(
    cfg: MAPPOConfig, params: EnvSpec, nets: Nets, n_lab: int, w: dict, hyper: dict,
    batch: Transition, adv_mu: Array, adv_uav: Array, tgt_mu: Array, tgt_uav: Array,
    bc_w: Array | float = 1.0,
) -> tuple[Array, dict]:  # fmt: skip
    """A minibatch's loss: PPO per agent type, the entropy bonus, each value head's loss and,
    with a teacher, the kickstart term on its first n_lab samples (`kickstart.loss`)."""
    out_mu = mu_outputs(cfg, nets, w["actor_mu"], batch.mu_obs, params, batch.mu_raw)
    mu = mu_policy(cfg, out_mu, None, batch.mu_raw)
    out_uav = nets.actor_uav.apply(w["actor_uav"], *uav_inputs(cfg, batch.uav_obs))
    uav = uav_policy(cfg, out_uav, batch.uav_obs.mus.served, None, batch.uav_raw)
    v_mu, v_uav = critic_values(nets, cfg, w, batch.mu_obs, batch.uav_lag, batch.uav_obs)
    pi_mu, d_mu = _ppo(mu.logp, batch.logp_mu, adv_mu, hyper["clip"])
    pi_uav, d_uav = _ppo(uav.logp, batch.logp_uav, adv_uav, hyper["clip"])
    ent_mu, ent_uav = jnp.mean(mu.entropy), jnp.mean(uav.entropy)
    vl_mu = _value_loss(cfg, hyper, v_mu, batch.value_mu, tgt_mu)
    vl_uav = _value_loss(cfg, hyper, v_uav, batch.value_uav, tgt_uav)
    total = pi_mu + pi_uav - hyper["ent_coef"] * (ent_mu + ent_uav)
    total = total + jnp.sum(vl_mu) + jnp.sum(vl_uav)  # each value head's own term
    aux = {}
    if cfg.teacher:
        bc, aux = kickstart.loss(cfg, nets, params, w, hyper, batch, out_mu, out_uav, n_lab, bc_w)
        total = total + bc
    aux |= {
        "losses/policy_mu": pi_mu,
        "losses/policy_uav": pi_uav,
        **lagrangian.head_log(cfg, "mu", "losses/value", vl_mu),
        **lagrangian.head_log(cfg, "uav", "losses/value", vl_uav),
        "losses/entropy_mu": ent_mu,
        "losses/entropy_uav": ent_uav,
    }
    for typ, d in (("mu", d_mu), ("uav", d_uav)):
        aux.update({f"diagnostics/{k}_{typ}": v for k, v in d.items()})
    return total, aux


def advantages(
    cfg: MAPPOConfig, runner: RunnerState, traj: Transition, last: Array, typ: str, lag: Any
) -> tuple[Array, Array, ValueNorm, dict]:
    """(normalised advantages, value targets, updated value norm, log) of one agent type;
    with "lagrangian" a GAE per value head, combined by the multipliers `lag`."""
    vn = runner.vnorm_mu if typ == "mu" else runner.vnorm_uav
    den = vn.denormalize if cfg.value_norm else (lambda v: v)
    values = den(getattr(traj, f"value_{typ}"))
    done = traj.done.reshape(traj.done.shape + (1,) * (values.ndim - traj.done.ndim))
    dones = jnp.broadcast_to(done, values.shape)
    nxt = next_values(values, den(last), den(getattr(traj, f"boot_{typ}")), dones)
    h = runner.hyper
    adv, ret = gae(
        lagrangian.rewards(cfg, traj, typ), values, nxt, dones, h[f"gamma_{typ}"],
        h[f"gae_lambda_{typ}"],
    )  # fmt: skip
    ev = lagrangian.per_head(cfg, explained_variance, values, ret)
    log = lagrangian.head_log(cfg, typ, "diagnostics/explained_variance", ev)
    adv = lagrangian.advantage(lag, adv, typ)
    if cfg.value_norm:
        vn = vn.update(ret)
        tgt = vn.normalize(ret)
    else:
        tgt = ret
    if cfg.adv_norm:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    return adv, tgt, vn, log


def epochs(
    cfg: MAPPOConfig, loss_fn: Any, bc_weights: Array | None, data: tuple, w: dict, opt: Any,
    h: dict, key: Array,
) -> tuple[tuple[dict, Any], dict]:  # fmt: skip
    """`cfg.epochs` passes of Adam over the update's samples `data` (each [T N, ...]) in
    `num_minibatches` minibatches (`kickstart.minibatch_order`), each minibatch weighted by
    `bc_weights` in the kickstart term when given (`kickstart.label_layout`): ((weights,
    optimiser state), the losses' logs [epochs, minibatches])."""
    tx = optimizer(h, eps=ADAM_EPS)

    def epoch(carry: tuple, k: Array) -> tuple[tuple, dict]:
        order = kickstart.minibatch_order(cfg, k)
        mbs = jax.tree_util.tree_map(lambda x: x[order], data)
        if bc_weights is not None:  # fewer labelled samples than minibatches
            mbs = (*mbs, bc_weights)

        def minibatch(carry: tuple, mb: tuple) -> tuple[tuple, dict]:
            w, opt = carry
            (_, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(w, h, *mb)
            for name, g in grads.items():
                aux[f"diagnostics/grad_norm_{name}"] = _norm(g)
            upd, opt = tx.update(grads, opt, w)
            return (optax.apply_updates(w, upd), opt), aux

        return jax.lax.scan(minibatch, carry, mbs)

    return jax.lax.scan(epoch, (w, opt), jax.random.split(key, cfg.epochs))


def update(
    cfg: MAPPOConfig, params: EnvSpec, nets: Nets, teach: Any, runner: RunnerState
) -> tuple[RunnerState, dict]:
    """One update: the rollout, the multipliers' step, GAE per agent type, the PPO epochs."""
    T, N = cfg.rollout_steps, cfg.num_envs
    w, h = runner.weights, annealed(cfg, runner.hyper, runner.update)
    traj, env_state, stats, (key, k_perm, k_last) = rollout(cfg, params, nets, teach, runner)
    last_mu, last_uav = values_at(cfg, params, nets, w, env_state, k_last)  # after the last slot
    lag, lag_log = lagrangian.step(runner.lagrange, traj.metrics, h)  # PID on this rollout
    adv_mu, tgt_mu, vn_mu, log_mu = advantages(cfg, runner, traj, last_mu, "mu", lag)
    adv_uav, tgt_uav, vn_uav, log_uav = advantages(cfg, runner, traj, last_uav, "uav", lag)

    done_with = dict(metrics={}, cost_mu=None, cost_uav=None)  # the minibatches need none
    data = (traj._replace(**done_with), adv_mu, adv_uav, tgt_mu, tgt_uav)
    flat = jax.tree_util.tree_map(lambda x: x.reshape(T * N, *x.shape[2:]), data)
    n_lab, bc_weights = kickstart.label_layout(cfg)
    loss_fn = functools.partial(losses, cfg, params, nets, n_lab)
    (w, opt), aux = epochs(cfg, loss_fn, bc_weights, flat, w, runner.opt_state, h, k_perm)
    stats, episode_log = stats.flush()
    metrics = {f"env/{k}": jnp.mean(v) for k, v in traj.metrics.items()}
    metrics.update({k: jnp.mean(v) for k, v in aux.items()})
    metrics.update({**log_mu, **log_uav, **episode_log, **lag_log})
    metrics["charts/reward_mu"] = jnp.mean(traj.reward_mu)
    metrics["charts/reward_uav"] = jnp.mean(traj.reward_uav)
    if cfg.teacher:
        metrics["charts/bc_coef"] = h["bc_coef"]
    new = RunnerState(
        w, opt, vn_mu, vn_uav, env_state, stats, runner.hyper, key, runner.update + 1, lag
    )
    return new, metrics


def make_trainer(cfg: MAPPOConfig, params: EnvSpec) -> Trainer:
    """The pieces of `algos.make_train`: `init(key, hyper)` and one `update(runner)`, each
    a composition of this module's functions with the config's nets and teacher. The env
    plays under `lagrangian.training_params` (with "lagrangian", no c_T, c_R)."""
    params = lagrangian.training_params(cfg, params)
    nets = make_nets(cfg, params)
    teach = kickstart.teacher(cfg, params)
    return Trainer(
        cfg,
        params,
        nets,
        functools.partial(init_runner, cfg, params, nets),
        functools.partial(update, cfg, params, nets, teach),
        functools.partial(rollout, cfg, params, nets, teach),
    )


def _policy(cfg: MAPPOConfig, params: EnvSpec, weights: dict, stochastic: bool) -> Policy:
    nets = make_nets(cfg, params)

    def mu(key: Array, state: env.EnvState, params: EnvSpec) -> env.MUAction:
        obs = observations.mu_observation(state, params)
        if stochastic:
            return mu_action(cfg, mu_sample(cfg, nets, weights["actor_mu"], obs, params, key).raw)
        if cfg.assoc == "sequential":
            raw = sequential_choice(cfg, nets, weights["actor_mu"], obs, params, None)
            return mu_action(cfg, raw)
        out = nets.actor_mu.apply(weights["actor_mu"], *mu_inputs(cfg, obs))
        assoc = Categorical(out["logits"]).mode()
        chosen = at_choice(out, assoc) if per_choice(out) else out
        return mu_action(cfg, (assoc, point(mu_continuous(chosen, cfg), cfg)))

    def uav(key: Array, state: env.EnvState, m: env.MUAction, params: EnvSpec) -> env.UAVAction:
        obs = observations.uav_observation(state, m, params)
        out = nets.actor_uav.apply(weights["actor_uav"], *uav_inputs(cfg, obs))
        if stochastic:
            raw = uav_policy(cfg, out, obs.mus.served, key).raw
        else:
            raw = point(continuous(out, cfg), cfg)
        return uav_action(cfg, raw, obs, params)

    return Policy(mu, uav)


def deterministic_policy(cfg: MAPPOConfig, params: EnvSpec, weights: dict) -> Policy:
    """The checkpoint's deterministic policy: the Beta/Gaussian mean (or mode or median,
    `cfg.deterministic`), the most likely association (with a per-choice head, that
    choice's point)."""
    return _policy(cfg, params, weights, stochastic=False)


def sampling_policy(cfg: MAPPOConfig, params: EnvSpec, weights: dict) -> Policy:
    """The trained stochastic policy (the distributions the rollouts sample) as a Policy."""
    return _policy(cfg, params, weights, stochastic=True)
