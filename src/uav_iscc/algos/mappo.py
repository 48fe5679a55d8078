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

Each update: rollout, then GAE per agent type with the time limit as a truncation (the
episode's last slot bootstraps from the state it ended in, the UAV critic from the phase-2
observation under the current MU policy), then PPO with the (rho, eta) log-prob of a
local MU and the CPU shares of unserved MUs masked out.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import Array

from uav_iscc import env
from uav_iscc.agents.distributions import (
    Beta,
    Categorical,
    Gaussian,
    Levels,
    Pair,
    ZeroInflated,
)
from uav_iscc.agents.networks import (
    Actor,
    AttentionCritic,
    MLPCritic,
    PairwiseMUActor,
    SlotUAVActor,
)
from uav_iscc.algos import lagrangian
from uav_iscc.algos.actions import motion_units, mu_action, uav_action, unit
from uav_iscc.algos.common import (
    EpisodeStats,
    Nets,
    Trainer,
    check_bool,
    check_choice,
    check_hidden,
    check_int,
    check_real,
    init_envs,
    joint_state,
    optimizer,
    slot_log,
)
from uav_iscc.algos.policy import Policy
from uav_iscc.params import EnvParams

ALGOS = ("atb-mappo", "beta-mappo", "pure-mappo")
ARCHS = ("paper", "structured")
MOTIONS = ("acceleration", "velocity")
ASSOCS = ("parallel", "sequential")
COMPRESS_HEADS = ("beta", "gated", "levels")
# The levels of compress_head = "levels": eta in {0, 1/4, 1/2, 3/4, 1}, energy-min's grid.
ETA_LEVELS = 5
POINTS = ("mean", "mode", "median")  # the deterministic policy's summary of a continuous head
# Inert without a teacher.
KICKSTART = ("teacher", "bc_coef", "bc_steps", "teacher_labels", "teacher_every")
ADAM_EPS = 1e-5  # MAPPO's usual Adam epsilon
BC_EPS = 1e-2  # a teacher's rho, eta are kept in [BC_EPS, 1 - BC_EPS] (finite Beta log-prob)

# Fields that only enter as numbers (traced in `RunnerState.hyper`, not compiled in).
HYPER = (
    "gamma_mu",
    "gamma_uav",
    "gae_lambda_mu",
    "gae_lambda_uav",
    "clip",
    "value_clip",
    "ent_coef",
    "actor_lr",
    "critic_lr",
    "max_grad_norm",
    "huber_delta",
    "bc_coef",
)


@dataclasses.dataclass(frozen=True)
class MAPPOConfig:
    """Trainer settings. Table III values where the paper gives them (docs/model.md)."""

    algo: str = "atb-mappo"
    num_envs: int = 10
    rollout_steps: int = 200  # one episode per environment per update (Algorithm 1)
    total_steps: int = 60_000  # Table III: 300 episodes x 200 slots
    epochs: int = 5  # PPO epochs (MAPPO usual range 5-15; 5 for CPU time)
    num_minibatches: int = 2
    gamma_mu: float = 0.98  # Table III
    gamma_uav: float = 0.98  # Table III
    gae_lambda_mu: float = 0.95
    gae_lambda_uav: float = 0.95
    clip: float = 0.2
    value_clip: float = 0.2  # 0: no value clipping
    ent_coef: float = 0.01
    actor_lr: float = 5e-4  # Table III
    critic_lr: float = 5e-4
    max_grad_norm: float = 10.0
    hidden: tuple[int, ...] = (64, 128)  # Table III: 2 hidden layers of 64 and 128
    features: int = 64  # Table III: feature length
    heads: int = 4  # Table III: attention heads
    value_norm: bool = True
    adv_norm: bool = True
    huber_delta: float = 10.0
    # Over the last `anneal_steps` env steps the learning rates and the entropy bonus fall
    # linearly towards 0 (`annealed`); 0 = constant, as in the paper.
    anneal_steps: int = 0
    gaussian_log_std: float = -1.0  # initial log-std of Pure-MAPPO in [0, 1] action units
    arch: str = "paper"  # "paper" (Table III MLP actors) or "structured" (docs/learning.md)
    embed: int = 32  # width of the structured actors' per-pair and per-slot layers
    beta_param: str = "softplus"  # Beta heads: "softplus" (alpha, beta = softplus + 1) or "mean"
    # With beta_param = "mean": least concentration k of every Beta head (`Beta.from_mean`).
    beta_min_conc: float = 0.0
    # False: the MU actor does not choose the compression ratio (eta = 0, left out of the
    # log-prob, the entropy and the kickstart term; docs/learning.md).
    compress: bool = True
    # The eta head: "beta", one unimodal Beta (or Gaussian) like rho's; "gated", a coin
    # "compress or not" and a Beta level (`distributions.ZeroInflated`), which can put some
    # tasks at eta = 0 and others at a high eta; "levels", a categorical over ETA_LEVELS
    # evenly spaced values of [0, 1] (`distributions.Levels`), energy-min's own grid
    # (docs/learning.md).
    compress_head: str = "beta"
    uav_motion: str = "acceleration"  # what the UAV actor commands: acceleration or velocity
    # "parallel": every MU chooses its UAV at once (the paper); "sequential": one after
    # another in index order, each seeing what those before it committed to every UAV
    # (`env.committed_load`, `sequential_choice`; needs arch = "structured").
    assoc: str = "parallel"
    # Kickstarting (Schmitt et al. 2018; docs/learning.md): a heuristic of
    # `algos.heuristics` labels the states the rollout visits, and the loss adds
    # bc_coef x -log pi(teacher's action), the weight falling linearly to 0 over the first
    # `bc_steps` env steps (0: constant). "" = no teacher (the paper).
    teacher: str = ""
    bc_coef: float = 0.0
    bc_steps: int = 0
    # The MU labels: the teacher's own "joint" action, or its "reactive" one given the MUs'
    # actual choices (`heuristics.REACTIVE`); with assoc = "sequential" the reactive term
    # is conditioned on the actual choices of the MUs before (DAgger; docs/learning.md).
    teacher_labels: str = "joint"
    # The teacher labels the rollout's slots t = 0, k, 2k, .. of every update (k =
    # teacher_every), all envs at each; the kickstart term is the mean over those states.
    teacher_every: int = 1
    # The deterministic policy's continuous actions: the distribution's "mean" (the paper),
    # its "mode" (with beta_param = "mean", the head's m itself) or its "median" (between
    # the two; docs/learning.md). Evaluation only: training samples either way.
    deterministic: str = "mean"
    # The constraints (deadlines, R_rad >= R_min; docs/learning.md, "Constraints by
    # Lagrange multipliers"): "penalty", the env's hand-set prices c_T, c_R in the reward
    # (the paper, `tuned`); "lagrangian", a multiplier per constraint that a PID step
    # moves after every rollout, critics with a value per cost, and the training env's
    # c_T = c_R = 0 (`algos.lagrangian`). The fields below act under "lagrangian" only.
    constraints: str = "penalty"
    latency_limit: float = 0.01  # d: the late fraction of tasks allowed (the target, 1 %)
    radar_limit: float = 0.1  # d: the radar-miss fraction of UAV-slots allowed (10 %)
    lambda_lr: float = 5.0  # Ki, the dual-ascent step: J per unit of violation per update
    lambda_kp: float = 0.0  # Kp (0 with lambda_kd = 0: plain dual ascent)
    lambda_kd: float = 0.0  # Kd, on a rising cost only
    lambda_latency_init: float = 2.0  # J per late task (the `tuned` preset's c_T)
    lambda_radar_init: float = 1.0  # J per unit of radar shortfall (the env's default c_R)

    def __post_init__(self) -> None:
        check_choice(self, "algo", ALGOS)
        check_choice(self, "arch", ARCHS)
        check_choice(self, "uav_motion", MOTIONS)
        check_choice(self, "beta_param", ("softplus", "mean"))
        check_real(self, "beta_min_conc", 0.0)
        for name in ("compress", "value_norm", "adv_norm"):
            check_bool(self, name)
        if self.beta_min_conc > 0 and self.beta_param != "mean":
            raise ValueError(
                f"MAPPOConfig.beta_min_conc = {self.beta_min_conc!r} needs beta_param = 'mean' "
                f"(the concentration parametrisation), not {self.beta_param!r}"
            )
        check_choice(self, "assoc", ASSOCS)
        check_choice(self, "compress_head", COMPRESS_HEADS)
        if self.compress_head != "beta" and not self.compress:
            raise ValueError(
                f"MAPPOConfig.compress_head = {self.compress_head!r} needs compress = True (the "
                "MUs choose eta), not compress = False"
            )
        check_choice(self, "deterministic", POINTS)
        if self.assoc == "sequential" and self.arch != "structured":
            raise ValueError(
                f"MAPPOConfig.assoc = 'sequential' needs arch = 'structured' (the pairwise MU "
                f"actor), not arch = {self.arch!r}"
            )
        for name in (
            "num_envs", "rollout_steps", "total_steps", "epochs", "num_minibatches", "embed",
        ):  # fmt: skip
            check_int(self, name, 1)
        if (self.num_envs * self.rollout_steps) % self.num_minibatches:
            raise ValueError(
                f"MAPPOConfig.num_minibatches = {self.num_minibatches} must divide "
                f"num_envs * rollout_steps = {self.num_envs * self.rollout_steps}"
            )
        check_hidden(self)
        for name in ("features", "heads"):
            check_int(self, name, 1)
        if self.algo == "atb-mappo" and self.features % self.heads:
            raise ValueError(
                f"MAPPOConfig.heads = {self.heads} must divide features = {self.features} "
                "(the attention critic splits the features over its heads)"
            )
        for name in ("gamma_mu", "gamma_uav", "gae_lambda_mu", "gae_lambda_uav"):
            check_real(self, name, 0.0, 1.0)
        for name in ("clip", "actor_lr", "critic_lr", "max_grad_norm", "huber_delta"):
            check_real(self, name, 0.0, open_low=True)
        for name in ("value_clip", "ent_coef"):
            check_real(self, name, 0.0)
        check_int(self, "anneal_steps", 0)
        check_real(self, "gaussian_log_std", -math.inf)
        from uav_iscc.algos import heuristics

        if self.teacher not in ("", *heuristics.POLICIES):
            raise ValueError(
                f"MAPPOConfig.teacher = {self.teacher!r}; allowed: '' (none) or one of "
                f"{', '.join(heuristics.POLICIES)}"
            )
        check_real(self, "bc_coef", 0.0)
        check_int(self, "bc_steps", 0)
        check_choice(self, "teacher_labels", ("joint", "reactive"))
        check_int(self, "teacher_every", 1)
        if self.teacher_every > self.rollout_steps:
            raise ValueError(
                f"MAPPOConfig.teacher_every = {self.teacher_every} must be at most rollout_steps "
                f"= {self.rollout_steps} (the teacher labels slots 0, k, 2k, .. of a rollout)"
            )
        if self.teacher_labels == "reactive" and self.teacher not in heuristics.REACTIVE:
            raise ValueError(
                f"MAPPOConfig.teacher_labels = 'reactive' needs a teacher with reactive labels, "
                f"one of {', '.join(heuristics.REACTIVE)} (teacher = {self.teacher!r})"
            )
        if self.bc_coef > 0 and not self.teacher:
            raise ValueError(
                f"MAPPOConfig.bc_coef = {self.bc_coef!r} needs a teacher, one of "
                f"{', '.join(heuristics.POLICIES)} (teacher = '')"
            )
        check_choice(self, "constraints", lagrangian.MODES)
        for name in ("latency_limit", "radar_limit"):  # fractions of tasks, of UAV-slots
            check_real(self, name, 0.0, 1.0)
        for name in ("lambda_lr", "lambda_kp", "lambda_kd", "lambda_latency_init",
                     "lambda_radar_init"):  # fmt: skip
            check_real(self, name, 0.0)
        lagrangian.check(self)

    @property
    def num_updates(self) -> int:
        return max(1, self.total_steps // (self.num_envs * self.rollout_steps))

    @property
    def dist(self) -> str:
        return "gaussian" if self.algo == "pure-mappo" else "beta"

    def hyper(self) -> dict[str, Array]:
        """The traced hyperparameters of a runner state (with "lagrangian", also
        `lagrangian.HYPER`)."""
        names = HYPER + (lagrangian.HYPER if lagrangian.enabled(self) else ())
        return {k: jnp.float32(getattr(self, k)) for k in names}

    def compile_key(self) -> MAPPOConfig:
        """This config with every traced or host-only field at its default: configs with the
        same key run the same compiled program."""
        traced = HYPER + lagrangian.HYPER
        d = {f.name: f.default for f in dataclasses.fields(self) if f.name in traced}
        # The anneal schedule is compiled in and depends on the number of updates.
        steps = self.total_steps if self.anneal_steps else MAPPOConfig.total_steps
        return dataclasses.replace(self, total_steps=steps, **d)


# What `anneal_steps` anneals.
ANNEALED = ("actor_lr", "critic_lr", "ent_coef")


def annealed(cfg: MAPPOConfig, hyper: dict, update: Array) -> dict:
    """The hyperparameters of update `update` (0-based): over the last A = anneal_steps /
    (num_envs * rollout_steps) updates of N, `ANNEALED` are scaled by
    min(1, (N - update) / A), so the last update runs at 1/A of the base values and every
    update before the last A runs at exactly the base (PureJaxRL's `anneal_lr`, applied
    to the tail of training only). A run shorter than anneal_steps anneals over all of its
    N updates from the base values. Off (the paper) when anneal_steps = 0. The kickstart
    weight bc_coef follows its own schedule first (`_kickstart_weight`)."""
    hyper = _kickstart_weight(cfg, hyper, update)
    if not cfg.anneal_steps:
        return hyper
    a = min(max(1, cfg.anneal_steps // (cfg.num_envs * cfg.rollout_steps)), cfg.num_updates)
    f = jnp.clip((cfg.num_updates - update).astype(jnp.float32) / a, 0.0, 1.0)
    return {k: v * f if k in ANNEALED else v for k, v in hyper.items()}


def _kickstart_weight(cfg: MAPPOConfig, hyper: dict, update: Array) -> dict:
    """bc_coef at update `update`: falling linearly from its base to 0 over the first
    B = bc_steps / (num_envs * rollout_steps) updates (update 0 at the full base, update
    B and later at 0); constant when bc_steps = 0."""
    if not cfg.bc_steps:
        return hyper
    b = max(1, cfg.bc_steps // (cfg.num_envs * cfg.rollout_steps))
    f = jnp.clip(1.0 - update.astype(jnp.float32) / b, 0.0, 1.0)
    return {**hyper, "bc_coef": hyper["bc_coef"] * f}


# ----------------------------------------------------------------------------- networks


def _gates(cfg: MAPPOConfig) -> int:
    """The MU actor's extra logits per choice for the eta head (`_mu_continuous`)."""
    return {"beta": 0, "gated": 1, "levels": ETA_LEVELS}[cfg.compress_head]


def make_nets(cfg: MAPPOConfig, params: EnvParams) -> Nets:
    """MU actor: association (M+1 choices) + (rho, eta); UAV actor: 2-D motion + K shares."""
    M, K = params.num_uavs, params.num_mus
    if cfg.arch == "structured":
        committed = env.COMMITTED_FEATURES if cfg.assoc == "sequential" else 0
        a_mu = PairwiseMUActor(
            cfg.hidden, cfg.embed, cfg.dist, cfg.gaussian_log_std, committed, _gates(cfg)
        )
        a_uav = SlotUAVActor(cfg.hidden, cfg.embed, cfg.dist, cfg.gaussian_log_std)
    else:
        a_mu = Actor(cfg.hidden, M + 1, 2, cfg.dist, cfg.gaussian_log_std, _gates(cfg))
        a_uav = Actor(cfg.hidden, 0, 2 + K, cfg.dist, cfg.gaussian_log_std)
    # One value per agent, or with constraints = "lagrangian" also one per cost.
    out_mu, out_uav = (lagrangian.value_outputs(cfg, t) for t in ("mu", "uav"))
    if cfg.algo == "atb-mappo":
        c_mu = AttentionCritic(cfg.hidden, cfg.features, cfg.heads, "mu", out_mu)
        c_uav = AttentionCritic(cfg.hidden, cfg.features, cfg.heads, "uav", out_uav)
    else:
        c_mu, c_uav = MLPCritic(cfg.hidden, out_mu), MLPCritic(cfg.hidden, out_uav)
    return Nets(a_mu, a_uav, c_mu, c_uav)


def mu_inputs(cfg: MAPPOConfig, obs: env.MUObservation) -> tuple[Array, ...]:
    """What the MU actor is applied to: the flat vector, or the (own, pair) parts."""
    return env.mu_parts(obs) if cfg.arch == "structured" else (env.flat(obs),)


def uav_inputs(cfg: MAPPOConfig, obs: env.UAVObservation) -> tuple[Array, ...]:
    """What the UAV actor is applied to: the flat vector, or the (own, slots, served) parts."""
    return env.uav_parts(obs) if cfg.arch == "structured" else (env.flat(obs),)


def actor_inputs(cfg: MAPPOConfig, obs: env.Observations) -> tuple[tuple, tuple]:
    """(MU actor's inputs, UAV actor's inputs) at observations obs."""
    return mu_inputs(cfg, obs.mu), uav_inputs(cfg, obs.uav)


def critic_values(
    nets: Nets,
    cfg: MAPPOConfig,
    w: dict,
    mu_obs: env.MUObservation,
    uav_lag: env.UAVObservation,
    uav_obs: env.UAVObservation,
) -> tuple[Array, Array]:
    """Normalised values of every MU [.., K] and UAV [.., M] ([.., K, 1 + C] and
    [.., M, 1 + C], the reward's then the costs', with constraints = "lagrangian").

    The MU critic sees the slot's state before the MUs act (UAV observations with the
    previous MU actions); the UAV critic sees it after (with this slot's rho, eta).
    """
    mu, lag, uav = env.flat(mu_obs), env.flat(uav_lag), env.flat(uav_obs)
    if cfg.algo == "atb-mappo":
        return (
            nets.critic_mu.apply(w["critic_mu"], mu, lag),
            nets.critic_uav.apply(w["critic_uav"], mu, uav),
        )
    return (
        nets.critic_mu.apply(w["critic_mu"], joint_state(mu, lag), mu),
        nets.critic_uav.apply(w["critic_uav"], joint_state(mu, uav), uav),
    )


def _continuous(out: dict, cfg: MAPPOConfig) -> Beta | Gaussian:
    if cfg.dist == "beta":
        if cfg.beta_param == "mean":
            return Beta.from_mean(out["raw_alpha"], out["raw_beta"], cfg.beta_min_conc)
        return Beta.from_raw(out["raw_alpha"], out["raw_beta"])
    return Gaussian(0.5 + out["mean"], out["log_std"])


def _mu_continuous(out: dict, cfg: MAPPOConfig) -> Beta | Gaussian | Pair:
    """The MU's (rho, eta) distribution: `_continuous`; with `compress_head = "gated"` rho's
    component beside a `ZeroInflated` eta on eta's component and the gate logit; with
    "levels" rho's component beside `Levels` on the ETA_LEVELS logits."""
    cont = _continuous(out, cfg)
    if cfg.compress_head == "beta":
        return cont
    part = lambda i: jax.tree_util.tree_map(lambda p: p[..., i], cont)  # noqa: E731
    if cfg.compress_head == "levels":
        return Pair(part(0), Levels(out["gate"]))
    return Pair(part(0), ZeroInflated(out["gate"][..., 0], part(1)))


def _point(dist: Beta | Gaussian | Pair, cfg: MAPPOConfig) -> Array:
    """The deterministic policy's continuous action: `cfg.deterministic` of `dist` (one of
    `POINTS`; a Gaussian's three are its mean)."""
    return getattr(dist, cfg.deterministic)()


class Sampled(NamedTuple):
    raw: Any  # what the log-prob is evaluated on
    logp: Array
    entropy: Array


def _per_choice(out: dict) -> bool:
    """Whether the continuous head has one distribution per association choice."""
    cont = out["raw_alpha"] if "raw_alpha" in out else out["mean"]
    return cont.ndim > out["logits"].ndim


def _at_choice(out: dict, assoc: Array) -> dict:
    """A per-choice continuous head ([.., K, M+1, 2]) at the chosen association."""
    pick = lambda x: jnp.take_along_axis(x, assoc[..., None, None], axis=-2)[..., 0, :]  # noqa: E731
    return {k: (v if k == "logits" else pick(v)) for k, v in out.items()}


def mu_policy(cfg: MAPPOConfig, out: dict, key: Array | None, raw: Any = None) -> Sampled:
    """Joint log-prob of (association, rho, eta) per MU; samples when key is given,
    evaluates `raw` = (assoc, x) otherwise.

    A local MU's (rho, eta) have no effect (item 13), so they enter neither its log-prob
    nor its entropy: logp = log pi(c) + [c > 0] log pi(x | c), entropy
    = H(c) + sum_{c > 0} pi(c) H(x | c), the entropy of that joint distribution. With a
    per-choice head (`PairwiseMUActor`) x's distribution is the chosen UAV's.
    """
    cat = Categorical(out["logits"])
    per_choice = _per_choice(out)
    if raw is None:
        k1, k2 = jax.random.split(key)
        assoc = cat.sample(k1)
        chosen = _at_choice(out, assoc) if per_choice else out
        raw = (assoc, _mu_continuous(chosen, cfg).sample(k2))
    assoc, x = raw
    chosen = _at_choice(out, assoc) if per_choice else out
    offl = (assoc > 0).astype(jnp.float32)
    used = jnp.asarray([1.0, 1.0 if cfg.compress else 0.0])  # (rho, eta) that act
    logp = cat.log_prob(assoc) + offl * jnp.sum(used * _mu_continuous(chosen, cfg).log_prob(x), -1)
    probs = jax.nn.softmax(out["logits"])
    if per_choice:  # H(x | c) for every choice c
        h_cont = jnp.sum(used * _mu_continuous(out, cfg).entropy(), axis=-1)  # [.., K, M+1]
        ent_cont = jnp.sum(probs[..., 1:] * h_cont[..., 1:], axis=-1)
    else:
        ent_cont = (1.0 - probs[..., 0]) * jnp.sum(used * _mu_continuous(out, cfg).entropy(), -1)
    return Sampled(raw, logp, cat.entropy() + ent_cont)


def mu_outputs(
    cfg: MAPPOConfig, nets: Nets, w_mu: dict, obs: env.MUObservation, params: EnvParams,
    raw: Any = None,
) -> dict:  # fmt: skip
    """The MU actor's outputs on a batch of observations. With `assoc = "sequential"`
    every MU's are conditioned on what the MUs before it committed in `raw` = (assoc, x)
    (`env.committed_load`): the log-prob of a sequential sample, all MUs at once."""
    if cfg.assoc == "parallel":
        return nets.actor_mu.apply(w_mu, *mu_inputs(cfg, obs))
    assoc, x = raw
    work = env.edge_work(obs.task, params)
    load = env.committed_load(assoc, unit(x, cfg)[..., 0], work, params)
    return nets.actor_mu.apply(w_mu, *env.mu_parts(obs), load)


def sequential_choice(
    cfg: MAPPOConfig, nets: Nets, w_mu: dict, obs: env.MUObservation, params: EnvParams,
    key: Array | None,
) -> tuple[Array, Array]:  # fmt: skip
    """The association round: MUs choose (assoc, x) one after another in index order, MU k
    seeing `env.load_features` of the choices of MUs 0..k-1 (a `lax.scan` over k, running
    only the actor's `head` per MU). Samples with key; the mode and mean without."""
    own, pair = env.mu_parts(obs)
    h, g, e = nets.actor_mu.apply(w_mu, own, pair, method="embed")
    work = env.edge_work(obs.task, params)
    M, K = params.num_uavs, params.num_mus
    keys = jax.random.split(jax.random.PRNGKey(0) if key is None else key, K)

    def choose(carry: tuple[Array, Array], xs: tuple) -> tuple[tuple[Array, Array], tuple]:
        count, committed = carry
        h_k, g_k, e_k, work_k, key_k = xs
        load = env.load_features(count, committed, params)
        out = nets.actor_mu.apply(w_mu, h_k, g_k, e_k, load, method="head")
        if key is None:
            assoc = Categorical(out["logits"]).mode()
            x = _point(_mu_continuous(_at_choice(out, assoc), cfg), cfg)
        else:
            k1, k2 = jax.random.split(key_k)
            assoc = Categorical(out["logits"]).sample(k1)
            x = _mu_continuous(_at_choice(out, assoc), cfg).sample(k2)
        one, work_m = env.commitment(assoc, unit(x, cfg)[..., 0], work_k, params)
        return (count + one, committed + work_m), (assoc, x)

    zeros = jnp.zeros((*work.shape[:-1], M))
    by_mu = lambda a, axis: jnp.moveaxis(a, axis, 0)  # noqa: E731
    xs = (by_mu(h, -2), by_mu(g, -2), by_mu(e, -3), by_mu(work, -1), keys)
    _, (assoc, x) = jax.lax.scan(choose, (zeros, zeros), xs)
    return jnp.moveaxis(assoc, 0, -1), jnp.moveaxis(x, 0, -2)


def mu_sample(
    cfg: MAPPOConfig, nets: Nets, w_mu: dict, obs: env.MUObservation, params: EnvParams,
    key: Array,
) -> Sampled:  # fmt: skip
    """A sample of the MU policy with its log-prob and entropy, in either association mode."""
    if cfg.assoc == "parallel":
        return mu_policy(cfg, mu_outputs(cfg, nets, w_mu, obs, params), key)
    raw = sequential_choice(cfg, nets, w_mu, obs, params, key)
    return mu_policy(cfg, mu_outputs(cfg, nets, w_mu, obs, params, raw), None, raw)


def uav_policy(
    cfg: MAPPOConfig, out: dict, served: Array, key: Array | None, raw: Any = None
) -> Sampled:
    """Log-prob of (motion, CPU shares) per UAV. Shares of MUs the UAV does not serve
    have no effect, so they are masked out of the log-prob and entropy (served: [.., M, K])."""
    cont = _continuous(out, cfg)
    if raw is None:
        raw = cont.sample(key)
    motion = jnp.ones((*served.shape[:-1], 2), served.dtype)  # served[..., :2] is 1 wide if K = 1
    mask = jnp.concatenate([motion, served], axis=-1)
    return Sampled(
        raw, jnp.sum(mask * cont.log_prob(raw), axis=-1), jnp.sum(mask * cont.entropy(), axis=-1)
    )


def motion_log_prob(cfg: MAPPOConfig, out: dict, motion: Array) -> Array:
    """log pi of the motion part [.., M, 2] of the UAV actor's outputs alone (per UAV)."""
    cont = _continuous(out, cfg)
    cont = jax.tree_util.tree_map(lambda p: p[..., :2], cont)
    return jnp.sum(cont.log_prob(motion), axis=-1)


def teacher_x(cfg: MAPPOConfig, rho: Array, eta: Array) -> Array:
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


def _teacher(cfg: MAPPOConfig, params: EnvParams) -> Any:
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
    mu_obs: env.MUObservation
    uav_lag: env.UAVObservation
    uav_obs: env.UAVObservation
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


def labelled_slots(cfg: MAPPOConfig) -> tuple[int, ...]:
    """The rollout slots the teacher labels: 0, k, 2k, .. < rollout_steps (k =
    `teacher_every`)."""
    return tuple(range(0, cfg.rollout_steps, cfg.teacher_every))


def _stratified(cfg: MAPPOConfig) -> bool:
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
    if not _stratified(cfg):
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
    if not _stratified(cfg):
        return jax.random.permutation(key, T * N).reshape(n_mb, -1)
    slots = jnp.asarray(labelled_slots(cfg))
    lab = (slots[:, None] * N + jnp.arange(N)[None, :]).reshape(-1)
    unl = jnp.setdiff1d(jnp.arange(T * N), lab, size=T * N - lab.size)
    k1, k2 = jax.random.split(key)
    pool = jnp.concatenate([jax.random.permutation(k1, lab), jax.random.permutation(k2, unl)])
    head = label_layout(cfg)[0] * n_mb
    return jnp.concatenate([pool[:head].reshape(n_mb, -1), pool[head:].reshape(n_mb, -1)], axis=1)


def make_trainer(cfg: MAPPOConfig, params: EnvParams) -> Trainer:
    """The pieces of `algos.make_train`: `init(key, hyper)` and one `update(runner)`. The
    env plays under `lagrangian.training_params` (with "lagrangian", no c_T, c_R)."""
    params = lagrangian.training_params(cfg, params)
    nets = make_nets(cfg, params)
    N, T = cfg.num_envs, cfg.rollout_steps
    v_mu_obs = jax.vmap(env.mu_observation, in_axes=(0, None))
    v_uav_obs = jax.vmap(env.uav_observation, in_axes=(0, 0, None))
    teach = _teacher(cfg, params)
    # Labelled samples per minibatch (all of it with teacher_every = 1).
    n_lab, bc_weights = label_layout(cfg)

    def init(key: Array, hyper: dict | None = None) -> RunnerState:
        hyper = cfg.hyper() if hyper is None else hyper
        (k_a1, k_a2, k_c1, k_c2, key), env_state, obs0 = init_envs(key, params, N)
        mu0, uav0 = env.flat(obs0.mu), env.flat(obs0.uav)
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

    def act(w: dict, state: env.EnvState, key: Array) -> tuple:
        """Both phases of a slot for a batch of states: (MU obs, lagged UAV obs, MU sample,
        UAV obs, UAV sample, env actions)."""
        k_mu, k_uav = jax.random.split(key)
        mu_obs = v_mu_obs(state, params)
        uav_lag = v_uav_obs(state, state.last_mu_action, params)
        mu = mu_sample(cfg, nets, w["actor_mu"], mu_obs, params, k_mu)
        mu_act = mu_action(cfg, mu.raw)
        uav_obs = v_uav_obs(state, mu_act, params)
        out = nets.actor_uav.apply(w["actor_uav"], *uav_inputs(cfg, uav_obs))
        uav = uav_policy(cfg, out, uav_obs.mus.served, k_uav)
        actions = env.Actions(mu_act, uav_action(cfg, uav.raw, uav_obs, params))
        return mu_obs, uav_lag, mu, uav_obs, uav, actions

    def values_at(w: dict, state: env.EnvState, key: Array) -> tuple[Array, Array]:
        """V of a batch of states: the MU critic before phase 1, the UAV critic on the
        phase-2 observation under MU actions sampled from the current policy."""
        mu_obs, uav_lag, _, uav_obs, _, _ = act(w, state, key)
        return critic_values(nets, cfg, w, mu_obs, uav_lag, uav_obs)

    def rollout_step(carry: tuple, xs: tuple[Array, Array]) -> tuple[tuple, Transition]:
        w, env_state, stats, bc_on = carry
        key, t = xs
        k_act, k_env, k_boot = jax.random.split(key, 3)
        mu_obs, uav_lag, mu, uav_obs, uav, actions = act(w, env_state, k_act)
        every = cfg.teacher_every
        on = bc_on if every == 1 else bc_on & (t % every == 0)
        labels = teach(env_state, actions.mu, jax.random.fold_in(k_act, 1), on)
        v_mu, v_uav = critic_values(nets, cfg, w, mu_obs, uav_lag, uav_obs)
        final, env_state, rew, done, info = env.batch_step_states(k_env, env_state, actions, params)
        # A time limit: bootstrap from the state the episode ended in (computed only in
        # slots where some episode ends; all envs end together when started together).
        boot_mu, boot_uav = jax.lax.cond(
            jnp.any(done),
            lambda: values_at(w, final, k_boot),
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

    def losses(
        w: dict, hyper: dict, batch: Transition, adv_mu, adv_uav, tgt_mu, tgt_uav, bc_w=1.0
    ) -> tuple[Array, dict]:
        out_mu = mu_outputs(cfg, nets, w["actor_mu"], batch.mu_obs, params, batch.mu_raw)
        mu = mu_policy(cfg, out_mu, None, batch.mu_raw)
        out_uav = nets.actor_uav.apply(w["actor_uav"], *uav_inputs(cfg, batch.uav_obs))
        uav = uav_policy(cfg, out_uav, batch.uav_obs.mus.served, None, batch.uav_raw)
        v_mu, v_uav = critic_values(nets, cfg, w, batch.mu_obs, batch.uav_lag, batch.uav_obs)
        clip = hyper["clip"]

        def ppo(logp: Array, old: Array, adv: Array) -> tuple[Array, dict]:
            log_ratio = logp - old
            ratio = jnp.exp(log_ratio)
            clipped = jnp.clip(ratio, 1 - clip, 1 + clip)
            loss = -jnp.mean(jnp.minimum(ratio * adv, clipped * adv))
            return loss, {
                "approx_kl": jnp.mean((ratio - 1.0) - log_ratio),
                "clip_frac": jnp.mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32)),
            }

        def value_loss(v: Array, old: Array, tgt: Array) -> Array:
            l1 = optax.huber_loss(v, tgt, delta=hyper["huber_delta"])
            vc = hyper["value_clip"]
            v_clip = old + jnp.clip(v - old, -vc, vc)
            l2 = optax.huber_loss(v_clip, tgt, delta=hyper["huber_delta"])
            return lagrangian.per_head(cfg, jnp.mean, jnp.where(vc > 0, jnp.maximum(l1, l2), l1))

        pi_mu, d_mu = ppo(mu.logp, batch.logp_mu, adv_mu)
        pi_uav, d_uav = ppo(uav.logp, batch.logp_uav, adv_uav)
        ent_mu, ent_uav = jnp.mean(mu.entropy), jnp.mean(uav.entropy)
        vl_mu = value_loss(v_mu, batch.value_mu, tgt_mu)
        vl_uav = value_loss(v_uav, batch.value_uav, tgt_uav)
        total = pi_mu + pi_uav - hyper["ent_coef"] * (ent_mu + ent_uav)
        total = total + jnp.sum(vl_mu) + jnp.sum(vl_uav)  # each value head's own term
        aux = {}
        if cfg.teacher:  # kickstarting: -log pi of the teacher's actions at these states
            # The parallel head does not depend on the choices, and reactive labels answer
            # the actual ones: the outputs above serve. Joint labels are teacher-forced.
            # With teacher_every > 1 the labelled samples are the minibatch's first n_lab.
            lab = lambda x: jax.tree_util.tree_map(lambda a: a[:n_lab], x)  # noqa: E731
            teach_mu, teach_uav = lab(batch.teach_mu), lab(batch.teach_uav)
            out_t = (
                lab(out_mu)
                if cfg.assoc == "parallel" or cfg.teacher_labels == "reactive"
                else mu_outputs(cfg, nets, w["actor_mu"], lab(batch.mu_obs), params, teach_mu)
            )
            bc_mu = -jnp.mean(mu_policy(cfg, out_t, None, teach_mu).logp)
            bc_uav = -jnp.mean(motion_log_prob(cfg, lab(out_uav), teach_uav))
            total = total + hyper["bc_coef"] * bc_w * (bc_mu + bc_uav)
            on = (hyper["bc_coef"] > 0) & (bc_w > 0)  # after the kickstart the labels are 0
            aux = {"losses/bc_mu": jnp.where(on, bc_mu, jnp.nan)}
            aux["losses/bc_uav"] = jnp.where(on, bc_uav, jnp.nan)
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
        runner: RunnerState, traj: Transition, last: tuple[Array, Array], typ: str, lag: Any
    ):
        """(normalised advantages, value targets, log) of one agent type; with
        "lagrangian" a GAE per value head, combined by the multipliers `lag`."""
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

    def rollout(runner: RunnerState) -> tuple[Transition, env.EnvState, EpisodeStats, tuple]:
        """The update's T slots of the N envs: (trajectory [T, N, ...], env states and
        episode stats after them, the update's remaining keys (runner, PPO, last value))."""
        key, k_roll, k_perm, k_last = jax.random.split(runner.key, 4)
        bc_on = annealed(cfg, runner.hyper, runner.update)["bc_coef"] > 0
        (_, env_state, stats, _), traj = jax.lax.scan(
            rollout_step,
            (runner.weights, runner.env_state, runner.stats, bc_on),
            (jax.random.split(k_roll, T), jnp.arange(T)),
        )
        return traj, env_state, stats, (key, k_perm, k_last)

    def update(runner: RunnerState) -> tuple[RunnerState, dict]:
        w, h = runner.weights, annealed(cfg, runner.hyper, runner.update)
        traj, env_state, stats, (key, k_perm, k_last) = rollout(runner)
        last_mu, last_uav = values_at(w, env_state, k_last)  # after the rollout's last slot
        lag, lag_log = lagrangian.step(runner.lagrange, traj.metrics, h)  # PID on this rollout
        adv_mu, tgt_mu, vn_mu, log_mu = advantages(runner, traj, last_mu, "mu", lag)
        adv_uav, tgt_uav, vn_uav, log_uav = advantages(runner, traj, last_uav, "uav", lag)

        done_with = dict(metrics={}, cost_mu=None, cost_uav=None)  # the minibatches need none
        data = (traj._replace(**done_with), adv_mu, adv_uav, tgt_mu, tgt_uav)
        flat = jax.tree_util.tree_map(lambda x: x.reshape(T * N, *x.shape[2:]), data)
        tx = optimizer(h, eps=ADAM_EPS)

        def epoch(carry: tuple, k: Array) -> tuple[tuple, dict]:
            order = minibatch_order(cfg, k)
            mbs = jax.tree_util.tree_map(lambda x: x[order], flat)
            if bc_weights is not None:  # fewer labelled samples than minibatches
                mbs = (*mbs, bc_weights)

            def minibatch(carry: tuple, mb: tuple) -> tuple[tuple, dict]:
                w, opt = carry
                (_, aux), grads = jax.value_and_grad(losses, has_aux=True)(w, h, *mb)
                for name, g in grads.items():
                    aux[f"diagnostics/grad_norm_{name}"] = _norm(g)
                upd, opt = tx.update(grads, opt, w)
                return (optax.apply_updates(w, upd), opt), aux

            return jax.lax.scan(minibatch, carry, mbs)

        (w, opt), aux = jax.lax.scan(
            epoch, (w, runner.opt_state), jax.random.split(k_perm, cfg.epochs)
        )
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

    return Trainer(cfg, params, nets, init, update, rollout)


def _policy(cfg: MAPPOConfig, params: EnvParams, weights: dict, stochastic: bool) -> Policy:
    nets = make_nets(cfg, params)

    def mu(key: Array, state: env.EnvState, params: EnvParams) -> env.MUAction:
        obs = env.mu_observation(state, params)
        if stochastic:
            return mu_action(cfg, mu_sample(cfg, nets, weights["actor_mu"], obs, params, key).raw)
        if cfg.assoc == "sequential":
            raw = sequential_choice(cfg, nets, weights["actor_mu"], obs, params, None)
            return mu_action(cfg, raw)
        out = nets.actor_mu.apply(weights["actor_mu"], *mu_inputs(cfg, obs))
        assoc = Categorical(out["logits"]).mode()
        chosen = _at_choice(out, assoc) if _per_choice(out) else out
        return mu_action(cfg, (assoc, _point(_mu_continuous(chosen, cfg), cfg)))

    def uav(key: Array, state: env.EnvState, m: env.MUAction, params: EnvParams) -> env.UAVAction:
        obs = env.uav_observation(state, m, params)
        out = nets.actor_uav.apply(weights["actor_uav"], *uav_inputs(cfg, obs))
        if stochastic:
            raw = uav_policy(cfg, out, obs.mus.served, key).raw
        else:
            raw = _point(_continuous(out, cfg), cfg)
        return uav_action(cfg, raw, obs, params)

    return Policy(mu, uav)


def deterministic_policy(cfg: MAPPOConfig, params: EnvParams, weights: dict) -> Policy:
    """The checkpoint's deterministic policy: the Beta/Gaussian mean (or mode or median,
    `cfg.deterministic`), the most likely association (with a per-choice head, that
    choice's point)."""
    return _policy(cfg, params, weights, stochastic=False)


def sampling_policy(cfg: MAPPOConfig, params: EnvParams, weights: dict) -> Policy:
    """The trained stochastic policy (the distributions the rollouts sample) as a Policy."""
    return _policy(cfg, params, weights, stochastic=True)
