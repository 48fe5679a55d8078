"""The association round (`MAPPOConfig.assoc = "sequential"`): the MUs choose their UAV
and (rho, eta) one after another in index order, MU k seeing what the MUs before it
committed to each UAV (`env.committed_load`: one broadcast per UAV and MU of the round,
docs/model.md). With `assoc = "parallel"` (the paper) every MU chooses at once from its
own observation. Both give the MU actor's outputs, samples and log-probs.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from uav_iscc import env
from uav_iscc.agents.distributions import Categorical
from uav_iscc.algos.actions import unit
from uav_iscc.algos.common import Nets
from uav_iscc.algos.heads import Sampled, at_choice, mu_continuous, mu_inputs, mu_policy, point
from uav_iscc.algos.mappo_config import MAPPOConfig
from uav_iscc.params import EnvParams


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
            x = point(mu_continuous(at_choice(out, assoc), cfg), cfg)
        else:
            k1, k2 = jax.random.split(key_k)
            assoc = Categorical(out["logits"]).sample(k1)
            x = mu_continuous(at_choice(out, assoc), cfg).sample(k2)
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
