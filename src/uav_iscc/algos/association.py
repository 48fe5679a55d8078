"""The association round (`MAPPOConfig.assoc = "sequential"`): the MUs choose their UAV
and (rho, eta) one after another in index order, MU k seeing what the MUs before it
committed to each UAV (`committed_load`: one broadcast per UAV and MU of the round,
docs/model.md). With `assoc = "parallel"` (the paper) every MU chooses at once from its
own observation. Both give the MU actor's outputs, samples and log-probs.

The round's broadcast (`committed_load`, from `edge_work`) lives here, with the one
trainer that plays the round, not in the env: the env's slot knows no order of choice.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc import observations
from uav_iscc.agents.distributions import Categorical
from uav_iscc.algos.actions import unit
from uav_iscc.algos.common import Nets
from uav_iscc.algos.heads import Sampled, at_choice, mu_continuous, mu_inputs, mu_policy, point
from uav_iscc.algos.mappo_config import MAPPOConfig
from uav_iscc.design import EnvSpec

# What UAV m broadcasts in the round: what the MUs before k have committed to it.
COMMITTED_FEATURES = 2  # per (MU k, UAV m): MUs so far x M / K, their edge work / f_m^max
# What MU k's `committed_load` reads of the MUs j < k (this slot's choice and the task
# features behind `edge_work`), and nothing of the MUs after it; tests/test_information.py.
COMMITTED_PEER_INPUTS = frozenset({"assoc", "rho", "task"})


def edge_work(task: Array, params: EnvSpec) -> Array:
    """D_k C_k / (T_k f_max) [..., K] from the scaled task features [..., K, 5]
    (`observations.task_features`): the share of a UAV's CPU that MU k's whole task would
    need if its edge part could use the whole deadline, a lower bound on what offloading it
    costs m."""
    bits = task[..., 0] * params.task_bits_max
    cycles = task[..., 1] * params.cycles_per_bit_max
    deadline = task[..., 4] * params.slot_s
    return bits * cycles / (deadline * params.uav_cpu_max_hz)


def _load_features(count: Array, work: Array, params: EnvSpec) -> Array:
    """[..., M, 2] from the MUs committed to each UAV [..., M] and their committed edge
    work (sum of rho_j `edge_work`_j) [..., M]."""
    scale = params.num_uavs / params.num_mus
    return jnp.stack([count * scale, work], axis=-1)


def _commitment(assoc: Array, rho: Array, work: Array, params: EnvSpec) -> tuple[Array, Array]:
    """What MUs commit to each UAV by their choices assoc [...] (0 local, m + 1 UAV m),
    offload ratios rho [...] and `edge_work` [...]: (one MU per chosen UAV [..., M], its
    rho x edge work there [..., M]); `_load_features` of their sums is what later MUs see."""
    hot = (assoc[..., None] == jnp.arange(1, params.num_uavs + 1)).astype(jnp.float32)
    return hot, hot * (rho * work)[..., None]


def committed_load(assoc: Array, rho: Array, work: Array, params: EnvSpec) -> Array:
    """What each MU sees in the association round [..., K, M, 2], from every MU's choice
    assoc [..., K], offload ratio rho [..., K] and `edge_work` [..., K]: for MU k, the
    `_load_features` of the `_commitment` of the MUs j < k."""
    before = lambda x: jnp.cumsum(x, axis=-2) - x  # noqa: E731  # exclusive prefix over k
    count, work_m = _commitment(assoc, rho, work, params)
    return _load_features(before(count), before(work_m), params)


def mu_outputs(
    cfg: MAPPOConfig, nets: Nets, w_mu: dict, obs: observations.MUObservation, params: EnvSpec,
    raw: Any = None,
) -> dict:  # fmt: skip
    """The MU actor's outputs on a batch of observations. With `assoc = "sequential"`
    every MU's are conditioned on what the MUs before it committed in `raw` = (assoc, x)
    (`committed_load`): the log-prob of a sequential sample, all MUs at once."""
    if cfg.assoc == "parallel":
        return nets.actor_mu.apply(w_mu, *mu_inputs(cfg, obs))
    assoc, x = raw
    work = edge_work(obs.task, params)
    load = committed_load(assoc, unit(x, cfg)[..., 0], work, params)
    return nets.actor_mu.apply(w_mu, *observations.mu_parts(obs), load)


def sequential_choice(
    cfg: MAPPOConfig, nets: Nets, w_mu: dict, obs: observations.MUObservation, params: EnvSpec,
    key: Array | None,
) -> tuple[Array, Array]:  # fmt: skip
    """The association round: MUs choose (assoc, x) one after another in index order, MU k
    seeing `_load_features` of the choices of MUs 0..k-1 (a `lax.scan` over k, running
    only the actor's `head` per MU). Samples with key; the mode and mean without."""
    own, pair = observations.mu_parts(obs)
    h, g, e = nets.actor_mu.apply(w_mu, own, pair, method="embed")
    work = edge_work(obs.task, params)
    M, K = params.num_uavs, params.num_mus
    keys = jax.random.split(jax.random.PRNGKey(0) if key is None else key, K)

    def choose(carry: tuple[Array, Array], xs: tuple) -> tuple[tuple[Array, Array], tuple]:
        count, committed = carry
        h_k, g_k, e_k, work_k, key_k = xs
        load = _load_features(count, committed, params)
        out = nets.actor_mu.apply(w_mu, h_k, g_k, e_k, load, method="head")
        if key is None:
            assoc = Categorical(out["logits"]).mode()
            x = point(mu_continuous(at_choice(out, assoc), cfg), cfg)
        else:
            k1, k2 = jax.random.split(key_k)
            assoc = Categorical(out["logits"]).sample(k1)
            x = mu_continuous(at_choice(out, assoc), cfg).sample(k2)
        one, work_m = _commitment(assoc, unit(x, cfg)[..., 0], work_k, params)
        return (count + one, committed + work_m), (assoc, x)

    zeros = jnp.zeros((*work.shape[:-1], M))
    by_mu = lambda a, axis: jnp.moveaxis(a, axis, 0)  # noqa: E731
    xs = (by_mu(h, -2), by_mu(g, -2), by_mu(e, -3), by_mu(work, -1), keys)
    _, (assoc, x) = jax.lax.scan(choose, (zeros, zeros), xs)
    return jnp.moveaxis(assoc, 0, -1), jnp.moveaxis(x, 0, -2)


def mu_sample(
    cfg: MAPPOConfig, nets: Nets, w_mu: dict, obs: observations.MUObservation, params: EnvSpec,
    key: Array,
) -> Sampled:  # fmt: skip
    """A sample of the MU policy with its log-prob and entropy, in either association mode."""
    if cfg.assoc == "parallel":
        return mu_policy(cfg, mu_outputs(cfg, nets, w_mu, obs, params), key)
    raw = sequential_choice(cfg, nets, w_mu, obs, params, key)
    return mu_policy(cfg, mu_outputs(cfg, nets, w_mu, obs, params, raw), None, raw)
