"""Constraints by Lagrange multipliers: MAPPO's `constraints = "lagrangian"`
(MAPPO-Lagrangian, Gu et al.; PID Lagrangian, Stooke, Achiam and Abbeel 2020;
docs/learning.md).

The paper states two constraints, which the `tuned` reward prices with hand-set penalties
(`rewards.tuned_rewards`: c_T = `penalty_latency_j` per late task, c_R = `penalty_radar_j` per
unit of radar shortfall). Here each gets a multiplier lambda_c that is learned instead:

    latency   every task meets its deadline: J = the late fraction of the rollout's tasks
    radar     R_rad >= R_min for every UAV:  J = the miss fraction of its UAV-slots

with the limit d_c the run allows (`latency_limit`, `radar_limit`). Each agent's critic
values its reward and its per-slot costs (`COSTS`, `slot_costs`); each cost has its own
GAE, value normalisation and value loss. After the update's rollout the multipliers take
a PID step on J - d (`pid_update`), and PPO runs on the combined advantage
A = (A_r - sum_c lambda_c A_c) / (1 + sum_c lambda_c) (`combine`).

The multipliers are in the reward's units per unit of cost (J per late task, J per unit
of shortfall), as c_T and c_R are: the costs are the penalised terms of `tuned_rewards`
without their price, so with lambda = (c_T, c_R) held fixed the combined advantage is the
penalised reward's, divided by 1 + c_T + c_R (which the advantage normalisation undoes).
The training env therefore plays with c_T = c_R = 0 (`training_params`), so that the
penalties are not counted twice.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc.design import EnvSpec
from uav_iscc.rewards import late_credit, radar_shortfall

MODES = ("penalty", "lagrangian")
CONSTRAINTS = ("latency", "radar")
# The costs each agent type's critic values, in `CONSTRAINTS` order.
COSTS = {"mu": ("latency",), "uav": ("latency", "radar")}
# The config's numeric fields (traced, `MAPPOConfig.hyper` under "lagrangian").
HYPER = (
    "latency_limit",
    "radar_limit",
    "lambda_lr",
    "lambda_kp",
    "lambda_kd",
    "lambda_latency_init",
    "lambda_radar_init",
    "lambda_max",
)


def enabled(cfg: Any) -> bool:
    return cfg.constraints == "lagrangian"


def check(cfg: Any) -> None:
    """ValueError if a `HYPER` field is off its default under "penalty", where it would do
    nothing (`MAPPOConfig.__post_init__` checks the fields' ranges first)."""
    if enabled(cfg):
        return
    fields = type(cfg).__dataclass_fields__
    for name in HYPER:
        if getattr(cfg, name) != fields[name].default:
            raise ValueError(
                f"{type(cfg).__name__}.{name} = {getattr(cfg, name)!r} needs constraints = "
                f"'lagrangian', not {cfg.constraints!r}"
            )


def training_params(cfg: Any, params: EnvSpec) -> EnvSpec:
    """The params the trainer's env plays under: `params` under "penalty"; under
    "lagrangian" with `penalty_latency_j` = `penalty_radar_j` = 0, so that the reward
    holds the energies and the boundary and collision penalties and the multipliers price
    the two constraints instead. Needs `reward = "tuned"` (the paper's rewards multiply
    their penalties in, and those cannot be taken out)."""
    if not enabled(cfg):
        return params
    if params.design.reward != "tuned":
        raise ValueError(
            f"{type(cfg).__name__}.constraints = 'lagrangian' needs Design.reward = 'tuned' "
            f"(additive penalties, which the multipliers replace), not {params.design.reward!r}"
        )
    return params.replace(penalty_latency_j=0.0, penalty_radar_j=0.0)


def value_outputs(cfg: Any, typ: str) -> int:
    """The values the critic of agent type `typ` ("mu" or "uav") gives per agent: the
    reward's, and under "lagrangian" one per cost of `COSTS[typ]`."""
    return 1 + len(COSTS[typ]) if enabled(cfg) else 1


def value_shape(cfg: Any, typ: str) -> tuple[int, ...]:
    """The `ValueNorm` shape of type `typ`: () (one), or (1 + C,) (one per value head)."""
    return (value_outputs(cfg, typ),) if enabled(cfg) else ()


# ----------------------------------------------------------------------------- costs


def slot_costs(info: dict[str, Array], params: EnvSpec) -> tuple[Array, Array]:
    """The per-agent costs of one slot from its info (one env): (MU [K, 1], UAV [M, 2]),
    in `COSTS` order. These are the terms `tuned_rewards` prices, without the price:

    MU k, latency: its own lateness plus `late_peer_weight` x the late other MUs of its
    UAV (`rewards.late_credit`), the MU's late term of the tuned reward.
    UAV m, latency: (1/M) sum_k late_k, its equal share of every MU's lateness (the tuned
    UAV reward shares every MU's energy and lateness: its position sets rates, its CPU
    shares deadlines); K/M x the mean MU lateness.
    UAV m, radar: the shortfall (R_min - R_rad)^+ / R_min (`rewards.radar_shortfall`), 0
    exactly when the sensing constraint holds and graded below it, rather than the 0/1
    miss `info["radar_violation"]` that the constraint's J counts: a UAV short of R_min
    learns how far it is short."""
    late = info["latency_violation"].astype(jnp.float32)
    M = params.num_uavs
    mu = late_credit(late, info, params)[:, None]
    share = jnp.broadcast_to(jnp.mean(late) * (params.num_mus / M), (M,))
    uav = jnp.stack([share, radar_shortfall(info["r_rad"], params)], axis=-1)
    return mu, uav


def transition_costs(cfg: Any, info: dict[str, Array], params: EnvSpec) -> dict[str, Array]:
    """A vectorised slot's costs as `Transition` fields (cost_mu [N, K, 1], cost_uav
    [N, M, 2]); none under "penalty"."""
    if not enabled(cfg):
        return {}
    mu, uav = jax.vmap(slot_costs, in_axes=(0, None))(info, params)
    return {"cost_mu": mu, "cost_uav": uav}


def rewards(cfg: Any, traj: Any, typ: str) -> Array:
    """What the GAE of type `typ` runs on: its rewards [T, N, n], or under "lagrangian"
    the rewards and the costs stacked [T, N, n, 1 + C], as the critic's values are."""
    r = getattr(traj, f"reward_{typ}")
    return jnp.concatenate([r[..., None], getattr(traj, f"cost_{typ}")], -1) if enabled(cfg) else r


def measured(metrics: dict[str, Array]) -> Array:
    """J of every constraint [2] over a rollout, from its slot metrics [T]
    (`common.slot_log`): the late fraction of tasks, the radar-miss fraction of UAV-slots."""
    return jnp.stack([jnp.mean(metrics["latency_violation"]), jnp.mean(metrics["radar_violation"])])


# ----------------------------------------------------------------------------- multipliers


class Multipliers(NamedTuple):
    """The PID multiplier state of the constraints (`CONSTRAINTS` order, [2] each)."""

    lam: Array  # lambda of the latest update (the one its advantages were combined with)
    integral: Array  # the I term, in lambda's units (Ki times the summed error), >= 0
    prev: Array  # the J the last update measured (0 before the first)


def init(cfg: Any, hyper: dict[str, Array]) -> Multipliers | None:
    """The runner's multiplier state at the start: lambda = I = the initial multipliers
    (`lambda_latency_init`, `lambda_radar_init`); None under "penalty"."""
    if not enabled(cfg):
        return None
    lam = jnp.stack([hyper["lambda_latency_init"], hyper["lambda_radar_init"]])
    return Multipliers(lam, lam, jnp.zeros_like(lam))


def pid_update(state: Multipliers, cost: Array, hyper: dict[str, Array]) -> Multipliers:
    """One PID step on the violation e = J - d (J = `cost`, d the limits; Stooke et al.'s
    Algorithm 2 without its smoothing):

        I      <- clip(I + Ki e, 0, lambda_max)                (anti-windup)
        lambda <- clip(Kp e + I + Kd max(0, J - J_prev), 0, lambda_max)

    Ki = `lambda_lr`, Kp = `lambda_kp`, Kd = `lambda_kd`; `lambda_max` = 0 is no upper
    bound. The derivative term only acts on a rising cost; J_prev starts at 0, so the first
    update's derivative is J itself (as in Stooke et al.'s code). With Kp = Kd = 0 this is
    projected dual ascent, lambda <- clip(lambda + lr (J - d), 0, lambda_max).

    The upper clamp is integrator clamping, the usual anti-windup of a PID loop (and the
    `lagrangian_upper_bound` of OmniSafe's Lagrange multipliers): where the policy cannot
    meet a limit (a congested scenario in which no scheme does, docs/learning.md) the
    integral would otherwise grow every update, and the trainer becomes the penalty method
    at the price lambda_max instead of one that ever rises. Clamping the integral as well
    lets lambda fall as soon as the cost does."""
    e = cost - jnp.stack([hyper["latency_limit"], hyper["radar_limit"]])
    top = jnp.where(hyper["lambda_max"] > 0, hyper["lambda_max"], jnp.inf)
    integral = jnp.clip(state.integral + hyper["lambda_lr"] * e, 0.0, top)
    deriv = jnp.maximum(cost - state.prev, 0.0)
    lam = jnp.clip(hyper["lambda_kp"] * e + integral + hyper["lambda_kd"] * deriv, 0.0, top)
    return Multipliers(lam, integral, cost)


def step(
    state: Multipliers | None, metrics: dict[str, Array], hyper: dict[str, Array]
) -> tuple[Multipliers | None, dict[str, Array]]:
    """The update's multipliers, from its rollout's slot metrics, and their log
    (charts/lambda_c, the lambda this update uses, and charts/cost_c, the J it measured);
    (None, {}) under "penalty". The new lambda already weighs this update's advantages."""
    if state is None:
        return None, {}
    cost = measured(metrics)
    state = pid_update(state, cost, hyper)
    log = {f"charts/lambda_{c}": state.lam[i] for i, c in enumerate(CONSTRAINTS)}
    return state, log | {f"charts/cost_{c}": cost[i] for i, c in enumerate(CONSTRAINTS)}


# ----------------------------------------------------------------------------- advantages


def combine(adv: Array, lam: Array) -> Array:
    """A = (A_r - sum_c lambda_c A_c) / (1 + sum_c lambda_c) (Stooke et al.'s
    normalisation: the step size does not grow with the multipliers); adv [.., 1 + C]
    holds A_r then the costs' A_c, lam [C]."""
    return (adv[..., 0] - jnp.sum(lam * adv[..., 1:], axis=-1)) / (1.0 + jnp.sum(lam))


def advantage(state: Multipliers | None, adv: Array, typ: str) -> Array:
    """The advantage PPO runs on for type `typ`: `adv` as it is under "penalty" (no
    state), else `combine` with the multipliers of `COSTS[typ]`."""
    if state is None:
        return adv
    lam = state.lam[jnp.asarray([CONSTRAINTS.index(c) for c in COSTS[typ]])]
    return combine(adv, lam)


def per_head(cfg: Any, f: Any, *xs: Array) -> Array:
    """f of the arrays xs (a scalar), under "lagrangian" once per value head, their last
    axis ([1 + C]: the reward's, then each cost's; its own value loss, say)."""
    return jax.vmap(f, in_axes=-1)(*xs) if enabled(cfg) else f(*xs)


def head_log(cfg: Any, typ: str, prefix: str, x: Array) -> dict[str, Array]:
    """`prefix`_typ of the reward's head, `prefix`_c_typ of each cost c's, from x [1 + C]
    (x itself, a scalar, under "penalty")."""
    if not enabled(cfg):
        return {f"{prefix}_{typ}": x}
    names = ("", *(f"_{c}" for c in COSTS[typ]))
    return {f"{prefix}{n}_{typ}": x[i] for i, n in enumerate(names)}
