"""MADDPG (Lowe et al. 2017) for the two agent types, on the MAPPO trainer's infrastructure.

Multi-agent DDPG with decentralised deterministic actors and centralised Q-critics:

* one deterministic actor mu_theta shared by the agents of each type (as in MAPPO):
  the MU actor maps o_k to association logits over M+1 choices and (rho, eta) through a
  sigmoid; the UAV actor maps o_{K+m} to a 2-D acceleration and K CPU shares (sigmoid,
  [0, 1] action units, mapped to the bounds by `actions.uav_action`);
* one centralised critic Q_phi per type that sees every observation and every action and
  returns one Q per agent of its type: Q_k(x, a_1..a_K) for the MUs (x = all MU
  observations + the lagged UAV observations; the MUs act first, so the UAVs' response
  belongs to the environment) and Q_m(x', a_MU, a_1..a_M) for the UAVs (x' = everything
  after phase 2);
* target actors and critics updated by Polyak averaging, phi' <- tau phi + (1 - tau) phi';
* a fixed-size replay buffer of JAX arrays inside the runner state (a jit-compatible ring);
* Gaussian exploration noise on the continuous actions, clipped to [0, 1], and the
  association drawn by Gumbel-max; the actor's gradient through the critic uses the
  straight-through Gumbel-softmax (Jang et al. 2017) with temperature `gumbel_tau`;
* optionally MATD3 (Ackermann et al. 2019), TD3's remedies for overestimation (Fujimoto et
  al. 2018) on the centralised critics, each off by default: `twin_critics` (two critics per
  type, the targets from their minimum, the actors ascending the first), `target_noise`
  (target policy smoothing, `smoothed`) and `policy_delay` (the actors and the targets
  updated every policy_delay-th critic step, `policy_step`).

`make_trainer(cfg, params)` returns the same `common.Trainer(config, params, nets, init,
update)` as MAPPO, so `training.train_run` (checkpoints, exact resume, logs) runs either.
The losses (`losses`) and the replay buffer (`Buffer`) are module-level functions.
One `update` plays `rollout_steps` slots of all `num_envs` environments, one gradient step
(critics, actors, targets) after every `train_every` of them, all inside one jitted
`lax.scan`. Only static `EnvSpec` fields are read at the Python level, so
`jax.jit(lambda r, p: make_trainer(cfg, p).update(r))` takes traced params.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import Array

from uav_iscc import env, mdp, observations
from uav_iscc.agents.networks import DeterministicActor, QCritic
from uav_iscc.algos import kickstart
from uav_iscc.algos.actions import acting_x, mu_action, uav_action
from uav_iscc.algos.common import (
    EpisodeStats,
    Nets,
    Trainer,
    check_bool,
    check_choice,
    check_hidden,
    check_int,
    check_kickstart,
    check_real,
    init_envs,
    joint_state,
    optimizer,
    slot_log,
)
from uav_iscc.algos.policy import Policy
from uav_iscc.design import EnvSpec
from uav_iscc.physics import kinematics

ALGOS = ("maddpg",)
# Fields that only enter as numbers (traced in `RunnerState.hyper`, not compiled in).
HYPER = (
    "gamma",
    "gamma_mu",
    "tau",
    "actor_lr",
    "critic_lr",
    "noise_std",
    "noise_std_final",
    "gumbel_tau",
    "logit_reg",
    "max_grad_norm",
    "bc_coef",
)
# Target policy smoothing's numbers, traced (in `RunnerState.hyper`) where it is on only, so
# that a runner state without it is the one from before these fields.
SMOOTHING = ("target_noise", "target_noise_clip")


@dataclasses.dataclass(frozen=True)
class MADDPGConfig:
    """MADDPG settings; gamma, learning rates and layer sizes follow Table III where it has them."""

    algo: str = "maddpg"
    num_envs: int = 10
    rollout_steps: int = 200  # slots of every env per update (chunk between logs/checkpoints)
    total_steps: int = 60_000  # Table III: 300 episodes x 200 slots (env steps, all envs)
    buffer_size: int = 50_000  # transitions (one env, one slot, all agents)
    batch_size: int = 256
    warmup_steps: int = 2_000  # env steps of uniform random actions before learning starts
    train_every: int = 1  # vectorised env steps (num_envs transitions) per gradient step
    gamma: float = 0.98  # Table III; the UAV critics' discount
    gamma_mu: float = 0.98  # the MU critics' (an MU's action decides its own slot: 0 in `tuned`)
    tau: float = 0.01  # Polyak rate of the target networks
    actor_lr: float = 5e-4  # Table III
    critic_lr: float = 1e-3
    noise_std: float = 0.2  # Gaussian exploration noise, [0, 1] action units
    noise_std_final: float = 0.05  # reached linearly after noise_decay_steps
    noise_decay_steps: int = 0  # env steps; 0 = decay over total_steps
    gumbel_tau: float = 1.0  # Gumbel-softmax temperature of the association
    logit_reg: float = 1e-3  # weight of mean(logits^2) in the MU actor loss (Lowe et al.)
    hidden: tuple[int, ...] = (64, 128)  # Table III
    max_grad_norm: float = 10.0
    uav_motion: str = "acceleration"  # what the UAV actor commands (as `MAPPOConfig`)
    compress: bool = True  # False: the MUs do not choose eta (eta = 0; as `MAPPOConfig`)
    # Kickstarting as `MAPPOConfig`'s (`algos.kickstart`): a heuristic labels the slots
    # t = 0, k, 2k, .. (k = teacher_every) of every update, the labels go to the replay
    # buffer with their transitions, and the actors' loss adds bc_coef x the imitation
    # error on the minibatch's labelled samples (`imitation`), the weight constant or
    # falling linearly to 0 over the first `bc_steps` env steps.
    teacher: str = ""
    bc_coef: float = 0.0
    bc_steps: int = 0
    teacher_labels: str = "joint"
    teacher_every: int = 1
    # MATD3 (Ackermann et al. 2019): TD3's remedies for the critics' overestimation
    # (Fujimoto et al. 2018) on the centralised critics. All off by default (MADDPG).
    twin_critics: bool = False  # two Q critics per type; targets from their minimum
    target_noise: float = 0.0  # target policy smoothing std, [0, 1] action units; 0 = off
    target_noise_clip: float = 0.5  # the smoothing noise is clipped to [-clip, clip]
    policy_delay: int = 1  # critic steps per update of the actors and the targets
    # The UAV critics also see where the motion action takes the UAV (`after_motion`): the
    # offsets from that position to the UAV's target and to its MUs. Off: the motion enters
    # the critic as the action vector only, and its gradient there is nearly the same in
    # every state (docs/learning.md, "MADDPG").
    critic_after_motion: bool = False
    # The MU actor's eta is a continuous sigmoid output (the teacher's eta is kept as it is).
    compress_head: ClassVar[str] = "beta"

    def __post_init__(self) -> None:
        check_choice(self, "algo", ALGOS)
        check_choice(self, "uav_motion", ("acceleration", "velocity"))
        check_bool(self, "compress")
        check_bool(self, "twin_critics")
        check_bool(self, "critic_after_motion")
        for name in (
            "num_envs", "rollout_steps", "total_steps", "buffer_size", "batch_size", "train_every",
            "policy_delay",
        ):  # fmt: skip
            check_int(self, name, 1)
        for name in ("warmup_steps", "noise_decay_steps"):
            check_int(self, name, 0)
        if self.rollout_steps % self.train_every:
            raise ValueError(
                f"MADDPGConfig.train_every = {self.train_every} must divide "
                f"rollout_steps = {self.rollout_steps}"
            )
        if self.buffer_size < self.num_envs:
            raise ValueError(
                f"MADDPGConfig.buffer_size = {self.buffer_size}; allowed: >= num_envs = "
                f"{self.num_envs}"
            )
        check_real(self, "gamma", 0.0, 1.0)
        check_real(self, "gamma_mu", 0.0, 1.0)
        check_kickstart(self)
        check_real(self, "tau", 0.0, 1.0, open_low=True)
        for name in ("noise_std", "noise_std_final", "logit_reg", "target_noise"):
            check_real(self, name, 0.0)
        check_real(self, "target_noise_clip", 0.0, 1.0)
        for name in ("actor_lr", "critic_lr", "max_grad_norm", "gumbel_tau"):
            check_real(self, name, 0.0, open_low=True)
        check_hidden(self)

    @property
    def num_updates(self) -> int:
        return max(1, self.total_steps // (self.num_envs * self.rollout_steps))

    @property
    def gradient_steps(self) -> int:
        """Gradient steps per update."""
        return self.rollout_steps // self.train_every

    @property
    def dist(self) -> str:
        """Continuous actions are clipped to [0, 1] like Pure-MAPPO's (`actions.unit`)."""
        return "gaussian"

    @property
    def smoothing(self) -> bool:
        """Target policy smoothing on (`target_noise` > 0): structure, as `twin_critics`."""
        return self.target_noise > 0

    def hyper(self) -> dict[str, Array]:
        """The traced hyperparameters of a runner state (the warmup and noise-decay lengths
        in env steps among them; with `smoothing`, also `SMOOTHING`)."""
        names = HYPER + (SMOOTHING if self.smoothing else ())
        h = {k: jnp.float32(getattr(self, k)) for k in names}
        h["explore_after"] = jnp.float32(self.warmup_steps)  # uniform actions before
        h["warmup_steps"] = jnp.float32(max(self.warmup_steps, self.batch_size))  # no learning
        h["noise_decay_steps"] = jnp.float32(self.noise_decay_steps or self.total_steps)
        return h

    def compile_key(self) -> MADDPGConfig:
        """This config with every traced or host-only field at its default (with
        `smoothing`, a target_noise of 1: on or off is compiled in, the numbers are not)."""
        traced = HYPER + SMOOTHING
        d = {f.name: f.default for f in dataclasses.fields(self) if f.name in traced}
        if self.smoothing:
            d["target_noise"] = 1.0
        return dataclasses.replace(
            self,
            total_steps=MADDPGConfig.total_steps,
            warmup_steps=MADDPGConfig.warmup_steps,
            noise_decay_steps=MADDPGConfig.noise_decay_steps,
            **d,
        )


# ----------------------------------------------------------------------------- networks


def make_nets(cfg: MADDPGConfig, params: EnvSpec) -> Nets:
    """MU actor: M+1 association logits + (rho, eta); UAV actor: acceleration (2) + K shares."""
    M, K = params.num_uavs, params.num_mus
    return Nets(
        DeterministicActor(cfg.hidden, M + 1, 2),
        DeterministicActor(cfg.hidden, 0, 2 + K),
        QCritic(cfg.hidden),
        QCritic(cfg.hidden),
    )


def init_critic(cfg: MADDPGConfig, critic: QCritic, key: Array, *inputs: Array) -> Any:
    """A critic's weights; with `twin_critics` two independent sets stacked on a leading
    axis, the first drawn from `key` as without."""
    if not cfg.twin_critics:
        return critic.init(key, *inputs)
    pair = [critic.init(k, *inputs) for k in (key, jax.random.fold_in(key, 1))]
    return jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), *pair)


def q_values(cfg: MADDPGConfig, critic: QCritic, w: Any, *inputs: Array) -> Array:
    """Every agent's Q [B, n]; with `twin_critics` both critics' [2, B, n]."""
    if not cfg.twin_critics:
        return critic.apply(w, *inputs)
    return jax.vmap(lambda v: critic.apply(v, *inputs))(w)


def first_critic(cfg: MADDPGConfig, w: Any) -> Any:
    """The weights of the critic the actor's gradient uses: Q1 of the twins (as TD3)."""
    return jax.tree_util.tree_map(lambda x: x[0], w) if cfg.twin_critics else w


# ----------------------------------------------------------------------------- actions


def gumbel_softmax(key: Array, logits: Array, tau: float, hard: bool = True) -> Array:
    """Gumbel-softmax sample of a one-hot vector (Jang et al. 2017).

    soft = softmax((logits + g) / tau), g ~ Gumbel(0, 1). With `hard`, the forward value is
    the one-hot argmax (the Gumbel-max sample, exact in distribution) and the gradient is
    that of `soft` (straight-through estimator).
    """
    g = jax.random.gumbel(key, logits.shape)
    soft = jax.nn.softmax((logits + g) / tau, axis=-1)
    if not hard:
        return soft
    onehot = jax.nn.one_hot(jnp.argmax(soft, axis=-1), logits.shape[-1])
    return onehot + (soft - jax.lax.stop_gradient(soft))  # forward value exactly one-hot


def mu_action_vec(onehot: Array, x: Array) -> Array:
    """The MU action the critics see: [one-hot association (M+1), rho, eta]."""
    return jnp.concatenate([onehot, x], axis=-1)


def uav_action_vec(y: Array, served: Array) -> Array:
    """The UAV action the critics see: [acceleration units (2), shares of served MUs (K)].

    Shares of MUs a UAV does not serve have no effect on the slot, so they are zeroed.
    """
    return jnp.concatenate([y[..., :2], y[..., 2:] * served], axis=-1)


def uav_obs_after(
    own: observations.UAVOwn,
    mu_obs: observations.MUObservation,
    mu: env.MUAction,
    params: EnvSpec,
) -> observations.UAVObservation:
    """`observations.uav_observation(state, mu)` rebuilt from the UAVs' own parts and the MU
    observations (`observations.mu_slots`): how the replay buffer stores UAV observations compactly,
    and how the UAV critic's target sees phase 2 of the next slot under the target MU
    actor's association."""
    return observations.UAVObservation(
        own, observations.mu_slots(own, mu_obs.position, mu_obs.task, mu, params)
    )


def after_motion(
    cfg: MADDPGConfig, y: Array, obs: observations.UAVObservation, params: EnvSpec
) -> Array:
    """What the UAV critic sees of the motion in y ([.., M, 2 + K], [0, 1] units) with
    `critic_after_motion`: the position q' the UAV reaches by the end of the slot
    (`actions.uav_action`, then eq. (31) by `kinematics.fly`), as offsets from q' to its
    target (p_m - q')/X [2] and to each of its MUs alpha_km (w_k - q')/X [K, 2], and their
    lengths, flat [.., M, 3 + 3K]. The critic's own kinematics: a velocity towards a target
    is a smaller offset after the slot, a state feature an MLP reads in every state alike.
    Without the option an empty [.., M, 0]."""
    if not cfg.critic_after_motion:
        return jnp.zeros((*y.shape[:-1], 0))
    X = params.area_side_m
    accel = uav_action(cfg, y, obs, params).accel
    flight = kinematics.fly(
        obs.own.position * X, obs.own.velocity * params.v_max_mps, accel, params
    )
    q = flight.pos / X  # [.., M, 2]
    to_target = obs.own.target - q
    served = obs.mus.served[..., None]
    to_mus = served * (obs.mus.position - q[..., None, :])  # [.., M, K, 2]
    norm = lambda d: jnp.sqrt(jnp.sum(d**2, axis=-1) + 1e-12)  # noqa: E731
    return jnp.concatenate(
        [
            to_target,
            norm(to_target)[..., None],
            to_mus.reshape(*to_mus.shape[:-2], -1),
            obs.mus.served * norm(to_mus),
        ],
        axis=-1,
    )


def uav_critic_own(
    cfg: MADDPGConfig, y: Array, obs: observations.UAVObservation, params: EnvSpec
) -> Array:
    """The UAV critic's per-agent input: the flat observation, with `critic_after_motion`
    followed by `after_motion` of the UAV action y."""
    return jnp.concatenate([observations.flat(obs), after_motion(cfg, y, obs, params)], axis=-1)


# ----------------------------------------------------------------------------- replay buffer


class Transition(NamedTuple):
    """One slot of one environment, stored compactly (UAV observations are rebuilt)."""

    mu_obs: observations.MUObservation  # [K, ...]
    uav_own: observations.UAVOwn  # [M, ...]
    last_mu: env.MUAction  # previous slot's MU action (the lagged UAV observation)
    mu: env.MUAction  # this slot's MU action (assoc int, rho, eta)
    uav: Array  # [M, 2 + K] UAV action in [0, 1] units
    reward_mu: Array  # [K]
    reward_uav: Array  # [M]
    next_mu_obs: observations.MUObservation  # [K, ...] of the state the slot ended in (no reset)
    next_uav_own: observations.UAVOwn  # [M, ...]
    done: Array  # [] 1.0 where the slot ended the episode (a time limit)
    teach_mu: Any = None  # with `cfg.teacher`: its (assoc [K], (rho, eta) [K, 2]) labels
    teach_uav: Any = None  # its motion [M, 2] in [0, 1] units
    labelled: Any = None  # [] 1.0 where the teacher labelled the slot


class Buffer(NamedTuple):
    """Fixed-size ring buffer: `data` leaves have a leading capacity axis C."""

    data: Any
    ptr: Array  # int32, next slot to write
    size: Array  # int32, filled slots (<= C)

    @staticmethod
    def init(example: Any, capacity: int) -> Buffer:
        """An empty buffer shaped like one `example` item."""
        data = jax.tree_util.tree_map(
            lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example
        )
        z = jnp.zeros((), jnp.int32)
        return Buffer(data, z, z)

    @property
    def capacity(self) -> int:
        return jax.tree_util.tree_leaves(self.data)[0].shape[0]

    def add(self, batch: Any) -> Buffer:
        """Write the n items of `batch` (leading axis n) at ptr, ptr+1, ... modulo C."""
        n = jax.tree_util.tree_leaves(batch)[0].shape[0]
        C = self.capacity
        idx = (self.ptr + jnp.arange(n, dtype=jnp.int32)) % C
        data = jax.tree_util.tree_map(lambda d, b: d.at[idx].set(b), self.data, batch)
        return Buffer(data, (self.ptr + n) % C, jnp.minimum(self.size + n, C).astype(jnp.int32))

    def sample(self, key: Array, batch_size: int) -> Any:
        """`batch_size` items drawn uniformly with replacement from the filled slots."""
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(self.size, 1))
        return jax.tree_util.tree_map(lambda d: d[idx], self.data)


def soft_update(online: Any, target: Any, tau: Array | float) -> Any:
    """Polyak averaging of the target networks: phi' <- tau phi + (1 - tau) phi'."""
    return jax.tree_util.tree_map(lambda o, t: tau * o + (1.0 - tau) * t, online, target)


# ----------------------------------------------------------------------------- losses


def actor_inputs(cfg: MADDPGConfig, obs: observations.Observations) -> tuple[tuple, tuple]:
    """(MU actor's inputs, UAV actor's inputs) at observations obs: the flat vectors."""
    return (observations.flat(obs.mu),), (observations.flat(obs.uav),)


def critic_inputs(
    mu_obs: observations.MUObservation,
    uav_lag: observations.UAVObservation,
    uav_obs: observations.UAVObservation,
    a_mu: Array,
) -> tuple[Array, Array]:
    """(MU critic state, UAV critic state) of a batch: every MU observation with the lagged
    UAV observations, and every observation after phase 2 with the MU actions."""
    mu = observations.flat(mu_obs)
    return joint_state(mu, observations.flat(uav_lag)), joint_state(
        mu, observations.flat(uav_obs), a_mu
    )


def smoothed(cfg: MADDPGConfig, hyper: dict, key: Array, x: Array) -> Array:
    """TD3's target policy smoothing of a target actor's continuous actions x in [0, 1]:
    x + clip(eps, -target_noise_clip, target_noise_clip), eps ~ N(0, target_noise^2),
    clipped to [0, 1]; x itself without `smoothing`."""
    if not cfg.smoothing:
        return x
    c = hyper["target_noise_clip"]
    eps = jnp.clip(hyper["target_noise"] * jax.random.normal(key, x.shape), -c, c)
    return jnp.clip(x + eps, 0.0, 1.0)


def td_target(cfg: MADDPGConfig, reward: Array, gamma: Array, q_next: Array) -> Array:
    """y = r + gamma Q'; with `twin_critics` (q_next [2, ...]) y = r + gamma min(Q1', Q2'),
    TD3's clipped double Q."""
    q = jnp.min(q_next, axis=0) if cfg.twin_critics else q_next
    return jax.lax.stop_gradient(reward + gamma * q)


def q_loss(q: Array, y: Array) -> Array:
    """mean (Q - y)^2; with twin critics (q [2, ...], y [...]) the sum of their two means."""
    if q.ndim == y.ndim:
        return jnp.mean((q - y) ** 2)
    return jnp.sum(jnp.mean((q - y) ** 2, axis=tuple(range(1, q.ndim))))


def critic_targets(
    nets: Nets,
    cfg: MADDPGConfig,
    params: EnvSpec,
    target: dict,
    hyper: dict,
    b: Transition,
    key: Array,
) -> tuple[Array, Array]:
    """The critic targets (y_mu [B, K], y_uav [B, M]) of a replay minibatch `b`:
    y = r + gamma Q'(x_{t+1}, mu'(o_{t+1})) from the target actors and critics.

    The target MU action is the target actor's argmax association and its (rho, eta); the
    UAVs' phase 2 of the next slot is rebuilt under it. With `smoothing`, (rho, eta) and
    the UAV actions are `smoothed` (keys from `key`) before anything sees them, the UAV
    observation of the next slot included. The association stays the argmax: a discrete
    choice has no neighbourhood for the noise to smooth Q over, and a Gumbel sample of the
    target logits would spread as the logits' scale does, not as target_noise says.
    """
    M = params.num_uavs
    v_after = jax.vmap(uav_obs_after, in_axes=(0, 0, 0, None))
    k_mu, k_uav = jax.random.split(key)
    nxt_lag = v_after(b.next_uav_own, b.next_mu_obs, b.mu, params)
    nxt_mu_in = observations.flat(b.next_mu_obs)
    t_mu = nets.actor_mu.apply(target["actor_mu"], nxt_mu_in)
    t_assoc = jnp.argmax(t_mu["logits"], axis=-1)
    t_x = smoothed(cfg, hyper, k_mu, t_mu["x"])
    nxt_uav_obs = v_after(b.next_uav_own, b.next_mu_obs, mu_action(cfg, (t_assoc, t_x)), params)
    nxt_uav_in = observations.flat(nxt_uav_obs)
    t_y = nets.actor_uav.apply(target["actor_uav"], nxt_uav_in)["x"]
    t_a_mu = mu_action_vec(jax.nn.one_hot(t_assoc, M + 1), acting_x(cfg, t_x))
    ts_mu, ts_uav = critic_inputs(b.next_mu_obs, nxt_lag, nxt_uav_obs, t_a_mu)
    q_mu = q_values(cfg, nets.critic_mu, target["critic_mu"], ts_mu, t_a_mu, nxt_mu_in)
    t_y_on = smoothed(cfg, hyper, k_uav, t_y)
    t_a_uav = uav_action_vec(t_y_on, nxt_uav_obs.mus.served)
    t_own = uav_critic_own(cfg, t_y_on, nxt_uav_obs, params)
    q_uav = q_values(cfg, nets.critic_uav, target["critic_uav"], ts_uav, t_a_uav, t_own)
    return (
        td_target(cfg, b.reward_mu, hyper["gamma_mu"], q_mu),
        td_target(cfg, b.reward_uav, hyper["gamma"], q_uav),
    )


def losses(
    nets: Nets,
    cfg: MADDPGConfig,
    params: EnvSpec,
    w: dict,
    target: dict,
    hyper: dict,
    b: Transition,
    key: Array,
) -> tuple[Array, dict]:
    """Critic and actor losses of both types on a replay minibatch `b` [B, ...]:

        y_k = r_k + gamma Q'_k(x_{t+1}, mu'(o_{t+1}))                     (`critic_targets`)
        L(phi) = mean_k (Q_k(x_t, a_t) - y_k)^2
        grad J(theta) = mean_k grad_theta mu(o_k) grad_{a_k} Q_k(x_t, a_1..mu(o_k)..a_n)

    The slot ending an episode is a time limit, not a terminal state, so targets always
    bootstrap from the slot's true next observation (kept before the auto-reset). With
    `twin_critics`, L sums both critics' errors from the one target and the actors ascend
    Q1 (TD3).
    """
    M = params.num_uavs
    k_target = key
    if cfg.smoothing:  # without, the actor's key is the one from before smoothing
        key, k_target = jax.random.split(key)
    y_mu, y_uav = critic_targets(nets, cfg, params, target, hyper, b, k_target)
    v_after = jax.vmap(uav_obs_after, in_axes=(0, 0, 0, None))
    uav_lag = v_after(b.uav_own, b.mu_obs, b.last_mu, params)
    uav_obs = v_after(b.uav_own, b.mu_obs, b.mu, params)
    served = uav_obs.mus.served
    a_mu = mu_action_vec(jax.nn.one_hot(b.mu.assoc, M + 1), jnp.stack([b.mu.rho, b.mu.eta], -1))
    a_uav = uav_action_vec(b.uav, served)
    mu_in, uav_in = observations.flat(b.mu_obs), observations.flat(uav_obs)
    s_mu, s_uav = critic_inputs(b.mu_obs, uav_lag, uav_obs, a_mu)
    q_mu = q_values(cfg, nets.critic_mu, w["critic_mu"], s_mu, a_mu, mu_in)
    q_uav = q_values(
        cfg,
        nets.critic_uav,
        w["critic_uav"],
        s_uav,
        a_uav,
        uav_critic_own(cfg, b.uav, uav_obs, params),
    )
    l_q_mu, l_q_uav = q_loss(q_mu, y_mu), q_loss(q_uav, y_uav)

    # Actors: each agent's own action replaced by its policy's, the others' kept.
    frozen = jax.lax.stop_gradient(
        {"mu": first_critic(cfg, w["critic_mu"]), "uav": first_critic(cfg, w["critic_uav"])}
    )
    out_mu = nets.actor_mu.apply(w["actor_mu"], mu_in)
    onehot = gumbel_softmax(key, out_mu["logits"], hyper["gumbel_tau"])
    pi_mu = mu_action_vec(onehot, acting_x(cfg, out_mu["x"]))
    l_pi_mu = -jnp.mean(nets.critic_mu.apply(frozen["mu"], s_mu, a_mu, mu_in, pi_mu))
    l_pi_mu = l_pi_mu + hyper["logit_reg"] * jnp.mean(out_mu["logits"] ** 2)
    y_pi = nets.actor_uav.apply(w["actor_uav"], uav_in)["x"]
    pi_uav = uav_action_vec(y_pi, served)
    own_pi = uav_critic_own(cfg, y_pi, uav_obs, params)
    l_pi_uav = -jnp.mean(nets.critic_uav.apply(frozen["uav"], s_uav, a_uav, own_pi, pi_uav))
    total = l_q_mu + l_q_uav + l_pi_mu + l_pi_uav
    aux = {
        "losses/q_mu": l_q_mu,
        "losses/q_uav": l_q_uav,
        "losses/actor_mu": l_pi_mu,
        "losses/actor_uav": l_pi_uav,
        "charts/q_mean_mu": jnp.mean(q_mu),
        "charts/q_mean_uav": jnp.mean(q_uav),
    }
    if cfg.teacher:
        bc_mu, bc_uav = imitation(cfg, b, out_mu, y_pi)
        total = total + hyper["bc_coef"] * (bc_mu + bc_uav)
        aux |= {"losses/bc_mu": bc_mu, "losses/bc_uav": bc_uav}
    return total, aux


def imitation(cfg: MADDPGConfig, b: Transition, out_mu: dict, y_uav: Array) -> tuple[Array, Array]:
    """The kickstart errors of a replay minibatch, each the mean over its labelled samples:
    per MU the association's cross-entropy -log softmax(logits)[teacher's choice] plus the
    squared error of (rho, eta) (eta only with `compress`), per UAV the squared error of
    its motion; the deterministic actors' analogue of MAPPO's -log pi (`kickstart.loss`),
    as in TD3+BC (Fujimoto & Gu 2021). Returns (MU term, UAV term)."""
    assoc, x = b.teach_mu
    logp = jax.nn.log_softmax(out_mu["logits"], axis=-1)
    ce = -jnp.take_along_axis(logp, assoc[..., None], axis=-1)[..., 0]  # [B, K]
    err_x = jnp.sum((acting_x(cfg, out_mu["x"]) - acting_x(cfg, x)) ** 2, axis=-1)
    err_motion = jnp.sum((y_uav[..., :2] - b.teach_uav) ** 2, axis=-1)  # [B, M]
    n = jnp.maximum(jnp.sum(b.labelled), 1.0)
    mean = lambda e: jnp.sum(b.labelled * jnp.mean(e, axis=-1)) / n  # noqa: E731
    return mean(ce + err_x), mean(err_motion)


def loss_keys(cfg: MADDPGConfig) -> tuple[str, ...]:
    """The names `losses` logs (and `charts/nonfinite_share`), with a teacher its terms."""
    keys = (
        "losses/q_mu",
        "losses/q_uav",
        "losses/actor_mu",
        "losses/actor_uav",
        "charts/q_mean_mu",
        "charts/q_mean_uav",
        "charts/nonfinite_share",
    )
    return (*keys, "losses/bc_mu", "losses/bc_uav") if cfg.teacher else keys


def _where(ok: Array, new: Any, old: Any) -> Any:
    """`new` where the scalar `ok`, else `old`, leaf by leaf."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new, old)


def policy_step(cfg: MADDPGConfig, hyper: dict, steps: Array) -> Array:
    """Whether the gradient step taken after `steps` env steps also updates the actors and
    the targets: the policy_delay-th, 2 policy_delay-th, .. step since learning began (the
    first step is the one after which the buffer holds hyper["warmup_steps"] transitions;
    a skipped non-finite step counts)."""
    u = cfg.num_envs * cfg.train_every  # env steps per gradient step
    first = jnp.ceil(hyper["warmup_steps"] / u).astype(jnp.int32)  # steps // u at step 1
    return (steps // u - first + 1) % cfg.policy_delay == 0


def keep_actors(on: Array, new: tuple[dict, Any], old: tuple[dict, Any]) -> tuple[dict, Any]:
    """(weights, optimiser state) `new` with the actors' weights and Adam states `old`'s
    unless `on` (`common.optimizer` keeps one state per network, by name)."""
    (w, opt), (w0, opt0) = new, old
    pick = lambda k, a, b: _where(on, a, b) if k.startswith("actor") else a  # noqa: E731
    inner = {k: pick(k, s, opt0.inner_states[k]) for k, s in opt.inner_states.items()}
    return {k: pick(k, v, w0[k]) for k, v in w.items()}, opt._replace(inner_states=inner)


# ----------------------------------------------------------------------------- trainer


class RunnerState(NamedTuple):
    weights: dict  # online actor_mu, actor_uav, critic_mu, critic_uav (twins: stacked)
    target: dict  # target networks, same structure
    opt_state: Any
    buffer: Buffer
    env_state: env.EnvState
    stats: EpisodeStats
    hyper: dict
    key: Array
    update: Array


def init_runner(
    cfg: MADDPGConfig, params: EnvSpec, nets: Nets, key: Array, hyper: dict | None = None
) -> RunnerState:
    """A fresh runner: the four networks (targets as copies), the optimiser, an empty
    replay buffer shaped like one transition (with the teacher's label fields when
    kickstarted), and `num_envs` reset environments."""
    hyper = cfg.hyper() if hyper is None else hyper
    N, K, M = cfg.num_envs, params.num_mus, params.num_uavs
    (k_a1, k_a2, k_c1, k_c2, key), env_state, obs0 = init_envs(key, params, N)
    mu0, uav0 = observations.flat(obs0.mu), observations.flat(obs0.uav)
    a_mu0 = jnp.zeros((K, M + 3))
    a_uav0 = jnp.zeros((M, 2 + K))
    s_mu0, s_uav0 = critic_inputs(obs0.mu, obs0.uav, obs0.uav, a_mu0)
    own0 = uav_critic_own(cfg, a_uav0, obs0.uav, params)
    w = {
        "actor_mu": nets.actor_mu.init(k_a1, mu0),
        "actor_uav": nets.actor_uav.init(k_a2, uav0),
        "critic_mu": init_critic(cfg, nets.critic_mu, k_c1, s_mu0, a_mu0, mu0),
        "critic_uav": init_critic(cfg, nets.critic_uav, k_c2, s_uav0, a_uav0, own0),
    }
    idle = mdp.idle_mu_action(params)  # a reset state's last MU action
    example = Transition(
        obs0.mu, obs0.uav.own, idle, idle, a_uav0, jnp.zeros((K,)), jnp.zeros((M,)),
        obs0.mu, obs0.uav.own, jnp.zeros(()),
    )  # fmt: skip
    if cfg.teacher:
        labels = ((jnp.zeros((K,), jnp.int32), jnp.zeros((K, 2))), jnp.zeros((M, 2)))
        example = example._replace(teach_mu=labels[0], teach_uav=labels[1], labelled=jnp.zeros(()))
    return RunnerState(
        w,
        jax.tree_util.tree_map(jnp.copy, w),
        optimizer(hyper).init(w),
        Buffer.init(example, cfg.buffer_size),
        env_state,
        EpisodeStats.init(N),
        hyper,
        key,
        jnp.zeros((), jnp.int32),
    )


def exploration_std(hyper: dict, steps: Array) -> Array:
    """The Gaussian exploration std after `steps` env steps: noise_std falling linearly to
    noise_std_final over noise_decay_steps."""
    frac = jnp.clip(steps / hyper["noise_decay_steps"], 0.0, 1.0)
    return hyper["noise_std"] + (hyper["noise_std_final"] - hyper["noise_std"]) * frac


def explore(on: Array, k_noise: Array, k_uniform: Array, out: Array, std: Array) -> Array:
    """A [0, 1]-unit action sample: the actor's output plus N(0, std^2) noise, clipped to
    [0, 1]; before `explore_after` (`on` False) uniform on [0, 1] (the warm-up)."""
    noisy = out + std * jax.random.normal(k_noise, out.shape)
    return jnp.clip(jnp.where(on, noisy, jax.random.uniform(k_uniform, out.shape)), 0.0, 1.0)


def rollout_step(
    cfg: MADDPGConfig, params: EnvSpec, nets: Nets, teach: Any, carry: tuple, key: Array
) -> tuple[tuple, dict]:
    """One slot of every env: the MUs act (Gumbel-max association, noisy (rho, eta)), the
    UAVs observe their MUs and act (noisy motion and shares), the N transitions go to the
    replay buffer (labelled by the teacher on its slots when kickstarted)."""
    w, h, env_state, buffer, stats, steps = carry
    N, K, M = cfg.num_envs, params.num_mus, params.num_uavs
    k_gum, k_x, k_y, k_r, k_env = jax.random.split(key, 5)
    on = steps >= h["explore_after"]
    std = exploration_std(h, steps)
    k_assoc, k_ux, k_uy = jax.random.split(k_r, 3)  # the warm-up's uniform draws
    # Phase 1: MUs observe and act.
    mu_obs = observations.batch_mu_observation(env_state, params)
    out_mu = nets.actor_mu.apply(w["actor_mu"], observations.flat(mu_obs))
    g = jax.random.gumbel(k_gum, out_mu["logits"].shape)
    assoc = jnp.where(
        on,
        jnp.argmax(out_mu["logits"] + g, axis=-1),
        jax.random.randint(k_assoc, (N, K), 0, M + 1),
    )
    mu_act = mu_action(cfg, (assoc, explore(on, k_x, k_ux, out_mu["x"], std)))
    # Phase 2: UAVs observe their MUs' rho and eta, then act.
    uav_obs = observations.batch_uav_observation(env_state, mu_act, params)
    y_out = nets.actor_uav.apply(w["actor_uav"], observations.flat(uav_obs))["x"]
    y = explore(on, k_y, k_uy, y_out, std)
    actions = env.Actions(mu_act, uav_action(cfg, y, uav_obs, params))
    final, env_next, rew, done, info = env.batch_step_states(k_env, env_state, actions, params)
    tr = Transition(
        mu_obs,
        uav_obs.own,
        env_state.last_mu_action,
        mu_act,
        y,
        rew.mu,
        rew.uav,
        observations.batch_mu_observation(final, params),
        observations.batch_uav_own_observation(final, params),
        done.astype(jnp.float32),
    )
    if cfg.teacher:  # the states the learner visits, labelled as MAPPO's (DAgger)
        slot = (steps // N) % cfg.rollout_steps
        labelling = kickstart.labelling(cfg, h["bc_coef"] > 0, slot)
        teach_mu, teach_uav = teach(env_state, mu_act, jax.random.fold_in(key, 1), labelling)
        labelled = jnp.broadcast_to(labelling.astype(jnp.float32), (N,))
        tr = tr._replace(teach_mu=teach_mu, teach_uav=teach_uav, labelled=labelled)
    metrics = slot_log(info)
    metrics["reward_mu"] = jnp.mean(rew.mu)
    metrics["reward_uav"] = jnp.mean(rew.uav)
    metrics["noise_std"] = jnp.where(on, std, 1.0)
    stats = stats.add(rew.mu, rew.uav, done)
    return (w, h, env_next, buffer.add(tr), stats, steps + N), metrics


def grad_step(
    cfg: MADDPGConfig,
    params: EnvSpec,
    nets: Nets,
    carry: tuple,
    batch: Transition,
    key: Array,
    steps: Array,
) -> tuple[tuple, dict]:
    """One step on `batch`, skipped (weights and optimiser kept) where the loss or a
    gradient is not finite: one NaN transition in the buffer would otherwise make every
    weight NaN for good, and NaN actors decode to local-only and hovering UAVs
    (`slot.sanitize_actions`). `charts/nonfinite_share` logs the skipped share. With
    `policy_delay`, the actors and the targets move on `policy_step`s only."""
    w0, target, opt0, h = carry
    (loss, aux), grads = jax.value_and_grad(losses, argnums=3, has_aux=True)(
        nets, cfg, params, w0, target, h, batch, key
    )
    ok = jnp.isfinite(loss) & jnp.all(
        jnp.stack([jnp.all(jnp.isfinite(g)) for g in jax.tree_util.tree_leaves(grads)])
    )
    upd, opt_new = optimizer(h).update(grads, opt0, w0)
    w_new = optax.apply_updates(w0, upd)
    w, opt = _where(ok, w_new, w0), _where(ok, opt_new, opt0)
    aux["charts/nonfinite_share"] = 1.0 - ok.astype(jnp.float32)
    new_target = soft_update(w, target, h["tau"])
    if cfg.policy_delay > 1:  # TD3's delayed policy updates
        on = policy_step(cfg, h, steps)
        w, opt = keep_actors(on, (w, opt), (w0, opt0))
        new_target = _where(on, new_target, target)
    return (w, new_target, opt, h), aux


def chunk(
    cfg: MADDPGConfig, params: EnvSpec, nets: Nets, teach: Any, carry: tuple, key: Array
) -> tuple[tuple, tuple]:
    """`train_every` slots of all envs, then one gradient step once warmed up."""
    w, target, opt, h, buffer, env_state, stats, steps = carry
    k_roll, k_grad = jax.random.split(key)
    (_, _, env_state, buffer, stats, steps), info = jax.lax.scan(
        functools.partial(rollout_step, cfg, params, nets, teach),
        (w, h, env_state, buffer, stats, steps),
        jax.random.split(k_roll, cfg.train_every),
    )
    ready = buffer.size >= h["warmup_steps"]
    # The minibatch is gathered outside the cond, so the buffer is no operand of it.
    k_s, k_g = jax.random.split(k_grad)
    batch = buffer.sample(k_s, cfg.batch_size)
    zeros = {k: jnp.zeros(()) for k in loss_keys(cfg)}
    (w, target, opt, h), aux = jax.lax.cond(
        ready,
        lambda c: grad_step(cfg, params, nets, c, batch, k_g, steps),
        lambda c: (c, zeros),
        (w, target, opt, h),
    )
    return (w, target, opt, h, buffer, env_state, stats, steps), (info, aux, ready)


def update(
    cfg: MADDPGConfig, params: EnvSpec, nets: Nets, teach: Any, runner: RunnerState
) -> tuple[RunnerState, dict]:
    """One update: `gradient_steps` chunks (`chunk`), then its log: the slots' env
    metrics, the losses averaged over the gradient steps taken, and the charts."""
    key, k_upd = jax.random.split(runner.key)
    steps = runner.update * (cfg.num_envs * cfg.rollout_steps)
    h = kickstart.weight(cfg, runner.hyper, runner.update)  # this update's bc_coef
    carry = (runner.weights, runner.target, runner.opt_state, h, runner.buffer)
    (w, target, opt, _, buffer, env_state, stats, _), (info, aux, ready) = jax.lax.scan(
        functools.partial(chunk, cfg, params, nets, teach),
        (*carry, runner.env_state, runner.stats, steps),
        jax.random.split(k_upd, cfg.gradient_steps),
    )
    n_ready = jnp.maximum(jnp.sum(ready), 1)
    stats, episode_log = stats.flush()
    metrics = {f"env/{k}": jnp.mean(v) for k, v in info.items() if k not in _CHART_KEYS}
    metrics.update({k: jnp.sum(v) / n_ready for k, v in aux.items()})
    metrics.update(episode_log)
    metrics["charts/reward_mu"] = jnp.mean(info["reward_mu"])
    metrics["charts/reward_uav"] = jnp.mean(info["reward_uav"])
    metrics["charts/noise_std"] = jnp.mean(info["noise_std"])
    metrics["charts/gradient_steps"] = jnp.sum(ready).astype(jnp.float32)
    metrics["charts/buffer_size"] = buffer.size.astype(jnp.float32)
    if cfg.teacher:
        metrics["charts/bc_coef"] = h["bc_coef"]
    new = RunnerState(
        w, target, opt, buffer, env_state, stats, runner.hyper, key, runner.update + 1
    )
    return new, metrics


def make_trainer(cfg: MADDPGConfig, params: EnvSpec) -> Trainer:
    """MADDPG as `common.Trainer`: `init(key, hyper)` (`init_runner`) and one
    `update(runner)` (`update`), with the config's nets and teacher.

    update = `rollout_steps` slots of the `num_envs` environments (`rollout_step`); after
    every `train_every` of them, once the buffer holds `warmup_steps` transitions, one
    gradient step on a sampled minibatch (`grad_step`, `losses`), then the Polyak update
    of all four target networks (with `policy_delay` > 1 the critics step every time, the
    actors and the targets on every policy_delay-th step only, TD3's delayed policy
    updates).
    """
    nets = make_nets(cfg, params)
    teach = kickstart.teacher(cfg, params)
    return Trainer(
        cfg,
        params,
        nets,
        functools.partial(init_runner, cfg, params, nets),
        functools.partial(update, cfg, params, nets, teach),
    )


_CHART_KEYS = ("reward_mu", "reward_uav", "noise_std")


def deterministic_policy(cfg: MADDPGConfig, params: EnvSpec, weights: dict) -> Policy:
    """The decentralised deterministic policy: argmax association, the actors' continuous
    outputs, no exploration noise."""
    nets = make_nets(cfg, params)

    def mu(key: Array, state: env.EnvState, params: EnvSpec) -> env.MUAction:
        out = nets.actor_mu.apply(
            weights["actor_mu"], observations.flat(observations.mu_observation(state, params))
        )
        return mu_action(cfg, (jnp.argmax(out["logits"], axis=-1), out["x"]))

    def uav(key: Array, state: env.EnvState, m: env.MUAction, params: EnvSpec) -> env.UAVAction:
        obs = observations.uav_observation(state, m, params)
        out = nets.actor_uav.apply(weights["actor_uav"], observations.flat(obs))
        return uav_action(cfg, out["x"], obs, params)

    return Policy(mu, uav)


def sampling_policy(cfg: MADDPGConfig, params: EnvSpec, weights: dict) -> Policy:
    """MADDPG's actors are deterministic; exploration noise belongs to training only, so
    the policy to evaluate is the deterministic one."""
    return deterministic_policy(cfg, params, weights)
