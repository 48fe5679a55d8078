"""Actor and critic networks (flax.linen). Shapes: agents on the second-to-last axis."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax.numpy as jnp
from jax import Array


class MLP(nn.Module):
    """Hidden layers with ReLU, then a linear head of `out` units (Table III: 64, 128)."""

    hidden: Sequence[int]
    out: int
    out_scale: float = 1.0

    @nn.compact
    def __call__(self, x: Array) -> Array:
        for h in self.hidden:
            x = nn.relu(nn.Dense(h, kernel_init=nn.initializers.orthogonal(jnp.sqrt(2.0)))(x))
        return nn.Dense(self.out, kernel_init=nn.initializers.orthogonal(self.out_scale))(x)


class Actor(nn.Module):
    """Shared policy of one agent type: an optional categorical head (`n_discrete` choices)
    and `n_continuous` bounded dimensions, as Beta (raw alpha, raw beta) or Gaussian (mean,
    log-std) parameters."""

    hidden: Sequence[int]
    n_discrete: int
    n_continuous: int
    dist: str  # "beta" or "gaussian"
    log_std_init: float = -0.5  # Gaussian only

    @nn.compact
    def __call__(self, obs: Array) -> dict[str, Array]:
        n_c = self.n_continuous
        heads = self.n_discrete + 2 * n_c if self.dist == "beta" else self.n_discrete + n_c
        y = MLP(self.hidden, heads, out_scale=0.01)(obs)
        out = {"logits": y[..., : self.n_discrete]}
        c = y[..., self.n_discrete :]
        if self.dist == "beta":
            out["raw_alpha"], out["raw_beta"] = c[..., :n_c], c[..., n_c:]
        else:
            out["mean"] = c
            out["log_std"] = jnp.broadcast_to(
                self.param("log_std", nn.initializers.constant(self.log_std_init), (n_c,)), c.shape
            )
        return out


class MLPCritic(nn.Module):
    """V_i = MLP([global state, own observation]) for each agent i of one type.

    The first layer is split as W_g s + W_o o_i, the same map as a dense layer on the
    concatenation, so the large global-state product is computed once per sample rather
    than once per agent.
    """

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, global_state: Array, own_obs: Array) -> Array:
        init = nn.initializers.orthogonal(jnp.sqrt(2.0))
        h = nn.Dense(self.hidden[0], kernel_init=init, name="global")(global_state)
        h = h[..., None, :] + nn.Dense(
            self.hidden[0], use_bias=False, kernel_init=init, name="own"
        )(own_obs)
        return MLP(tuple(self.hidden[1:]), 1)(nn.relu(h))[..., 0]


class AttentionCritic(nn.Module):
    """Attention critic of Sec. III-C, eqs. (61)-(62), for the agents of one type.

    Per-type MLP encoders map every agent's observation to a `features`-dim vector z.
    Agent i's query is z_i; keys and values are the z of all *other* agents (both types,
    self excluded). Multi-head attention gives E_i, and V_i = MLP([z_i, E_i]).
    `own` selects which type the critic values: "mu" or "uav".
    """

    hidden: Sequence[int]
    features: int = 64
    heads: int = 4
    own: str = "mu"

    @nn.compact
    def __call__(self, mu_obs: Array, uav_obs: Array) -> Array:
        z_mu = MLP((self.features,), self.features, name="encoder_mu")(mu_obs)
        z_uav = MLP((self.features,), self.features, name="encoder_uav")(uav_obs)
        z_mu, z_uav = nn.relu(z_mu), nn.relu(z_uav)
        z_all = jnp.concatenate([z_mu, z_uav], axis=-2)  # [..., K+M, F]
        K = mu_obs.shape[-2]
        n = z_all.shape[-2]
        if self.own == "mu":
            z_own, first = z_mu, 0
        else:
            z_own, first = z_uav, K
        q_idx = first + jnp.arange(z_own.shape[-2])
        mask = q_idx[:, None] != jnp.arange(n)[None, :]  # [n_own, K+M], self excluded
        attn = nn.MultiHeadDotProductAttention(
            num_heads=self.heads, qkv_features=self.features, out_features=self.features
        )(z_own, z_all, z_all, mask=mask[None])
        return MLP(self.hidden, 1)(jnp.concatenate([z_own, attn], axis=-1))[..., 0]
