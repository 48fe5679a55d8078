"""The actors' interface: what MAPPO's actors are applied to, and the distributions their
outputs define (Sec. III-B: Beta or Gaussian continuous heads, a categorical association).

The MU actor's outputs give the association (M + 1 choices: local or a UAV) and (rho, eta),
with one (rho, eta) distribution per choice for the per-choice head (`PairwiseMUActor`); the
eta head is a Beta like rho's, a `ZeroInflated` gate and level, or `Levels` on energy-min's
grid (`MAPPOConfig.compress_head`). The UAV actor's give its motion and the K CPU shares.
`mu_policy` and `uav_policy` are the joint log-probs and entropies PPO optimises, with the
actions that have no effect masked out.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc import observations
from uav_iscc.agents.distributions import Beta, Categorical, Gaussian, Levels, Pair, ZeroInflated
from uav_iscc.algos.mappo_config import ETA_LEVELS, MAPPOConfig


def gates(cfg: MAPPOConfig) -> int:
    """The MU actor's extra logits per choice for the eta head (`mu_continuous`)."""
    return {"beta": 0, "gated": 1, "levels": ETA_LEVELS}[cfg.compress_head]


def mu_inputs(cfg: MAPPOConfig, obs: observations.MUObservation) -> tuple[Array, ...]:
    """What the MU actor is applied to: the flat vector, or the (own, pair) parts."""
    return observations.mu_parts(obs) if cfg.arch == "structured" else (observations.flat(obs),)


def uav_inputs(cfg: MAPPOConfig, obs: observations.UAVObservation) -> tuple[Array, ...]:
    """What the UAV actor is applied to: the flat vector, or the (own, slots, served) parts."""
    return observations.uav_parts(obs) if cfg.arch == "structured" else (observations.flat(obs),)


def actor_inputs(cfg: MAPPOConfig, obs: observations.Observations) -> tuple[tuple, tuple]:
    """(MU actor's inputs, UAV actor's inputs) at observations obs."""
    return mu_inputs(cfg, obs.mu), uav_inputs(cfg, obs.uav)


def continuous(out: dict, cfg: MAPPOConfig) -> Beta | Gaussian:
    if cfg.dist == "beta":
        if cfg.beta_param == "mean":
            return Beta.from_mean(out["raw_alpha"], out["raw_beta"], cfg.beta_min_conc)
        return Beta.from_raw(out["raw_alpha"], out["raw_beta"])
    return Gaussian(0.5 + out["mean"], out["log_std"])


def mu_continuous(out: dict, cfg: MAPPOConfig) -> Beta | Gaussian | Pair:
    """The MU's (rho, eta) distribution: `continuous`; with `compress_head = "gated"` rho's
    component beside a `ZeroInflated` eta on eta's component and the gate logit; with
    "levels" rho's component beside `Levels` on the ETA_LEVELS logits."""
    cont = continuous(out, cfg)
    if cfg.compress_head == "beta":
        return cont
    part = lambda i: jax.tree_util.tree_map(lambda p: p[..., i], cont)  # noqa: E731
    if cfg.compress_head == "levels":
        return Pair(part(0), Levels(out["gate"]))
    return Pair(part(0), ZeroInflated(out["gate"][..., 0], part(1)))


def point(dist: Beta | Gaussian | Pair, cfg: MAPPOConfig) -> Array:
    """The deterministic policy's continuous action: `cfg.deterministic` of `dist` (one of
    `POINTS`; a Gaussian's three are its mean)."""
    return getattr(dist, cfg.deterministic)()


class Sampled(NamedTuple):
    raw: Any  # what the log-prob is evaluated on
    logp: Array
    entropy: Array


def per_choice(out: dict) -> bool:
    """Whether the continuous head has one distribution per association choice."""
    cont = out["raw_alpha"] if "raw_alpha" in out else out["mean"]
    return cont.ndim > out["logits"].ndim


def at_choice(out: dict, assoc: Array) -> dict:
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
    each = per_choice(out)
    if raw is None:
        k1, k2 = jax.random.split(key)
        assoc = cat.sample(k1)
        chosen = at_choice(out, assoc) if each else out
        raw = (assoc, mu_continuous(chosen, cfg).sample(k2))
    assoc, x = raw
    chosen = at_choice(out, assoc) if each else out
    offl = (assoc > 0).astype(jnp.float32)
    used = jnp.asarray([1.0, 1.0 if cfg.compress else 0.0])  # (rho, eta) that act
    logp = cat.log_prob(assoc) + offl * jnp.sum(used * mu_continuous(chosen, cfg).log_prob(x), -1)
    probs = jax.nn.softmax(out["logits"])
    if each:  # H(x | c) for every choice c
        h_cont = jnp.sum(used * mu_continuous(out, cfg).entropy(), axis=-1)  # [.., K, M+1]
        ent_cont = jnp.sum(probs[..., 1:] * h_cont[..., 1:], axis=-1)
    else:
        ent_cont = (1.0 - probs[..., 0]) * jnp.sum(used * mu_continuous(out, cfg).entropy(), -1)
    return Sampled(raw, logp, cat.entropy() + ent_cont)


def uav_policy(
    cfg: MAPPOConfig, out: dict, served: Array, key: Array | None, raw: Any = None
) -> Sampled:
    """Log-prob of (motion, CPU shares) per UAV. Shares of MUs the UAV does not serve
    have no effect, so they are masked out of the log-prob and entropy (served: [.., M, K])."""
    cont = continuous(out, cfg)
    if raw is None:
        raw = cont.sample(key)
    motion = jnp.ones((*served.shape[:-1], 2), served.dtype)  # served[..., :2] is 1 wide if K = 1
    mask = jnp.concatenate([motion, served], axis=-1)
    return Sampled(
        raw, jnp.sum(mask * cont.log_prob(raw), axis=-1), jnp.sum(mask * cont.entropy(), axis=-1)
    )


def motion_log_prob(cfg: MAPPOConfig, out: dict, motion: Array) -> Array:
    """log pi of the motion part [.., M, 2] of the UAV actor's outputs alone (per UAV)."""
    cont = continuous(out, cfg)
    cont = jax.tree_util.tree_map(lambda p: p[..., :2], cont)
    return jnp.sum(cont.log_prob(motion), axis=-1)
