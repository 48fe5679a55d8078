"""MAPPO trainer (algos/mappo.py): GAE, ValueNorm, policy heads, PPO loss, learning.

Compiling one trainer update takes tens of seconds on CPU, so every test that trains uses
the one module-scoped trainer `CFG` below (same shapes, compiled once).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from uav_iscc import env, evaluation, scenarios
from uav_iscc.agents.distributions import EPS, Beta
from uav_iscc.algos import heuristics, mappo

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
EVAL_EPISODES, EVAL_SEED = 8, 1000


# ----------------------------------------------------------------------------- GAE


def test_gae_hand_computed():
    """T = 3, gamma = 0.9, lambda = 0.8, the episode ends after slot 1.

    delta_t = r_t + gamma V_{t+1} (1 - d_t) - V_t,  A_t = delta_t + gamma lambda (1 - d_t) A_{t+1}
      t = 2: delta = 3 + 0.9 * 2.0 - 1.5 = 3.3            A_2 = 3.3
      t = 1: done, delta = 2 - 1.0 = 1.0                   A_1 = 1.0 (A_2 not carried over)
      t = 0: delta = 1 + 0.9 * 1.0 - 0.5 = 1.4             A_0 = 1.4 + 0.72 * 1.0 = 2.12
    returns = A + V = [2.62, 2.0, 4.8]
    """
    r = jnp.array([1.0, 2.0, 3.0])
    v = jnp.array([0.5, 1.0, 1.5])
    d = jnp.array([0.0, 1.0, 0.0])
    adv, ret = mappo.gae(r, v, d, jnp.array(2.0), 0.9, 0.8)
    np.testing.assert_allclose(adv, [2.12, 1.0, 3.3], rtol=1e-6)
    np.testing.assert_allclose(ret, [2.62, 2.0, 4.8], rtol=1e-6)


def _gae_loop(r, v, d, last, gamma, lam):
    T = len(r)
    adv = np.zeros_like(r)
    nxt_adv, nxt_v = np.zeros_like(last), last
    for t in reversed(range(T)):
        nonterm = 1.0 - d[t]
        delta = r[t] + gamma * nxt_v * nonterm - v[t]
        adv[t] = delta + gamma * lam * nonterm * nxt_adv
        nxt_adv, nxt_v = adv[t], v[t]
    return adv, adv + v


def test_gae_matches_python_loop():
    rng = np.random.default_rng(0)
    T, N, A = 17, 3, 4  # time, envs, agents
    r = rng.normal(size=(T, N, A)).astype(np.float32)
    v = rng.normal(size=(T, N, A)).astype(np.float32)
    d = np.broadcast_to((rng.uniform(size=(T, N, 1)) < 0.2).astype(np.float32), (T, N, A))
    last = rng.normal(size=(N, A)).astype(np.float32)
    for gamma, lam in ((0.98, 0.95), (0.5, 1.0), (1.0, 0.0)):
        adv, ret = mappo.gae(jnp.asarray(r), jnp.asarray(v), jnp.asarray(d), last, gamma, lam)
        want_adv, want_ret = _gae_loop(r, v, d, last, gamma, lam)
        np.testing.assert_allclose(adv, want_adv, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(ret, want_ret, rtol=1e-5, atol=1e-5)
    # lambda = 0 is the one-step TD error; gamma = lambda = 1 without dones is the MC return.
    adv0, _ = mappo.gae(jnp.asarray(r), jnp.asarray(v), 0 * jnp.asarray(d), last, 0.9, 0.0)
    td = r + 0.9 * np.concatenate([v[1:], last[None]]) - v
    np.testing.assert_allclose(adv0, td, rtol=1e-5, atol=1e-5)
    _, ret1 = mappo.gae(jnp.asarray(r), jnp.asarray(v), 0 * jnp.asarray(d), last, 1.0, 1.0)
    mc = np.cumsum(r[::-1], axis=0)[::-1] + last
    np.testing.assert_allclose(ret1, mc, rtol=1e-4, atol=1e-4)


# ----------------------------------------------------------------------------- ValueNorm


def test_value_norm_one_update_is_debiased():
    x = jnp.array([1.0, 2.0, 3.0, 10.0])
    vn = mappo.ValueNorm.init().update(x)  # default beta = 0.99999: debiasing is essential
    mu, sd = vn.stats()
    np.testing.assert_allclose(mu, np.mean(x), rtol=1e-3)
    np.testing.assert_allclose(sd, np.std(x), rtol=1e-3)
    y = jnp.linspace(-20.0, 20.0, 9)
    np.testing.assert_allclose(vn.denormalize(vn.normalize(y)), y, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(vn.normalize(x).mean(), 0.0, atol=1e-3)
    np.testing.assert_allclose(vn.normalize(x).std(), 1.0, rtol=1e-3)


def test_value_norm_converges_to_data_statistics():
    rng = np.random.default_rng(1)
    batches = rng.normal(3.0, 2.0, size=(300, 64)).astype(np.float32)
    vn = mappo.ValueNorm.init()
    upd = jax.jit(lambda vn, x: vn.update(x, beta=0.999))
    for b in batches:
        vn = upd(vn, jnp.asarray(b))
    mu, sd = vn.stats()
    # beta close to 1: nearly uniform weights over the 300 batches.
    np.testing.assert_allclose(mu, batches.mean(), atol=0.05)
    np.testing.assert_allclose(sd, batches.std(), rtol=0.03)
    # A constant return has its variance floored (1e-2) instead of dividing by zero.
    const = mappo.ValueNorm.init().update(jnp.full(8, 5.0))
    mu, sd = const.stats()
    np.testing.assert_allclose([mu, sd], [5.0, 0.1], rtol=1e-4)
    assert np.all(np.isfinite(const.normalize(jnp.array([4.0, 5.0, 6.0]))))
    # Before any update the stats are (0, 0.1): finite.
    assert np.all(np.isfinite(mappo.ValueNorm.init().stats()))


# ----------------------------------------------------------------------------- config, heads


def test_config_validation_and_num_updates():
    with pytest.raises(ValueError, match="algo"):
        mappo.MAPPOConfig(algo="ppo")
    with pytest.raises(ValueError, match="num_minibatches"):
        mappo.MAPPOConfig(num_envs=3, rollout_steps=5, num_minibatches=2)
    with pytest.raises(ValueError, match="epochs"):
        mappo.MAPPOConfig(epochs=0)
    with pytest.raises(ValueError, match="gamma"):
        mappo.MAPPOConfig(gamma=1.5)
    assert CFG.num_updates == N_UPDATES
    assert mappo.MAPPOConfig(num_envs=2, rollout_steps=20, total_steps=10).num_updates == 1
    assert mappo.MAPPOConfig(algo="pure-mappo").dist == "gaussian"
    assert mappo.MAPPOConfig(algo="beta-mappo").dist == "beta"


def _mu_out(dist: str, B: int = 3):
    k = jax.random.split(jax.random.PRNGKey(0), 3)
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
    def run(out, key):
        s = mappo.mu_policy(cfg, out, key)
        # Evaluating the stored raw action, as the PPO loss does.
        return s, mappo.mu_policy(cfg, out, None, s.raw), mappo.mu_action(cfg, s.raw)

    s, e, act = run(_mu_out(cfg.dist), jax.random.PRNGKey(1))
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


def test_uav_policy_masks_unserved_shares():
    cfg = mappo.MAPPOConfig(algo="beta-mappo")
    k = jax.random.split(jax.random.PRNGKey(2), 3)
    out = {
        "logits": jnp.zeros((M, 0)),
        "raw_alpha": jax.random.normal(k[0], (M, 2 + K)),
        "raw_beta": jax.random.normal(k[1], (M, 2 + K)),
    }
    served = jnp.array([[1.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0]])

    @jax.jit
    def run(out, served, key):
        s = mappo.uav_policy(cfg, out, served, key)
        # UAV 0 does not serve MU 1: that share has no effect and must not enter the
        # log-prob; MU 0's share does.
        same = mappo.uav_policy(cfg, out, served, None, s.raw.at[0, 2 + 1].set(0.9))
        diff = mappo.uav_policy(cfg, out, served, None, s.raw.at[0, 2 + 0].set(0.9))
        full = Beta.from_raw(out["raw_alpha"], out["raw_beta"]).entropy()
        return s, same, diff, full, mappo.uav_action(cfg, s.raw, PARAMS)

    s, same, diff, full, act = run(out, served, k[2])
    np.testing.assert_allclose(same.logp, s.logp, rtol=1e-6)
    assert abs(float(diff.logp[0] - s.logp[0])) > 1e-4
    np.testing.assert_allclose(diff.logp[1], s.logp[1], rtol=1e-6)
    # The entropy counts the 2 acceleration dimensions and the |K_m| served shares.
    want = [full[0, [0, 1, 2, 4]].sum(), full[1, [0, 1, 3]].sum()]
    np.testing.assert_allclose(s.entropy, want, rtol=1e-5)
    assert np.all(np.abs(np.asarray(act.accel)) <= PARAMS.a_max_mps2)
    np.testing.assert_array_equal(act.cpu, s.raw[:, 2:])


def test_served_mask_matches_association():
    mu = env.MUAction(jnp.array([0, 1, 2, 1]), jnp.full(K, 0.5), jnp.full(K, 0.5))

    @jax.jit
    def run(key):
        _, state = env.reset(key, PARAMS)
        return mappo.served_mask(env.uav_observation(state, mu, PARAMS), PARAMS)

    served = run(jax.random.PRNGKey(0))
    np.testing.assert_array_equal(served, env.membership(*env.association(mu, PARAMS), PARAMS))
    np.testing.assert_array_equal(served, [[0, 1, 0, 1], [0, 0, 1, 0]])


def test_pure_mappo_initial_log_std_from_config():
    cfg = mappo.MAPPOConfig(algo="pure-mappo", gaussian_log_std=-1.0)
    nets = mappo.make_nets(cfg, PARAMS)
    obs = jnp.zeros((K, env.mu_obs_size(PARAMS)))
    p = nets.actor_mu.init(jax.random.PRNGKey(1), obs)
    np.testing.assert_allclose(p["params"]["log_std"], cfg.gaussian_log_std)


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


def test_update_runs_and_counts(trained):
    runner0, runner, history = trained
    assert int(runner.update) == N_UPDATES
    assert len(history) == N_UPDATES
    for row in history:
        assert all(np.isfinite(v) for v in row.values()), row
    # Parameters moved; the value-norm statistics saw the returns.
    moved = jax.tree_util.tree_map(
        lambda a, b: float(jnp.max(jnp.abs(a - b))), runner0.params, runner.params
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


def _closure(fn, name):
    """A variable of make_trainer's closure (the loss function is not exported)."""
    cells = dict(zip(fn.__code__.co_freevars, fn.__closure__ or (), strict=True))
    if name not in cells:
        pytest.fail(f"make_trainer's update no longer closes over {name!r}; update this test")
    return cells[name].cell_contents


def test_ppo_loss_decreases_on_fixed_batch(trainer, trained):
    """The trainer's own loss and optimiser on one fixed batch: the initial runner's reset
    states of the 4 envs, actions sampled from the initial policy, random normalised
    advantages, value targets a noisy shift of the old values. 20 steps lower the total
    loss and both value losses, and the policy moves towards the positive-advantage
    actions (sum A * dlogp > 0), i.e. the PPO loss has the right sign, not only a minimum."""
    losses = _closure(trainer.update, "losses")
    tx = _closure(trainer.update, "tx")
    nets, cfg = trainer.nets, trainer.config
    runner = trained[0]  # before any update
    B = CFG.num_envs
    v_mu_obs = jax.vmap(env.mu_observation, in_axes=(0, None))
    v_uav_obs = jax.vmap(env.uav_observation, in_axes=(0, 0, None))

    def logps(p, batch):
        mu = mappo.mu_policy(
            cfg, nets.actor_mu.apply(p["actor_mu"], batch.mu_obs), None, batch.mu_raw
        )
        served = mappo.served_mask(batch.uav_obs, PARAMS)
        uav = mappo.uav_policy(
            cfg, nets.actor_uav.apply(p["actor_uav"], batch.uav_obs), served, None, batch.uav_raw
        )
        return mu.logp, uav.logp

    @jax.jit
    def run(runner, key):
        p = runner.params
        k = jax.random.split(key, 7)
        states = runner.env_state
        mu_obs = v_mu_obs(states, PARAMS)
        uav_lag = v_uav_obs(states, states.last_mu_action, PARAMS)
        mu = mappo.mu_policy(cfg, nets.actor_mu.apply(p["actor_mu"], mu_obs), k[1])
        uav_obs = v_uav_obs(states, mappo.mu_action(cfg, mu.raw), PARAMS)
        served = mappo.served_mask(uav_obs, PARAMS)
        uav = mappo.uav_policy(cfg, nets.actor_uav.apply(p["actor_uav"], uav_obs), served, k[2])
        v_mu, v_uav = mappo.critic_values(nets, cfg, p, mu_obs, uav_lag, uav_obs)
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
            zeros, zeros, zeros, {},
        )  # fmt: skip
        args = (batch, adv_mu, adv_uav, tgt_mu, tgt_uav)

        def step(carry, _):
            p, opt = carry
            (loss, aux), g = jax.value_and_grad(losses, has_aux=True)(p, *args)
            upd, opt = tx.update(g, opt, p)
            return (optax.apply_updates(p, upd), opt), (loss, aux)

        (p_new, _), (loss, aux) = jax.lax.scan(step, (p, runner.opt_state), None, 20)
        new_mu, new_uav = logps(p_new, batch)
        moved_mu = jnp.sum(adv_mu * (new_mu - batch.logp_mu))
        moved_uav = jnp.sum(adv_uav * (new_uav - batch.logp_uav))
        return loss, aux, moved_mu, moved_uav

    loss, aux, moved_mu, moved_uav = jax.device_get(run(runner, jax.random.PRNGKey(4)))
    # Step 0 is the behaviour policy: surrogate = -mean(A) = 0.
    assert abs(aux["losses/policy_mu"][0]) < 1e-5 and abs(aux["losses/policy_uav"][0]) < 1e-5
    assert loss[-1] < loss[0] - 0.05, loss
    for typ in ("mu", "uav"):
        v = aux[f"losses/value_{typ}"]
        assert v[-1] < 0.9 * v[0], (typ, v)
        assert aux[f"losses/policy_{typ}"][-1] < -1e-3, aux[f"losses/policy_{typ}"]
    assert moved_mu > 0 and moved_uav > 0, (moved_mu, moved_uav)


# ----------------------------------------------------------------------------- learning


@pytest.fixture(scope="module")
def random_baseline():
    summary, _ = evaluation.evaluate(heuristics.get("random"), PARAMS, EVAL_EPISODES, EVAL_SEED)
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
        mappo.greedy_policy(CFG, PARAMS, runner.params), PARAMS, EVAL_EPISODES, EVAL_SEED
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
    _, state = env.reset(jax.random.PRNGKey(3), PARAMS)
    pol = mappo.sampling_policy(CFG, PARAMS, runner.params)
    keys = jax.random.split(jax.random.PRNGKey(4), 4000)
    mu = jax.jit(jax.vmap(lambda k: pol.mu(k, state, PARAMS)))(keys)
    assert (mu.rho >= 0).all() and (mu.rho <= 1).all() and (mu.eta >= 0).all()
    assert float(jnp.std(mu.rho[:, 0])) > 1e-3
    nets = mappo.make_nets(CFG, PARAMS)
    out = nets.actor_mu.apply(runner.params["actor_mu"], env.mu_observation(state, PARAMS))
    beta_mean = mappo._continuous(out, CFG).mean()
    np.testing.assert_allclose(mu.rho.mean(0), beta_mean[:, 0], atol=0.02)
    freq = jax.nn.one_hot(mu.assoc, PARAMS.num_uavs + 1).mean(0)
    np.testing.assert_allclose(freq, jax.nn.softmax(out["logits"]), atol=0.03)
    uav = jax.jit(jax.vmap(lambda k: pol.uav(k, state, env.idle_mu_action(PARAMS), PARAMS)))(
        keys[:50]
    )
    assert (jnp.abs(uav.accel) <= PARAMS.a_max_mps2 + 1e-6).all()
