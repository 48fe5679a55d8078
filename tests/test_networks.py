"""Actor and critic networks (agents/networks.py): shapes, symmetries, the self-exclusion mask."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc.agents.networks import Actor, AttentionCritic, MLPCritic

K, M = 4, 3  # MUs, UAVs
D_MU, D_UAV = 6, 9  # observation sizes
HIDDEN, FEATURES, HEADS = (16, 16), 8, 2
ATOL = 1e-5
SEEDS = np.arange(3)  # PRNG seeds 0, 1, 2, passed into the jitted test programs


def _obs(seed: int, *batch: int):
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    return (
        jax.random.normal(k1, (*batch, K, D_MU)),
        jax.random.normal(k2, (*batch, M, D_UAV)),
    )


@pytest.fixture(scope="module", params=["mu", "uav"])
def critic(request):
    own = request.param
    net = AttentionCritic(HIDDEN, FEATURES, HEADS, own)

    @jax.jit
    def init(seed, key):
        weights = net.init(key, *_obs(seed))
        # Random (not zero) biases too, so nothing is accidentally symmetric.
        leaves, tree = jax.tree_util.tree_flatten(weights)
        keys = jax.random.split(key, len(leaves))
        noisy = [x + 0.1 * jax.random.normal(k, x.shape) for x, k in zip(leaves, keys, strict=True)]
        return jax.tree_util.tree_unflatten(tree, noisy)

    return own, net, init(0, jax.random.PRNGKey(1))


# ----------------------------------------------------------------------------- attention critic


def test_attention_critic_shapes_and_batching(critic):
    own, net, p = critic
    n_own = K if own == "mu" else M

    @jax.jit
    def compute(p, seed):
        mu, uav = _obs(seed, 3, 5)  # leading [T, N] like a rollout
        return net.apply(p, mu, uav), net.apply(p, mu[1, 2], uav[1, 2])

    v, v00 = jax.device_get(compute(p, 2))
    assert v.shape == (3, 5, n_own)
    # Batched evaluation equals per-sample evaluation (the mask broadcasts over batch axes).
    assert v00.shape == (n_own,)
    np.testing.assert_allclose(v[1, 2], v00, atol=ATOL)


def test_attention_critic_permutation_equivariance(critic):
    own, net, p = critic
    perm_mu = np.array([2, 0, 3, 1])
    perm_uav = np.array([1, 2, 0])

    @jax.jit
    def compute(p, seed):
        mu, uav = _obs(seed)
        return (
            net.apply(p, mu, uav),
            net.apply(p, mu[perm_mu], uav),
            net.apply(p, mu, uav[perm_uav]),
        )

    v, v_pmu, v_puav = jax.device_get(compute(p, 3))
    if own == "mu":
        # Values are per MU: permuting MU rows permutes them the same way ...
        np.testing.assert_allclose(v_pmu, v[perm_mu], atol=ATOL)
        # ... and permuting the UAVs (keys/values only) leaves every MU value unchanged.
        np.testing.assert_allclose(v_puav, v, atol=ATOL)
    else:
        np.testing.assert_allclose(v_puav, v[perm_uav], atol=ATOL)
        np.testing.assert_allclose(v_pmu, v, atol=ATOL)
    # Sanity: the test is not vacuous, the values differ between agents.
    assert np.ptp(np.asarray(v)) > 1e-3


def test_attention_critic_own_observation_changes_own_value(critic):
    own, net, p = critic
    i = 1

    @jax.jit
    def compute(p, seed):
        mu, uav = _obs(seed)
        apply = functools.partial(net.apply, p)
        v = apply(mu, uav)
        v2 = apply(mu.at[i].add(1.0), uav) if own == "mu" else apply(mu, uav.at[i].add(1.0))
        v3 = apply(mu, uav.at[0].add(1.0)) if own == "mu" else apply(mu.at[0].add(1.0), uav)
        return v, v2, v3

    v, v2, v3 = jax.device_get(compute(p, 4))
    d = np.abs(np.asarray(v2 - v))
    assert d[i] > 1e-4
    # The other agents of the type see agent i through attention, so they change too.
    assert np.all(np.delete(d, i) > 1e-7)
    # The other type's observations enter every value (through keys/values).
    assert np.all(np.abs(np.asarray(v3 - v)) > 1e-7)


def _attention_parts(net, p, mu, uav):
    """The attention layer's query/key/value projections and output, via flax's
    capture_intermediates (every submodule's __call__ output). Traceable: call it under jit."""
    captured = net.apply(p, mu, uav, capture_intermediates=True, mutable=["intermediates"])[1]
    it = captured["intermediates"]["MultiHeadDotProductAttention_0"]
    return (
        it["query"]["__call__"][0],  # [n_own, H, d]
        it["key"]["__call__"][0],  # [K+M, H, d]
        it["value"]["__call__"][0],  # [K+M, H, d]
        it["__call__"][0],  # [n_own, F]: E_i after the output projection
    )


def test_attention_self_excluded_reference(critic):
    """E_i = sum_{w != i} softmax_w(q_i . k_w / sqrt(d)) v_w (eqs. 61-62), recomputed from the
    captured projections: the module's output matches the self-excluded reference and not
    the one that lets agent i attend to itself."""
    own, net, p = critic
    first = 0 if own == "mu" else K

    @jax.jit
    def compute(p, seed):
        q, k, v, out = _attention_parts(net, p, *_obs(seed))
        n_own, n = q.shape[0], k.shape[0]
        logits = jnp.einsum("qhd,khd->hqk", q, k) / jnp.sqrt(q.shape[-1])
        w_o = p["params"]["MultiHeadDotProductAttention_0"]["out"]

        def project(mask):
            w = jax.nn.softmax(jnp.where(mask[None], logits, -jnp.inf), axis=-1)
            e = jnp.einsum("hqk,khd->qhd", w, v)
            return jnp.einsum("qhd,hdf->qf", e, w_o["kernel"]) + w_o["bias"]

        self_mask = (first + jnp.arange(n_own))[:, None] == jnp.arange(n)[None, :]
        return out, project(~self_mask), project(jnp.ones_like(self_mask))

    out, excluded, included = jax.device_get(compute(p, 5))
    np.testing.assert_allclose(out, excluded, atol=ATOL)
    assert np.max(np.abs(np.asarray(out - included))) > 1e-4


def test_attention_single_other_agent_ignores_own_keys():
    """K = 1 MU and M = 1 UAV: the MU's only key is the UAV, so its attention output E is
    the UAV's projected value whatever the MU observes (its own obs enters only as the
    query, whose softmax over one key is 1). With self included E would depend on it.
    Likewise for the UAV critic with the UAV's observation changed."""
    for own in ("mu", "uav"):
        net = AttentionCritic(HIDDEN, FEATURES, HEADS, own)

        @jax.jit
        def compute(seeds, net=net, own=own):
            keys = [jax.random.PRNGKey(s) for s in seeds]
            mu = jax.random.normal(keys[0], (1, D_MU))
            uav = jax.random.normal(keys[1], (1, D_UAV))
            w = net.init(keys[2], mu, uav)
            # A batch of two: the original and one with the own agent's observation shifted.
            mus = jnp.stack([mu, mu + 3.0 * (own == "mu")])
            uavs = jnp.stack([uav, uav + 3.0 * (own == "uav")])
            return _attention_parts(net, w, mus, uavs)[3], net.apply(w, mus, uavs)

        e, v = jax.device_get(compute(SEEDS))  # e: [2, 1, F]
        np.testing.assert_allclose(e[0], e[1], atol=ATOL)
        # ... while V does change (through z_own), so the check is not vacuous.
        assert abs(float(v[0, 0] - v[1, 0])) > 1e-5


# ----------------------------------------------------------------------------- MLP critic


def test_mlp_critic_shape_and_inputs():
    net = MLPCritic(HIDDEN)
    perm = np.array([3, 1, 0, 2])

    @jax.jit
    def inputs(seeds):
        keys = [jax.random.PRNGKey(s) for s in seeds]
        g = jax.random.normal(keys[0], (3, 20))
        own = jax.random.normal(keys[1], (3, K, D_MU))
        w = net.init(keys[2], g[0], own[0])
        same = own.at[:, 1].set(own[:, 3])
        return w, g, own, g.at[0, 5].add(2.0), own.at[0, 2].add(2.0), same, own[:, perm]

    # One executable for every batch of 3 (the exact-zero checks below compare its calls).
    apply = jax.jit(net.apply)
    w, g, own, g_d, own_d, same, own_p = inputs(SEEDS)
    r = jax.device_get(
        {
            "v": apply(w, g, own),
            "v2": apply(w, g[2], own[2]),
            "dg": apply(w, g_d, own),
            "do": apply(w, g, own_d),
            "same": apply(w, g, same),
            "perm": apply(w, g, own_p),
        }
    )
    v = r["v"]
    assert v.shape == (3, K)
    np.testing.assert_allclose(v[2], r["v2"], atol=ATOL)
    # Depends on the global state (every agent) and on the own observation (that agent).
    dv_g = np.abs(np.asarray(r["dg"] - v))[0]
    assert np.all(dv_g > 1e-6)
    dv_o = np.abs(np.asarray(r["do"] - v))[0]
    assert dv_o[2] > 1e-6 and np.all(np.delete(dv_o, 2) == 0)
    # Agents with identical observations get identical values; rows permute with the obs.
    vs = r["same"]
    np.testing.assert_array_equal(vs[:, 1], vs[:, 3])
    np.testing.assert_allclose(r["perm"], v[:, perm], atol=ATOL)


# ----------------------------------------------------------------------------- actor


@pytest.mark.parametrize("dist", ["beta", "gaussian"])
def test_actor_heads(dist):
    net = Actor(HIDDEN, 3, 2, dist)
    # A continuous-only actor (the UAV's) has an empty logits head.
    u = Actor(HIDDEN, 0, 4, dist)

    @jax.jit
    def compute(seeds):
        keys = [jax.random.PRNGKey(s) for s in seeds]
        obs = jax.random.normal(keys[0], (5, K, D_MU))
        w = net.init(keys[1], obs[0])
        pu = u.init(keys[2], obs[0])
        return w, net.apply(w, obs), u.apply(pu, obs)["logits"]

    w, out, u_logits = jax.device_get(compute(SEEDS))
    assert out["logits"].shape == (5, K, 3)
    if dist == "beta":
        assert set(out) == {"logits", "raw_alpha", "raw_beta"}
        assert out["raw_alpha"].shape == out["raw_beta"].shape == (5, K, 2)
    else:
        assert set(out) == {"logits", "mean", "log_std"}
        assert out["mean"].shape == out["log_std"].shape == (5, K, 2)
        # State-independent log-std: one parameter vector shared by all inputs.
        assert w["params"]["log_std"].shape == (2,)
        np.testing.assert_array_equal(out["log_std"][0, 0], out["log_std"][4, 3])
    # Small output init (out_scale 0.01): near-uniform association, near-symmetric Beta.
    assert float(np.max(np.abs(out["logits"]))) < 0.5
    assert u_logits.shape == (5, K, 0)
