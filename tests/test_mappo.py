"""MAPPO trainer (algos/mappo.py): GAE, ValueNorm, policy heads, PPO loss, learning.

Compiling one trainer update takes tens of seconds on CPU, so every test that trains uses
the one module-scoped trainer `CFG` below (same shapes, compiled once).
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from uav_iscc import env, evaluation, mdp, observations, scenarios
from uav_iscc.agents.distributions import EPS, Beta, Categorical
from uav_iscc.algos import (
    actions,
    association,
    common,
    heads,
    heuristics,
    kickstart,
    mappo,
    mappo_config,
)

PARAMS = scenarios.get("tiny")  # M = 2 UAVs, K = 4 MUs, 20-slot episodes
K, M = PARAMS.num_mus, PARAMS.num_uavs
N_UPDATES = 30
# One rollout of 20 slots x 4 envs (one episode each) per update, 5 full-batch PPO epochs.
CFG = mappo.MAPPOConfig(
    algo="atb-mappo",
    num_envs=4,
    rollout_steps=20,
    total_steps=4 * 20 * N_UPDATES,
    epochs=5,
    num_minibatches=1,
)
EVAL_EPISODES, EVAL_SPLIT = 8, "validation"


@functools.cache
def _obs0():
    """Key 0's reset observations as numpy arrays: one program (`runtime.traced_once`), run
    on first use, not at import (collection runs in every xdist worker)."""
    return jax.device_get(env.reset(jax.random.PRNGKey(0), PARAMS)[0])


# ----------------------------------------------------------------------------- GAE


def test_gae_hand_computed_with_truncation():
    """T = 3, gamma = 0.9, lambda = 0.8, the episode is truncated after slot 1; the value of
    the state it ended in is 4.0 (bootstrapped), the rollout's last next value is 2.0.

    next_values = [V_1, boot_1, last] = [1.0, 4.0, 2.0]
    delta_t = r_t + gamma next_t - V_t,  A_t = delta_t + gamma lambda (1 - d_t) A_{t+1}
      t = 2: delta = 3 + 0.9 * 2.0 - 1.5 = 3.3            A_2 = 3.3
      t = 1: delta = 2 + 0.9 * 4.0 - 1.0 = 4.6            A_1 = 4.6 (A_2 not carried over)
      t = 0: delta = 1 + 0.9 * 1.0 - 0.5 = 1.4            A_0 = 1.4 + 0.72 * 4.6 = 4.712
    returns = A + V = [5.212, 5.6, 4.8]. A true terminal is boot = 0: A_1 = 1.0, as the old
    time-limit-as-terminal rule gave."""

    @jax.jit
    def compute(r, v, d):
        nxt = mappo.next_values(v, jnp.array(2.0), jnp.array([0.0, 4.0, 0.0]), d)
        adv, ret = mappo.gae(r, v, nxt, d, 0.9, 0.8)
        terminal = mappo.next_values(v, jnp.array(2.0), jnp.zeros(3), d)
        adv0, _ = mappo.gae(r, v, terminal, d, 0.9, 0.8)
        return nxt, adv, ret, adv0

    r = np.array([1.0, 2.0, 3.0], np.float32)
    v = np.array([0.5, 1.0, 1.5], np.float32)
    d = np.array([0.0, 1.0, 0.0], np.float32)
    nxt, adv, ret, adv0 = jax.device_get(compute(r, v, d))
    np.testing.assert_allclose(nxt, [1.0, 4.0, 2.0])
    np.testing.assert_allclose(adv, [4.712, 4.6, 3.3], rtol=1e-6)
    np.testing.assert_allclose(ret, [5.212, 5.6, 4.8], rtol=1e-6)
    np.testing.assert_allclose(adv0, [2.12, 1.0, 3.3], rtol=1e-6)


def _gae_loop(r, v, nxt, d, gamma, lam):
    T = len(r)
    adv = np.zeros_like(r)
    nxt_adv = np.zeros_like(r[0])
    for t in reversed(range(T)):
        delta = r[t] + gamma * nxt[t] - v[t]
        adv[t] = delta + gamma * lam * (1.0 - d[t]) * nxt_adv
        nxt_adv = adv[t]
    return adv, adv + v


def test_gae_matches_python_loop():
    rng = np.random.default_rng(0)
    T, N, A = 17, 3, 4  # time, envs, agents
    r = rng.normal(size=(T, N, A)).astype(np.float32)
    v = rng.normal(size=(T, N, A)).astype(np.float32)
    d = np.broadcast_to((rng.uniform(size=(T, N, 1)) < 0.2).astype(np.float32), (T, N, A))
    last = rng.normal(size=(N, A)).astype(np.float32)
    boot = rng.normal(size=(T, N, A)).astype(np.float32)
    gae = jax.jit(mappo.gae)  # gamma and lambda traced: one program for every call below
    nxt = np.asarray(jax.jit(mappo.next_values)(v, last, boot, d))
    want_nxt = np.where(d > 0, boot, np.concatenate([v[1:], last[None]]))
    np.testing.assert_array_equal(nxt, want_nxt)
    for gamma, lam in ((0.98, 0.95), (0.5, 1.0), (1.0, 0.0), (0.0, 0.9)):
        adv, ret = jax.device_get(gae(r, v, nxt, d, gamma, lam))
        want_adv, want_ret = _gae_loop(r, v, nxt, d, gamma, lam)
        np.testing.assert_allclose(adv, want_adv, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(ret, want_ret, rtol=1e-5, atol=1e-5)
    # lambda = 0 is the one-step TD error; gamma = 0 leaves r - V (an MU's bandit case);
    # gamma = lambda = 1 without dones is the MC return.
    adv0, _ = jax.device_get(gae(r, v, nxt, 0 * d, 0.9, 0.0))
    np.testing.assert_allclose(adv0, r + 0.9 * nxt - v, rtol=1e-5, atol=1e-5)
    adv_b, _ = jax.device_get(gae(r, v, nxt, d, 0.0, 0.95))
    np.testing.assert_allclose(adv_b, r - v, rtol=1e-6, atol=1e-6)
    plain = np.concatenate([v[1:], last[None]])
    _, ret1 = jax.device_get(gae(r, v, plain, 0 * d, 1.0, 1.0))
    mc = np.cumsum(r[::-1], axis=0)[::-1] + last
    np.testing.assert_allclose(ret1, mc, rtol=1e-4, atol=1e-4)


def test_explained_variance_by_hand():
    """1 - Var(ret - V)/Var(ret): V = ret -> 1; V = mean(ret) -> 0; ret = [1, 2, 3, 4],
    V = [1, 1, 3, 3] -> residual [0, 1, 0, 1], Var 0.25 / Var(ret) 1.25 -> 0.8."""
    explained_variance = jax.jit(mappo.explained_variance)  # one program for the four
    ret = np.array([1.0, 2.0, 3.0, 4.0], np.float32)
    assert float(explained_variance(ret, ret)) == pytest.approx(1.0)
    assert float(explained_variance(np.full(4, 2.5, np.float32), ret)) == pytest.approx(0.0)
    ev = float(explained_variance(np.array([1.0, 1.0, 3.0, 3.0], np.float32), ret))
    assert ev == pytest.approx(0.8)
    assert np.isnan(float(explained_variance(ret, np.ones(4, np.float32))))


# ----------------------------------------------------------------------------- ValueNorm


def test_value_norm_one_update_is_debiased():

    @jax.jit
    def compute(x, y):
        vn = mappo.ValueNorm.init().update(x)  # default beta = 0.99999: debiasing is essential
        return vn.stats(), vn.denormalize(vn.normalize(y)), vn.normalize(x)

    x = np.array([1.0, 2.0, 3.0, 10.0], np.float32)
    y = np.linspace(-20.0, 20.0, 9, dtype=np.float32)
    (mu, sd), round_trip, x_norm = jax.device_get(compute(x, y))
    np.testing.assert_allclose(mu, np.mean(x), rtol=1e-3)
    np.testing.assert_allclose(sd, np.std(x), rtol=1e-3)
    np.testing.assert_allclose(round_trip, y, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(x_norm.mean(), 0.0, atol=1e-3)
    np.testing.assert_allclose(x_norm.std(), 1.0, rtol=1e-3)


def test_value_norm_converges_to_data_statistics():
    rng = np.random.default_rng(1)
    batches = rng.normal(3.0, 2.0, size=(300, 64)).astype(np.float32)
    vn = mappo.ValueNorm.init()
    upd = jax.jit(lambda vn, x: vn.update(x, beta=0.999))
    for b in batches:
        vn = upd(vn, b)

    @jax.jit
    def final(vn):
        const = mappo.ValueNorm.init().update(jnp.full(8, 5.0))
        return (
            vn.stats(),
            const.stats(),
            const.normalize(jnp.array([4.0, 5.0, 6.0])),
            mappo.ValueNorm.init().stats(),
        )

    (mu, sd), const_stats, const_norm, init_stats = jax.device_get(final(vn))
    # beta close to 1: nearly uniform weights over the 300 batches.
    np.testing.assert_allclose(mu, batches.mean(), atol=0.05)
    np.testing.assert_allclose(sd, batches.std(), rtol=0.03)
    # A constant return has its variance floored (1e-2) instead of dividing by zero.
    np.testing.assert_allclose(const_stats, [5.0, 0.1], rtol=1e-4)
    assert np.all(np.isfinite(const_norm))
    # Before any update the stats are (0, 0.1): finite.
    assert np.all(np.isfinite(init_stats))


# ----------------------------------------------------------------------------- config, heads


def test_config_validation_and_num_updates():
    with pytest.raises(ValueError, match="algo"):
        mappo.MAPPOConfig(algo="ppo")
    with pytest.raises(ValueError, match="num_minibatches"):
        mappo.MAPPOConfig(num_envs=3, rollout_steps=5, num_minibatches=2)
    with pytest.raises(ValueError, match="epochs"):
        mappo.MAPPOConfig(epochs=0)
    with pytest.raises(ValueError, match="gamma_mu"):
        mappo.MAPPOConfig(gamma_mu=1.5)
    with pytest.raises(ValueError, match="arch"):
        mappo.MAPPOConfig(arch="transformer")
    with pytest.raises(ValueError, match="clip"):
        mappo.MAPPOConfig(clip=float("nan"))
    with pytest.raises(ValueError, match="assoc"):
        mappo.MAPPOConfig(assoc="greedy")
    with pytest.raises(ValueError, match=r"assoc = 'sequential' needs arch = 'structured'"):
        mappo.MAPPOConfig(assoc="sequential")
    with pytest.raises(ValueError, match=r"beta_min_conc = 2.0 needs beta_param = 'mean'"):
        mappo.MAPPOConfig(beta_min_conc=2.0)
    with pytest.raises(ValueError, match=r"beta_min_conc = -1.0"):
        mappo.MAPPOConfig(beta_param="mean", beta_min_conc=-1.0)

    assert CFG.num_updates == N_UPDATES
    assert mappo.MAPPOConfig(num_envs=2, rollout_steps=20, total_steps=10).num_updates == 1
    assert mappo.MAPPOConfig(algo="pure-mappo").dist == "gaussian"
    assert mappo.MAPPOConfig(algo="beta-mappo").dist == "beta"


def test_annealed_tail_schedule_by_hand():
    """5 updates, anneal over the last 2: the scale is min(1, (5 - u)/2) for update u, so
    1, 1, 1, 1, 0.5; only the learning rates and the entropy bonus move."""
    cfg = mappo.MAPPOConfig(num_envs=2, rollout_steps=10, total_steps=100, anneal_steps=40)
    h = cfg.hyper()
    for u, f in enumerate([1.0, 1.0, 1.0, 1.0, 0.5]):
        a = mappo.annealed(cfg, h, jnp.int32(u))
        for k in h:
            want = h[k] * f if k in ("actor_lr", "critic_lr", "ent_coef") else h[k]
            assert float(a[k]) == pytest.approx(float(want), rel=1e-6), (u, k)
    # A run shorter than the anneal (e.g. the demo's) anneals over all of it from the base.
    short = dataclasses.replace(cfg, anneal_steps=1000)
    got = [float(mappo.annealed(short, h, jnp.int32(u))["ent_coef"]) for u in range(5)]
    assert got == pytest.approx([float(h["ent_coef"]) * f for f in (1, 0.8, 0.6, 0.4, 0.2)])
    off = dataclasses.replace(cfg, anneal_steps=0)
    assert mappo.annealed(off, h, jnp.int32(4)) is h  # the paper: constant
    # The schedule depends on the number of updates, so total_steps enters the compile key
    # exactly when annealing is on.
    assert cfg.compile_key().total_steps == 100
    assert off.compile_key().total_steps == mappo.MAPPOConfig.total_steps
    with pytest.raises(ValueError, match=r"anneal_steps = -1.*allowed"):
        mappo.MAPPOConfig(anneal_steps=-1)


def _mu_out(dist: str, key, B: int = 3):
    """Random MU actor outputs (key 0 in the tests). Traceable: call it under jit."""
    k = jax.random.split(key, 3)
    out = {"logits": jax.random.normal(k[0], (B, K, M + 1))}
    if dist == "beta":
        out["raw_alpha"] = jax.random.normal(k[1], (B, K, 2))
        out["raw_beta"] = jax.random.normal(k[2], (B, K, 2))
    else:
        out["mean"] = 0.2 * jax.random.normal(k[1], (B, K, 2))
        out["log_std"] = jnp.full((B, K, 2), -1.0)
    return out


@pytest.mark.parametrize("algo", ["atb-mappo", "pure-mappo"])
def test_mu_policy_sample_then_evaluate(algo):
    cfg = mappo.MAPPOConfig(algo=algo)

    @jax.jit
    def run(out_key, key):
        out = _mu_out(cfg.dist, out_key)
        s = heads.mu_policy(cfg, out, key)
        # Evaluating the stored raw action, as the PPO loss does.
        return s, heads.mu_policy(cfg, out, None, s.raw), actions.mu_action(cfg, s.raw)

    s, e, act = jax.device_get(run(jax.random.PRNGKey(0), jax.random.PRNGKey(1)))
    assoc, x = s.raw
    assert assoc.shape == (3, K) and x.shape == (3, K, 2) and s.logp.shape == (3, K)
    assert np.all((np.asarray(assoc) >= 0) & (np.asarray(assoc) <= M))
    # ... reproduces the sampling-time log-prob and entropy.
    np.testing.assert_allclose(e.logp, s.logp, rtol=1e-6)
    np.testing.assert_allclose(e.entropy, s.entropy, rtol=1e-6)
    for a in (act.rho, act.eta):
        assert np.all((np.asarray(a) >= 0) & (np.asarray(a) <= 1))
    np.testing.assert_array_equal(act.assoc, assoc)
    if cfg.dist == "beta":
        assert np.all((np.asarray(x) >= EPS) & (np.asarray(x) <= 1 - EPS))
        np.testing.assert_array_equal(act.rho, x[..., 0])
    else:  # Gaussian samples are clipped into the box for the environment only
        np.testing.assert_array_equal(act.rho, np.clip(x[..., 0], 0, 1))


@pytest.mark.parametrize("algo", ["atb-mappo", "pure-mappo"])
def test_mu_policy_masks_rho_eta_of_local_mus(algo):
    """A local MU's (rho, eta) have no effect (model notes item 13), so they are not in its
    log-prob: changing x of a local MU leaves logp unchanged, of an offloading MU changes
    it. The entropy is H(c) + (1 - pi(local)) H(x), that of the joint distribution."""
    cfg = mappo.MAPPOConfig(algo=algo)

    @jax.jit
    def compute(out_key):
        out = _mu_out(cfg.dist, out_key)
        assoc = jnp.array([[0, 1, 2, 0]] * 3)
        x = jnp.full((3, K, 2), 0.3)
        base = heads.mu_policy(cfg, out, None, (assoc, x))
        local = heads.mu_policy(cfg, out, None, (assoc, x.at[:, 0].set(0.9)))
        offl = heads.mu_policy(cfg, out, None, (assoc, x.at[:, 1].set(0.9)))
        cat = Categorical(out["logits"])
        p_local = jax.nn.softmax(out["logits"])[..., 0]
        h_x = jnp.sum(heads.continuous(out, cfg).entropy(), -1)
        return base, local, offl, cat.entropy() + (1 - p_local) * h_x

    base, local, offl, joint_entropy = jax.device_get(compute(jax.random.PRNGKey(0)))
    np.testing.assert_allclose(local.logp, base.logp, rtol=1e-6)
    assert np.all(np.abs(offl.logp[:, 1] - base.logp[:, 1]) > 1e-4)
    np.testing.assert_allclose(offl.logp[:, [0, 2, 3]], base.logp[:, [0, 2, 3]], rtol=1e-6)
    np.testing.assert_allclose(base.entropy, joint_entropy, rtol=1e-5)


def test_uav_policy_masks_unserved_shares():
    cfg = mappo.MAPPOConfig(algo="beta-mappo")
    served = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]], np.float32)

    @jax.jit
    def run(served, key, obs0_uav):
        k = jax.random.split(key, 3)
        out = {
            "logits": jnp.zeros((M, 0)),
            "raw_alpha": jax.random.normal(k[0], (M, 2 + K)),
            "raw_beta": jax.random.normal(k[1], (M, 2 + K)),
        }
        s = heads.uav_policy(cfg, out, served, k[2])
        # UAV 0 does not serve MU 1: that share has no effect and must not enter the
        # log-prob; MU 0's share does.
        same = heads.uav_policy(cfg, out, served, None, s.raw.at[0, 2 + 1].set(0.9))
        diff = heads.uav_policy(cfg, out, served, None, s.raw.at[0, 2 + 0].set(0.9))
        full = Beta.from_raw(out["raw_alpha"], out["raw_beta"]).entropy()
        return s, same, diff, full, actions.uav_action(cfg, s.raw, obs0_uav, PARAMS)

    s, same, diff, full, act = jax.device_get(run(served, jax.random.PRNGKey(2), _obs0().uav))
    np.testing.assert_allclose(same.logp, s.logp, rtol=1e-6)
    assert abs(float(diff.logp[0] - s.logp[0])) > 1e-4
    np.testing.assert_allclose(diff.logp[1], s.logp[1], rtol=1e-6)
    # The entropy counts the 2 acceleration dimensions and the |K_m| served shares.
    want = [full[0, [0, 1, 2, 4]].sum(), full[1, [0, 1, 3]].sum()]
    np.testing.assert_allclose(s.entropy, want, rtol=1e-5)
    assert np.all(np.abs(act.accel) <= PARAMS.a_max_mps2)
    np.testing.assert_array_equal(act.cpu, s.raw[:, 2:])


def test_velocity_command_by_hand():
    """uav_motion = "velocity": a Beta sample x maps to v* = -v_max + 2 v_max x, and the
    acceleration is (v* - v)/dt scaled to a_max = 5 (tiny: v_max = 20, dt = 1 s).
    UAV 0 at v = (5, 0) commands x = (0.65, 0.5) -> v* = (6, 0): a = (1, 0).
    UAV 1 at v = (0, 0) commands x = (1, 0.5) -> v* = (20, 0): a = (20, 0) -> (5, 0)."""
    cfg = mappo.MAPPOConfig(uav_motion="velocity")
    obs0 = _obs0().uav
    obs = obs0._replace(
        own=obs0.own._replace(velocity=np.array([[0.25, 0.0], [0.0, 0.0]], np.float32))
    )
    raw = np.concatenate([np.array([[0.65, 0.5], [1.0, 0.5]]), np.zeros((M, K))], -1)
    act = jax.jit(lambda raw, obs: actions.uav_action(cfg, raw, obs, PARAMS))(
        raw.astype(np.float32), obs
    )
    np.testing.assert_allclose(act.accel, [[1.0, 0.0], [5.0, 0.0]], rtol=1e-5, atol=1e-5)


def test_pure_mappo_initial_log_std_from_config():
    cfg = mappo.MAPPOConfig(algo="pure-mappo", gaussian_log_std=-1.0)
    nets = mappo.make_nets(cfg, PARAMS)
    obs = np.zeros((K, observations.obs_sizes(PARAMS)[0]), np.float32)
    w = jax.jit(nets.actor_mu.init)(jax.random.PRNGKey(1), obs)
    np.testing.assert_allclose(w["params"]["log_std"], cfg.gaussian_log_std)


# ----------------------------------------------------------------------------- trainer


@pytest.fixture(scope="module")
def trainer():
    return mappo.make_trainer(CFG, PARAMS)


@pytest.fixture(scope="module")
def trained(trainer):
    """Seed-0 run of N_UPDATES updates (the compiled update is shared by the tests below)."""
    update = jax.jit(trainer.update)
    runner0 = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    runner, history = runner0, []
    for _ in range(N_UPDATES):
        runner, m = update(runner)
        history.append({k: float(v) for k, v in jax.device_get(m).items()})
    return runner0, runner, history


def test_seeds_initialise_one_by_one_under_vmap(trainer, trained):
    """`common.seedwise_init` (the init of `make_train`) vmapped over keys initialises each
    seed as `trainer.init` does alone (to float32 rounding: the batched program may round
    the env state's arithmetic differently, tests/conftest.py). A batched init (plain
    `jax.vmap(trainer.init)`) deadlocks XLA:CPU in the orthogonal initialisers' batched QR,
    so this call never returned before the fix."""
    runner0 = trained[0]
    keys = np.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(7)])
    batched = jax.device_get(jax.jit(jax.vmap(common.seedwise_init(trainer)))(keys))
    first = jax.tree_util.tree_map(lambda x: x[0], batched)
    leaves0 = jax.tree_util.tree_leaves(runner0)
    for a, b in zip(jax.tree_util.tree_leaves(first), leaves0, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=0)
    leaves = jax.tree_util.tree_leaves(batched.weights)
    assert any(not np.allclose(x[0], x[1]) for x in leaves)  # the two seeds differ


def test_update_runs_and_counts(trained):
    runner0, runner, history = trained
    assert int(runner.update) == N_UPDATES
    assert len(history) == N_UPDATES
    for row in history:
        assert all(np.isfinite(v) for v in row.values()), row
    # Parameters moved; the value-norm statistics saw the returns.
    moved = jax.tree_util.tree_map(
        lambda a, b: float(np.max(np.abs(np.asarray(a) - np.asarray(b)))),
        runner0.weights,
        runner.weights,
    )
    assert all(v > 0 for v in jax.tree_util.tree_leaves(moved))
    assert float(runner.vnorm_mu.debias) > 0 and float(runner.vnorm_uav.debias) > 0


def test_ppo_epochs_lower_the_policy_loss_public_metrics(trained):
    """Each update optimises a fixed batch (its own rollout) for 5 epochs. At the first
    epoch the new policy is the behaviour policy, ratio = 1, and with normalised advantages
    the clipped surrogate -mean(min(r A, clip(r) A)) = -mean(A) = 0 exactly. The logged
    losses/policy_* are the mean over the epochs, so a negative value means the later
    epochs pushed the surrogate below its starting value on that batch."""
    _, _, history = trained
    for typ in ("mu", "uav"):
        pol = np.array([h[f"losses/policy_{typ}"] for h in history])
        assert pol.mean() < -1e-3, (typ, pol)
        assert (pol < 0).mean() >= 0.6, (typ, pol)


def test_ppo_loss_decreases_on_fixed_batch(trainer, trained):
    """The trainer's own loss and optimiser on one fixed batch: the initial runner's reset
    states of the 4 envs, actions sampled from the initial policy, random normalised
    advantages, value targets a noisy shift of the old values. 20 steps lower the total
    loss and both value losses, and the policy moves towards the positive-advantage
    actions (sum A * dlogp > 0), i.e. the PPO loss has the right sign, not only a minimum."""
    nets, cfg = trainer.nets, trainer.config
    losses = functools.partial(mappo.losses, cfg, trainer.params, nets, 0)  # no teacher
    runner = trained[0]  # before any update
    tx = mappo.optimizer(runner.hyper, eps=mappo.ADAM_EPS)
    B = CFG.num_envs
    v_mu_obs = jax.vmap(observations.mu_observation, in_axes=(0, None))
    v_uav_obs = jax.vmap(observations.uav_observation, in_axes=(0, 0, None))

    def logps(w, batch):
        out_mu = nets.actor_mu.apply(w["actor_mu"], *heads.mu_inputs(cfg, batch.mu_obs))
        mu = heads.mu_policy(cfg, out_mu, None, batch.mu_raw)
        out_uav = nets.actor_uav.apply(w["actor_uav"], *heads.uav_inputs(cfg, batch.uav_obs))
        uav = heads.uav_policy(cfg, out_uav, batch.uav_obs.mus.served, None, batch.uav_raw)
        return mu.logp, uav.logp

    @jax.jit
    def run(runner, key):
        w = runner.weights
        k = jax.random.split(key, 7)
        states = runner.env_state
        mu_obs = v_mu_obs(states, PARAMS)
        uav_lag = v_uav_obs(states, states.last_mu_action, PARAMS)
        out_mu = nets.actor_mu.apply(w["actor_mu"], *heads.mu_inputs(cfg, mu_obs))
        mu = heads.mu_policy(cfg, out_mu, k[1])
        uav_obs = v_uav_obs(states, actions.mu_action(cfg, mu.raw), PARAMS)
        out_uav = nets.actor_uav.apply(w["actor_uav"], *heads.uav_inputs(cfg, uav_obs))
        uav = heads.uav_policy(cfg, out_uav, uav_obs.mus.served, k[2])
        v_mu, v_uav = mappo.critic_values(nets, cfg, w, mu_obs, uav_lag, uav_obs)
        norm = lambda a: (a - a.mean()) / a.std()  # noqa: E731
        adv_mu, adv_uav = (
            norm(jax.random.normal(k[3], (B, K))),
            norm(jax.random.normal(k[4], (B, M))),
        )
        tgt_mu = v_mu + 0.5 * jax.random.normal(k[5], (B, K))
        tgt_uav = v_uav - 0.5 * jax.random.normal(k[6], (B, M))
        zeros = jnp.zeros(())
        batch = mappo.Transition(
            mu_obs, uav_lag, uav_obs, mu.raw, uav.raw, mu.logp, uav.logp, v_mu, v_uav,
            zeros, zeros, zeros, zeros, zeros, {},
        )  # fmt: skip
        args = (batch, adv_mu, adv_uav, tgt_mu, tgt_uav)

        def step(carry, _):
            w, opt = carry
            (loss, aux), g = jax.value_and_grad(losses, has_aux=True)(w, runner.hyper, *args)
            upd, opt = tx.update(g, opt, w)
            return (optax.apply_updates(w, upd), opt), (loss, aux)

        (w_new, _), (loss, aux) = jax.lax.scan(step, (w, runner.opt_state), None, 20)
        new_mu, new_uav = logps(w_new, batch)
        moved_mu = jnp.sum(adv_mu * (new_mu - batch.logp_mu))
        moved_uav = jnp.sum(adv_uav * (new_uav - batch.logp_uav))
        return loss, aux, moved_mu, moved_uav

    loss, aux, moved_mu, moved_uav = jax.device_get(run(runner, jax.random.PRNGKey(4)))
    # Step 0 is the behaviour policy: surrogate = -mean(A) = 0, ratio = 1 (KL 0, nothing clipped).
    assert abs(aux["losses/policy_mu"][0]) < 1e-5 and abs(aux["losses/policy_uav"][0]) < 1e-5
    assert abs(aux["diagnostics/approx_kl_mu"][0]) < 1e-6
    assert aux["diagnostics/clip_frac_uav"][0] == 0.0
    assert loss[-1] < loss[0] - 0.05, loss
    for typ in ("mu", "uav"):
        v = aux[f"losses/value_{typ}"]
        assert v[-1] < 0.9 * v[0], (typ, v)
        assert aux[f"losses/policy_{typ}"][-1] < -1e-3, aux[f"losses/policy_{typ}"]
        assert aux[f"diagnostics/approx_kl_{typ}"][-1] > 0  # the policy moved
    assert moved_mu > 0 and moved_uav > 0, (moved_mu, moved_uav)


def test_diagnostics_are_logged_and_in_range(trained):
    """Per agent type: approx-KL >= 0, clip fraction in [0, 1], explained variance <= 1,
    entropy, value loss and gradient norms, every update."""
    _, _, history = trained
    for row in history:
        for typ in ("mu", "uav"):
            assert row[f"diagnostics/approx_kl_{typ}"] >= -1e-6
            assert 0.0 <= row[f"diagnostics/clip_frac_{typ}"] <= 1.0
            assert row[f"diagnostics/explained_variance_{typ}"] <= 1.0
            assert row[f"diagnostics/grad_norm_actor_{typ}"] > 0
            assert row[f"diagnostics/grad_norm_critic_{typ}"] > 0
            assert f"losses/entropy_{typ}" in row and f"losses/value_{typ}" in row
    # The MU critic learns: explained variance rises from about 0 (untrained); measured
    # 0.12 over the last 5 updates. The paper's UAV reward (multiplicative penalties) stays
    # near 0 on this budget (docs/learning.md), so only its range is checked above.
    ev = np.array([h["diagnostics/explained_variance_mu"] for h in history])
    assert ev[-5:].mean() > max(ev[:3].mean() + 0.05, 0.05), ev


def test_rollout_truncation_bootstraps_from_the_final_state(trainer, trained):
    """tiny has 20-slot episodes and CFG rolls out 20 slots from a fresh reset, so every
    env's episode ends in the last slot (done = 1 there only). Its bootstrap values are
    the critics' on the state the episode ended in, computed only in that slot (zero
    elsewhere), and they are not the values of the reset states that follow (which the
    old code used through the auto-reset)."""
    runner = trained[0]
    traj, env_state, _stats, (_, _, _k_last) = jax.jit(trainer.rollout)(runner)
    done = np.asarray(traj.done)
    np.testing.assert_array_equal(done[:-1], 0.0)
    np.testing.assert_array_equal(done[-1], 1.0)
    for typ in ("mu", "uav"):
        boot = np.asarray(getattr(traj, f"boot_{typ}"))
        np.testing.assert_array_equal(boot[:-1], 0.0)
        assert np.all(boot[-1] != 0.0)
    np.testing.assert_array_equal(np.asarray(env_state.t), 0)  # auto-reset happened
    # The reset states' MU values differ from the bootstrap (a different state).
    nets, cfg = trainer.nets, trainer.config

    @jax.jit
    def reset_values(weights, env_state):  # one program, not op by op
        mu_obs = jax.vmap(observations.mu_observation, in_axes=(0, None))(env_state, PARAMS)
        lag = jax.vmap(observations.uav_observation, in_axes=(0, 0, None))(
            env_state, env_state.last_mu_action, PARAMS
        )
        return mappo.critic_values(nets, cfg, weights, mu_obs, lag, lag)[0]

    v_reset = reset_values(runner.weights, env_state)
    assert not np.allclose(np.asarray(v_reset), np.asarray(traj.boot_mu[-1]))
    # One finished episode per env: its return is the sum of the per-slot mean rewards.
    _new, m = jax.jit(trainer.update)(runner)
    want = float(np.mean(np.sum(np.mean(np.asarray(traj.reward_mu), -1), 0)))
    assert float(m["charts/episode_return_mu"]) == pytest.approx(want, rel=1e-5)
    assert float(m["charts/episodes"]) == CFG.num_envs


# ----------------------------------------------------------------------------- learning


@pytest.fixture(scope="module")
def random_baseline():
    summary, _ = evaluation.evaluate(heuristics.get("random"), PARAMS, EVAL_EPISODES, EVAL_SPLIT)
    return summary


def test_learning_beats_random_policy(trained, random_baseline):
    """30 updates (2400 env steps) of ATB-MAPPO on the tiny scenario vs uniformly random
    actions on the same 8 evaluation episodes. Observed with this config, seeds 0-5:
    random 2.47 weighted energy per slot, greedy trained policy 0.36-0.44 (ratio
    0.15-0.18); MU reward per slot -0.83 vs -0.17..-0.20; training-rollout objective,
    last 5 / first 5 updates, 0.19-0.23. Mostly the MUs learn to offload (MU energy
    1.7 -> ~0.2 J per slot). The asserted margins leave about 2x headroom."""
    _, runner, history = trained
    trained_summary, _ = evaluation.evaluate(
        mappo.deterministic_policy(CFG, PARAMS, runner.weights), PARAMS, EVAL_EPISODES, EVAL_SPLIT
    )
    rand = random_baseline["weighted_energy_per_slot"]
    ours = trained_summary["weighted_energy_per_slot"]
    print(f"\nweighted energy per slot: random {rand:.3f}, atb-mappo greedy {ours:.3f}")
    assert ours < 0.35 * rand, (ours, rand)
    assert trained_summary["mu_reward_per_slot"] > random_baseline["mu_reward_per_slot"] + 0.4
    # The stochastic training policy improves too (first vs last 5 updates).
    obj = np.array([h["env/objective"] for h in history])
    assert obj[-5:].mean() < 0.4 * obj[:5].mean(), obj


def test_trainer_config_is_frozen():
    # The trainer's static config must be hashable/immutable (it is closed over by jit).
    with pytest.raises(dataclasses.FrozenInstanceError):
        CFG.epochs = 3  # type: ignore[misc]


def test_sampling_policy_draws_from_the_actor_distributions(trained):
    """The sampled policy's actions stay in bounds, vary with the key, and average to the
    deterministic policy's Beta mean; its association frequencies follow the softmax."""
    _, runner, _ = trained
    nets = mappo.make_nets(CFG, PARAMS)

    @jax.jit
    def compute(weights, seeds):
        _, state = env.reset(jax.random.PRNGKey(seeds[0]), PARAMS)
        pol = mappo.sampling_policy(CFG, PARAMS, weights)
        keys = jax.random.split(jax.random.PRNGKey(seeds[1]), 4000)
        mu = jax.vmap(lambda k: pol.mu(k, state, PARAMS))(keys)
        uav = jax.vmap(lambda k: pol.uav(k, state, mdp.idle_mu_action(PARAMS), PARAMS))(keys[:50])
        out = nets.actor_mu.apply(
            weights["actor_mu"], observations.flat(observations.mu_observation(state, PARAMS))
        )
        beta_mean = heads.continuous(out, CFG).mean()
        freq = jax.nn.one_hot(mu.assoc, PARAMS.num_uavs + 1).mean(0)
        return mu, uav, beta_mean, freq, jax.nn.softmax(out["logits"])

    mu, uav, beta_mean, freq, softmax = jax.device_get(compute(runner.weights, np.array([3, 4])))
    assert (mu.rho >= 0).all() and (mu.rho <= 1).all() and (mu.eta >= 0).all()
    assert float(np.std(mu.rho[:, 0])) > 1e-3
    np.testing.assert_allclose(mu.rho.mean(0), beta_mean[:, 0], atol=0.02)
    np.testing.assert_allclose(freq, softmax, atol=0.03)
    assert (np.abs(uav.accel) <= PARAMS.a_max_mps2 + 1e-6).all()


def test_sequential_association_against_a_loop_over_mus():
    """assoc = "sequential": MU k chooses after MUs 0..k-1 and sees what they committed
    (association.committed_load). Reference: a Python loop that runs the whole actor once per MU on
    the loads of the choices made so far and keeps MU k's output. The scan's deterministic
    choice must equal the loop's, and the log-prob of a sequential sample, evaluated for
    all MUs at once (teacher-forced, as the PPO loss does), must equal each MU's log-prob
    under the loads it saw, so the first PPO ratio is exactly 1."""
    params = PARAMS.replace(obs_relative=True, obs_load=True)
    cfg = mappo.MAPPOConfig(arch="structured", assoc="sequential", beta_param="mean")
    nets = mappo.make_nets(cfg, params)

    @jax.jit
    def prepare():  # 6 reset states' MU observations and an initialised actor (one program)
        states = jax.vmap(lambda k: env.reset(k, params)[1])(
            jax.random.split(jax.random.PRNGKey(3), 6)
        )
        obs = jax.vmap(observations.mu_observation, in_axes=(0, None))(states, params)
        w = nets.actor_mu.init(jax.random.PRNGKey(4), *observations.mu_parts(obs))
        # Scale the (small-initialised) scores up and the loads' layer too, so that the
        # loads visibly change the choices.
        w = {"params": dict(w["params"])}
        for name, f in (("score", 300.0), ("local", 300.0), ("load_in", 10.0)):
            w["params"][name] = jax.tree_util.tree_map(lambda x, f=f: f * x, w["params"][name])
        return obs, w, association.edge_work(obs.task, params)

    obs, w, work = prepare()

    @jax.jit
    def at_loads(assoc, x):  # the full actor under the loads of (assoc, x)
        load = association.committed_load(assoc, x[..., 0], work, params)
        return nets.actor_mu.apply(w, *observations.mu_parts(obs), load)

    assoc, x = jax.jit(lambda: association.sequential_choice(cfg, nets, w, obs, params, None))()

    @jax.jit
    def loop_choice():  # the reference: the Python loop over MUs (unrolled in one program)
        ref_a, ref_x = jnp.zeros_like(assoc), jnp.zeros_like(x)
        for k in range(K):
            out = at_loads(ref_a, ref_x)
            a_k = jnp.argmax(out["logits"][:, k], axis=-1)
            chosen = heads.at_choice({key: v[:, k] for key, v in out.items()}, a_k)
            ref_a = ref_a.at[:, k].set(a_k)
            ref_x = ref_x.at[:, k].set(heads.continuous(chosen, cfg).mean())
        return ref_a, ref_x

    ref_a, ref_x = loop_choice()
    np.testing.assert_array_equal(assoc, ref_a)
    np.testing.assert_allclose(x, ref_x, rtol=1e-4, atol=1e-5)
    # Someone sees a non-zero load, and it changes what some MU would have chosen alone.
    alone = jax.jit(lambda x: jnp.argmax(at_loads(jnp.zeros_like(assoc), x)["logits"], axis=-1))(x)
    assert np.any(np.asarray(alone) != np.asarray(assoc))

    s = jax.jit(lambda key: association.mu_sample(cfg, nets, w, obs, params, key))(
        jax.random.PRNGKey(5)
    )

    @jax.jit
    def loop_logp(raw):
        loop = []
        a_s, x_s = raw
        for k in range(K):  # MU k's log-prob with only the choices before it committed
            before = jnp.arange(K) < k
            out = at_loads(jnp.where(before, a_s, 0), jnp.where(before[:, None], x_s, 0.0))
            loop.append(heads.mu_policy(cfg, out, None, raw).logp[:, k])
        return jnp.stack(loop, -1)

    np.testing.assert_allclose(s.logp, loop_logp(s.raw), rtol=1e-5, atol=1e-5)


def test_deterministic_mode_acts_on_the_heads_m():
    """deterministic = "mode" with beta_param = "mean": an MU's deterministic (rho, eta) is
    m = sigmoid(raw_mean) of its most likely UAV's head, the Beta's mode; "mean" gives the
    Beta mean (1 + m k)/(2 + k) instead, which differs unless the concentration is large,
    and "median" Kerman's (alpha - 1/3)/(alpha + beta - 2/3) of the same head."""
    params = PARAMS.replace(obs_relative=True, obs_load=True)
    base = mappo.MAPPOConfig(arch="structured", beta_param="mean")
    nets = mappo.make_nets(base, params)
    modes = ("mode", "mean", "median")

    @jax.jit
    def compute(seeds):
        state = env.reset(jax.random.PRNGKey(seeds[0]), params)[1]
        obs = observations.mu_observation(state, params)
        w = nets.actor_mu.init(jax.random.PRNGKey(seeds[1]), *observations.mu_parts(obs))
        w = jax.tree_util.tree_map(lambda x: 6.0 * x, w)  # off the near-uniform initial heads
        out = nets.actor_mu.apply(w, *observations.mu_parts(obs))
        assoc = jnp.argmax(out["logits"], axis=-1)
        chosen = heads.at_choice(out, assoc)
        key = jax.random.PRNGKey(seeds[2])
        acts = {
            det: mappo.deterministic_policy(
                dataclasses.replace(base, deterministic=det), params, {"actor_mu": w}
            ).mu(key, state, params)
            for det in modes
        }
        d = heads.continuous(chosen, base)
        return acts, assoc, jax.nn.sigmoid(chosen["raw_alpha"]), d, d.mean()

    acts, assoc, m, d, d_mean = jax.device_get(compute(np.array([3, 4, 0])))
    a, b = np.asarray(d.alpha, np.float64), np.asarray(d.beta, np.float64)
    kerman = (a - 1 / 3) / (a + b - 2 / 3)  # the median's closed form, by hand
    for det, want in zip(modes, (m, d_mean, kerman), strict=True):
        act = acts[det]
        np.testing.assert_array_equal(act.assoc, assoc)
        np.testing.assert_allclose(np.stack([act.rho, act.eta], -1), want, rtol=1e-5)
    assert float(np.max(np.abs(m - d_mean))) > 1e-2
    assert float(np.max(np.abs(kerman - m))) > 1e-3  # three different points
    with pytest.raises(ValueError, match=r"deterministic = 'max'; allowed: mean, mode, median"):
        mappo.MAPPOConfig(deterministic="max")


def test_no_compression_drops_eta_from_the_action_the_log_prob_and_the_entropy():
    """`compress = False`: the env gets eta = 0 whatever the actor's second output, and
    log pi = log pi(c) + [c > 0] log Beta(rho), H = H(c) + (1 - pi(local)) H(Beta(rho)),
    worked from the distributions themselves; with compression eta counts."""
    off = mappo.MAPPOConfig(beta_param="mean", compress=False)
    on = dataclasses.replace(off, compress=True)
    assoc = np.array([1, 2, 1, 0])
    x1 = np.array([[0.3, 0.2], [0.9, 0.6], [0.5, 0.1], [0.4, 0.8]], np.float32)
    x2 = x1.copy()
    x2[:, 1] = [0.7, 0.05, 0.95, 0.3]

    @jax.jit
    def compute(key, assoc, x1, x2):
        k1, k2, k3 = jax.random.split(key, 3)
        out = {
            "logits": jax.random.normal(k1, (4, 3)),
            "raw_alpha": jax.random.normal(k2, (4, 2)),
            "raw_beta": jax.random.normal(k3, (4, 2)),
        }
        rho = Beta.from_mean(out["raw_alpha"][:, 0], out["raw_beta"][:, 0])
        return {
            "logits": out["logits"],
            "a": heads.mu_policy(off, out, None, (assoc, x1)),
            "b": heads.mu_policy(off, out, None, (assoc, x2)),
            "on_logp1": heads.mu_policy(on, out, None, (assoc, x1)).logp,
            "on_logp2": heads.mu_policy(on, out, None, (assoc, x2)).logp,
            "rho_logp": rho.log_prob(x1[:, 0]),
            "rho_entropy": rho.entropy(),
            "act_off": actions.mu_action(off, (assoc, x1)),
            "act_on": actions.mu_action(on, (assoc, x1)),
        }

    r = jax.device_get(compute(jax.random.PRNGKey(3), assoc, x1, x2))
    a = r["a"]
    np.testing.assert_allclose(a.logp, r["b"].logp, rtol=1e-6)
    assert not np.allclose(r["on_logp1"], r["on_logp2"])
    logits = r["logits"]
    log_c = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    p = np.exp(log_c)
    want = log_c[np.arange(4), assoc] + (assoc > 0) * r["rho_logp"]
    np.testing.assert_allclose(a.logp, want, rtol=1e-5)
    h = -(p * log_c).sum(-1) + (1 - p[:, 0]) * r["rho_entropy"]
    np.testing.assert_allclose(a.entropy, h, rtol=1e-5)
    act = r["act_off"]
    assert np.all(act.eta == 0) and np.allclose(act.rho, x1[:, 0])
    np.testing.assert_allclose(r["act_on"].eta, x1[:, 1])
    with pytest.raises(ValueError, match=r"compress = 'no'; allowed: True or False"):
        mappo.MAPPOConfig(compress="no")


def _per_choice_outputs(key: jax.Array, gates: int) -> dict:
    """Random per-choice MU head outputs for 4 MUs and 2 UAVs, with `gates` eta logits."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    return {
        "logits": jax.random.normal(k1, (4, 3)),
        "raw_alpha": jax.random.normal(k2, (4, 3, 2)),
        "raw_beta": jax.random.normal(k3, (4, 3, 2)),
        "gate": 2.0 * jax.random.normal(k4, (4, 3, gates)),
    }


def test_gated_compression_head_log_prob_entropy_and_labels_by_hand():
    """`compress_head = "gated"` (per-choice head, 2 UAVs): for the chosen UAV's
    q = sigmoid(gate), log pi = log pi(c) + [c > 0] (log Beta(rho) + log(1 - q) if eta = 0,
    log q + log Beta(eta) otherwise); H = H(c) + sum_{c > 0} pi(c) (H(rho_c) + H_b(q_c) +
    q_c H(eta_c)), worked from the distributions themselves. The teacher's eta = 0 stays 0
    as a label, and the deterministic eta is 0 where q_c < 1/2."""
    cfg = mappo.MAPPOConfig(beta_param="mean", compress_head="gated")
    assoc = np.array([1, 2, 1, 0])
    x = np.array([[0.3, 0.0], [0.9, 0.6], [0.5, 0.0], [0.4, 0.8]], np.float32)

    @jax.jit
    def compute(key):
        out = _per_choice_outputs(key, 1)
        beta = Beta.from_mean(out["raw_alpha"], out["raw_beta"])  # [4, 3, 2]
        return (
            out,
            beta.log_prob(jnp.broadcast_to(x[:, None], (4, 3, 2))),
            beta.entropy(),
            {
                "policy": heads.mu_policy(cfg, out, None, (jnp.asarray(assoc), jnp.asarray(x))),
                "point": heads.point(heads.mu_continuous(heads.at_choice(out, assoc), cfg), cfg),
            },
        )

    out, lp, ent, r = jax.device_get(compute(jax.random.PRNGKey(5)))
    logits, gate = out["logits"], out["gate"][..., 0]
    log_c = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    q = 1 / (1 + np.exp(-gate))  # [4, 3]
    i = np.arange(4)
    eta_term = np.where(x[:, 1] == 0, np.log1p(-q[i, assoc]), np.log(q[i, assoc]) + lp[i, assoc, 1])
    want = log_c[i, assoc] + (assoc > 0) * (lp[i, assoc, 0] + eta_term)
    np.testing.assert_allclose(r["policy"].logp, want, rtol=1e-5, atol=1e-5)
    h_b = -(q * np.log(q) + (1 - q) * np.log1p(-q))
    h_choice = ent[..., 0] + h_b + q * ent[..., 1]  # [4, 3]
    p = np.exp(log_c)
    h = -(p * log_c).sum(-1) + (p[:, 1:] * h_choice[:, 1:]).sum(-1)
    np.testing.assert_allclose(r["policy"].entropy, h, rtol=1e-5, atol=1e-5)
    assert np.all((r["point"][:, 1] == 0) == (q[i, assoc] < 0.5))
    label = np.asarray(kickstart.teacher_x(cfg, jnp.asarray([0.5, 1.0]), jnp.asarray([0.0, 0.25])))
    np.testing.assert_allclose(label, [[0.5, 0.0], [1 - kickstart.BC_EPS, 0.25]])
    beta_label = kickstart.teacher_x(mappo.MAPPOConfig(), jnp.asarray([0.5]), jnp.asarray([0.0]))
    assert float(beta_label[0, 1]) == pytest.approx(kickstart.BC_EPS)  # inside (0, 1) for a Beta
    with pytest.raises(ValueError, match=r"compress_head = 'gated' needs compress = True"):
        mappo.MAPPOConfig(compress_head="gated", compress=False)
    with pytest.raises(ValueError, match=r"compress_head = 'mixture'; allowed: beta, gated, lev"):
        mappo.MAPPOConfig(compress_head="mixture")


def test_levels_compression_head_log_prob_entropy_labels_and_nets_by_hand():
    """`compress_head = "levels"` (per-choice head, 2 UAVs): with p_c the softmax of the
    chosen UAV's ETA_LEVELS logits, log pi = log pi(c) + [c > 0] (log Beta(rho) +
    log p_c(eta)); H = H(c) + sum_{c > 0} pi(c) (H(rho_c) + H(p_c)). Energy-min's eta
    labels are its grid values themselves, and the nets give ETA_LEVELS logits per choice."""
    from uav_iscc.algos import heuristics

    assert len(heuristics.ETA_GRID) == mappo_config.ETA_LEVELS
    assert np.allclose(np.linspace(0, 1, mappo_config.ETA_LEVELS), heuristics.ETA_GRID)
    cfg = mappo.MAPPOConfig(beta_param="mean", compress_head="levels")
    L = mappo_config.ETA_LEVELS
    assoc = np.array([1, 2, 1, 0])
    x = np.array([[0.3, 0.0], [0.9, 0.75], [0.5, 1.0], [0.4, 0.25]], np.float32)

    @jax.jit
    def compute(key):
        out = _per_choice_outputs(key, L)
        beta = Beta.from_mean(out["raw_alpha"], out["raw_beta"])
        return (
            out,
            beta.log_prob(jnp.broadcast_to(x[:, None], (4, 3, 2))),
            beta.entropy(),
            heads.mu_policy(cfg, out, None, (jnp.asarray(assoc), jnp.asarray(x))),
        )

    out, lp, ent, pol = jax.device_get(compute(jax.random.PRNGKey(6)))
    log_c = out["logits"] - np.log(np.exp(out["logits"]).sum(-1, keepdims=True))
    log_e = out["gate"] - np.log(np.exp(out["gate"]).sum(-1, keepdims=True))  # [4, 3, L]
    i = np.arange(4)
    level = np.rint(x[:, 1] * (L - 1)).astype(int)
    want = log_c[i, assoc] + (assoc > 0) * (lp[i, assoc, 0] + log_e[i, assoc, level])
    np.testing.assert_allclose(pol.logp, want, rtol=1e-5, atol=1e-5)
    h_e = -(np.exp(log_e) * log_e).sum(-1)  # [4, 3]
    p = np.exp(log_c)
    h = -(p * log_c).sum(-1) + (p[:, 1:] * (ent[..., 0] + h_e)[:, 1:]).sum(-1)
    np.testing.assert_allclose(pol.entropy, h, rtol=1e-5, atol=1e-5)
    label = np.asarray(kickstart.teacher_x(cfg, jnp.asarray([0.5, 1.0]), jnp.asarray([0.0, 1.0])))
    np.testing.assert_allclose(label, [[0.5, 0.0], [1 - kickstart.BC_EPS, 1.0]])
    for arch in ("structured", "paper"):
        c = mappo.MAPPOConfig(arch=arch, compress_head="levels")
        nets = mappo.make_nets(c, PARAMS)
        obs, _ = env.reset(jax.random.PRNGKey(0), PARAMS)
        w = nets.actor_mu.init(jax.random.PRNGKey(1), *heads.mu_inputs(c, obs.mu))
        got = nets.actor_mu.apply(w, *heads.mu_inputs(c, obs.mu))["gate"]
        assert got.shape[-1] == L
    with pytest.raises(ValueError, match=r"compress_head = 'levels' needs compress = True"):
        mappo.MAPPOConfig(compress_head="levels", compress=False)
