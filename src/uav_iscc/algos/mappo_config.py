"""The configuration of MAPPO's trainers (ATB-, Beta- and Pure-MAPPO; `algos.mappo`): every
field with its allowed values, checked on construction, and the split into the fields a
program is compiled for and the numbers it takes as traced inputs (`hyper`,
`compile_key`).
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
from jax import Array

from uav_iscc.algos import lagrangian
from uav_iscc.algos.common import (
    check_bool,
    check_choice,
    check_hidden,
    check_int,
    check_kickstart,
    check_real,
)

ALGOS = ("atb-mappo", "beta-mappo", "pure-mappo")
ARCHS = ("paper", "structured")
MOTIONS = ("acceleration", "velocity")
ASSOCS = ("parallel", "sequential")
COMPRESS_HEADS = ("beta", "gated", "levels")
# The levels of compress_head = "levels": eta in {0, 1/4, 1/2, 3/4, 1}, energy-min's grid.
ETA_LEVELS = 5
POINTS = ("mean", "mode", "median")  # the deterministic policy's summary of a continuous head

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
    # (`association.committed_load`, `sequential_choice`; needs arch = "structured").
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
    # (the paper's); "lagrangian" (`tuned`), a multiplier per constraint that a PID step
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
    lambda_max: float = 0.0  # the multipliers' upper bound (anti-windup); 0: none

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
        check_kickstart(self)
        check_choice(self, "constraints", lagrangian.MODES)
        for name in ("latency_limit", "radar_limit"):  # fractions of tasks, of UAV-slots
            check_real(self, name, 0.0, 1.0)
        for name in ("lambda_lr", "lambda_kp", "lambda_kd", "lambda_latency_init",
                     "lambda_radar_init", "lambda_max"):  # fmt: skip
            check_real(self, name, 0.0)
        if self.lambda_max and max(self.lambda_latency_init, self.lambda_radar_init) > (
            self.lambda_max
        ):
            raise ValueError(
                f"MAPPOConfig.lambda_max = {self.lambda_max!r} is below an initial multiplier "
                f"(lambda_latency_init = {self.lambda_latency_init!r}, lambda_radar_init = "
                f"{self.lambda_radar_init!r}); allowed: 0 (no bound) or >= both"
            )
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
