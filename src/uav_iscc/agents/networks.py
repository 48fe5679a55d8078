"""Actor and critic networks (flax.linen). Shapes: agents on the second-to-last axis.

MAPPO: `Actor` (an MLP on the flat observation, Table III), `PairwiseMUActor` and
`SlotUAVActor` (this project's structured actors, the `tuned` preset), `MLPCritic` and
`AttentionCritic` (Sec. III-C). MADDPG: `DeterministicActor` and `QCritic`.
"""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax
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
    # Extra logits, out["gate"]: a `ZeroInflated` dimension's gate, or a `Levels` head's.
    n_gates: int = 0

    @nn.compact
    def __call__(self, obs: Array) -> dict[str, Array]:
        n_c = self.n_continuous
        heads = self.n_discrete + 2 * n_c if self.dist == "beta" else self.n_discrete + n_c
        y = MLP(self.hidden, heads + self.n_gates, out_scale=0.01)(obs)
        out = {"logits": y[..., : self.n_discrete]}
        if self.n_gates:
            out["gate"], y = y[..., heads:], y[..., :heads]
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

    `outputs` > 1 gives that many values per agent ([.., n, outputs]; MAPPO's reward and
    constraint-cost values share the network up to the last layer); 1 gives [.., n].
    """

    hidden: Sequence[int]
    outputs: int = 1

    @nn.compact
    def __call__(self, global_state: Array, own_obs: Array) -> Array:
        init = nn.initializers.orthogonal(jnp.sqrt(2.0))
        h = nn.Dense(self.hidden[0], kernel_init=init, name="global")(global_state)
        h = h[..., None, :] + nn.Dense(
            self.hidden[0], use_bias=False, kernel_init=init, name="own"
        )(own_obs)
        return _values(MLP(tuple(self.hidden[1:]), self.outputs)(nn.relu(h)))


class AttentionCritic(nn.Module):
    """Attention critic of Sec. III-C, eqs. (61)-(62), for the agents of one type.

    Per-type MLP encoders map every agent's observation to a `features`-dim vector z.
    Agent i's query is z_i; keys and values are the z of all *other* agents (both types,
    self excluded). Multi-head attention gives E_i, and V_i = MLP([z_i, E_i]).
    `own` selects which type the critic values: "mu" or "uav". `outputs` as `MLPCritic`'s.
    """

    hidden: Sequence[int]
    features: int = 64
    heads: int = 4
    own: str = "mu"
    outputs: int = 1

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
        return _values(MLP(self.hidden, self.outputs)(jnp.concatenate([z_own, attn], axis=-1)))


def _values(y: Array) -> Array:
    """A critic's last layer [.., n, outputs] as its values: [.., n] for one output."""
    return y[..., 0] if y.shape[-1] == 1 else y


class PairwiseMUActor(nn.Module):
    """The MU policy with an association head shared over UAVs (docs/learning.md).

    own [.., K, D] and pair [.., K, M, F] (`observations.mu_parts`): h_k = MLP(own_k); the score of
    UAV m is a shared MLP of [h_k, pair_km] (width `embed`), and "local" has its own linear
    score, so the head is equivariant to UAV indices and can express "nearest, least
    loaded". The (rho, eta) parameters are given for every choice c in 0..M
    ([.., K, M+1, 2]), from the chosen UAV's pair embedding (h_k's for local); the policy
    uses the sampled choice's.

    With `gates` > 0 the head also gives, per choice, that many logits (out["gate"]
    [.., K, M+1, gates]): the logit of compressing at all (1, `ZeroInflated`; MAPPO's
    `compress_head = "gated"`) or one per compression level (`Levels`, "levels").

    With `committed` > 0 (MAPPO's `assoc = "sequential"`) the pair's second layer also
    takes `committed` features of what the MUs before k committed to UAV m (load
    [.., K, M, committed], `algos.association.committed_load`). `embed` computes
    everything that does not depend on them once, so a sampler that lets the MUs choose
    one after another runs only `head` per MU.
    """

    hidden: Sequence[int]
    embed_dim: int = 32
    dist: str = "beta"  # or "gaussian": mean and a state-independent log-std
    log_std_init: float = -0.5
    committed: int = 0
    gates: int = 0

    def setup(self) -> None:
        init = nn.initializers.orthogonal(jnp.sqrt(2.0))
        small = nn.initializers.orthogonal(0.01)
        E = self.embed_dim
        self.own = MLP(self.hidden[:-1], self.hidden[-1], jnp.sqrt(2.0))
        self.own_embed = nn.Dense(E, kernel_init=init)
        self.pair_in = nn.Dense(E, kernel_init=init)
        self.pair_hidden = nn.Dense(E, kernel_init=init)
        if self.committed:
            self.load_in = nn.Dense(E, kernel_init=init)
        self.score = nn.Dense(1, kernel_init=small)
        self.local = nn.Dense(1, kernel_init=small)
        self.cont = nn.Dense(4, kernel_init=small)
        if self.gates:
            self.gate_logit = nn.Dense(self.gates, kernel_init=small)
        if self.dist != "beta":
            self.log_std = self.param("log_std", nn.initializers.constant(self.log_std_init), (2,))

    def embed(self, own: Array, pair: Array) -> tuple[Array, Array, Array]:
        """(h [.., K, H], g [.., K, E], the pair's first layer [.., K, M, E])."""
        h = nn.relu(self.own(own))
        g = self.own_embed(h)
        return h, g, nn.relu(self.pair_in(pair) + g[..., None, :])

    def head(self, h: Array, g: Array, e: Array, load: Array | None = None) -> dict[str, Array]:
        """The policy's parameters from `embed`'s parts (any leading axes); no load is
        nothing committed yet."""
        z = self.pair_hidden(e)
        if self.committed:
            load = jnp.zeros((*e.shape[:-1], self.committed)) if load is None else load
            z = z + self.load_in(load)
        z = nn.relu(z)
        score = self.score(z)[..., 0]  # [.., M]
        choice = jnp.concatenate([nn.relu(g)[..., None, :], z], axis=-2)  # [.., M+1, E]
        c = self.cont(choice)
        logits = jnp.concatenate([self.local(h), score], -1)
        gate = {"gate": self.gate_logit(choice)} if self.gates else {}
        if self.dist == "beta":
            return {"logits": logits, "raw_alpha": c[..., :2], "raw_beta": c[..., 2:], **gate}
        log_std = jnp.broadcast_to(self.log_std, c[..., :2].shape)
        return {"logits": logits, "mean": c[..., :2], "log_std": log_std, **gate}

    def __call__(self, own: Array, pair: Array, load: Array | None = None) -> dict[str, Array]:
        return self.head(*self.embed(own, pair), load)


class SlotUAVActor(nn.Module):
    """The UAV policy over its MU slots (docs/learning.md).

    own [.., M, D], slots [.., M, K, F] and served [.., M, K] (`observations.uav_parts`): every
    slot is embedded by a shared MLP (width `embed`), the served ones are averaged (a deep
    set over the UAV's MUs), and a trunk on [MLP(own), mean, |K_m|/K] gives the motion's
    parameters. The CPU share of MU k comes from a shared head on [trunk, slot_k]: one
    distribution per MU, the same function for every MU. Output as `Actor`'s:
    raw_alpha, raw_beta (or mean, log_std) [.., M, 2 + K].
    """

    hidden: Sequence[int]
    embed: int = 32
    dist: str = "beta"  # or "gaussian": mean and a state-independent log-std
    log_std_init: float = -0.5

    @nn.compact
    def __call__(self, own: Array, slots: Array, served: Array) -> dict[str, Array]:
        init = nn.initializers.orthogonal(jnp.sqrt(2.0))
        small = nn.initializers.orthogonal(0.01)
        E, H = self.embed, self.hidden[-1]
        phi = nn.relu(MLP((E,), E, jnp.sqrt(2.0), name="slot")(slots))  # [.., M, K, E]
        n = jnp.sum(served, axis=-1, keepdims=True)
        pooled = jnp.sum(served[..., None] * phi, axis=-2) / jnp.maximum(n, 1.0)
        g = nn.relu(MLP(self.hidden[:-1], H, jnp.sqrt(2.0), name="own")(own))
        trunk_in = jnp.concatenate([g, pooled, n / served.shape[-1]], axis=-1)
        trunk = nn.relu(nn.Dense(H, kernel_init=init, name="trunk")(trunk_in))
        motion = nn.Dense(4, kernel_init=small, name="motion")(trunk)  # [.., M, 4]
        t = nn.Dense(E, kernel_init=init, name="cpu_trunk")(trunk)
        z = nn.relu(nn.Dense(E, kernel_init=init, name="cpu_slot")(phi) + t[..., None, :])
        cpu = nn.Dense(2, kernel_init=small, name="cpu")(z)  # [.., M, K, 2]
        first = jnp.concatenate([motion[..., :2], cpu[..., 0]], axis=-1)
        second = jnp.concatenate([motion[..., 2:], cpu[..., 1]], axis=-1)
        return {"logits": jnp.zeros((*own.shape[:-1], 0)), **_heads(self, first, second)}


def _heads(module: nn.Module, first: Array, second: Array) -> dict[str, Array]:
    """Continuous head parameters from two equal-shaped outputs: Beta (raw alpha, raw beta),
    or Gaussian (mean from the first, a learned state-independent log-std)."""
    if module.dist == "beta":
        return {"raw_alpha": first, "raw_beta": second}
    n = first.shape[-1]
    log_std = module.param("log_std", nn.initializers.constant(module.log_std_init), (n,))
    return {"mean": first, "log_std": jnp.broadcast_to(log_std, first.shape)}


class DeterministicActor(nn.Module):
    """MADDPG's mu_theta(o): `n_discrete` association logits and `n_continuous` sigmoid
    outputs in [0, 1]."""

    hidden: Sequence[int]
    n_discrete: int
    n_continuous: int

    @nn.compact
    def __call__(self, obs: Array) -> dict[str, Array]:
        y = MLP(self.hidden, self.n_discrete + self.n_continuous, out_scale=0.01)(obs)
        return {"logits": y[..., : self.n_discrete], "x": jax.nn.sigmoid(y[..., self.n_discrete :])}


class QCritic(nn.Module):
    """MADDPG's centralised Q_i(x, a_1..a_n, o_i) for each agent i of one type (Lowe et al.,
    eq. 5).

    `state` [.., S] holds every observation (and the other type's actions, if any),
    `actions` [.., n, A] the joint action of this type, `own_obs` [.., n, D] each agent's
    observation (with its index), so the shared network returns one Q per agent. The first
    layer is split, W_s s + sum_j W_j a_j + W_o o_i, the same map as one dense layer on the
    concatenation. `replace` [.., n, A] evaluates every Q_i at the joint action with only
    a_i replaced by replace_i, others' kept (the MADDPG actor gradient): by linearity that
    adds W_i (replace_i - a_i) to agent i's first layer, one pass for all n agents.
    """

    hidden: Sequence[int]

    @nn.compact
    def __call__(
        self, state: Array, actions: Array, own_obs: Array, replace: Array | None = None
    ) -> Array:
        n, A = actions.shape[-2:]
        H = self.hidden[0]
        init = nn.initializers.orthogonal(jnp.sqrt(2.0))
        w_a = self.param(
            "actions", lambda k: init(k, (n * A, H)).reshape(n, A, H) / jnp.sqrt(1.0 * n)
        )
        h = nn.Dense(H, kernel_init=init, name="state")(state)
        h = h + jnp.einsum("...ja,jah->...h", actions, w_a)
        h = h[..., None, :] + nn.Dense(H, use_bias=False, kernel_init=init, name="own")(own_obs)
        if replace is not None:
            h = h + jnp.einsum("...ia,iah->...ih", replace - actions, w_a)
        return MLP(tuple(self.hidden[1:]), 1)(nn.relu(h))[..., 0]
