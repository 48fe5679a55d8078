"""Constraints by Lagrange multipliers (algos/lagrangian.py, MAPPOConfig.constraints).

The cost signals, the PID step and the combined advantage by hand; "penalty" against the
trainer as it was before the option existed; and real updates in which the latency
multiplier rises while its constraint is violated and falls to 0 once it holds.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import serialization

from uav_iscc import env, observations, presets, rewards, scenarios, training
from uav_iscc.algos import lagrangian, mappo

PARAMS = scenarios.get("tiny", **presets.design_overrides("tuned"))  # M = 2, K = 4
K, M = PARAMS.num_mus, PARAMS.num_uavs
LAGR = dict(constraints="lagrangian")


# ----------------------------------------------------------------------------- costs


def test_slot_costs_by_hand_and_the_tuned_reward_prices_them():
    """UAV 0 serves MUs 0, 1, UAV 1 serves MU 2, MU 3 is local; MUs 0, 1, 3 are late;
    late_peer_weight w = 0.5, late_credit "count" (every late peer; "caused" has its own
    test in test_env_tuned.py); R_rad = 0.75 R_min at UAV 0, 2 R_min at UAV 1.

    MU latency = own + w x late peers at its UAV: MU 0: 1 + 0.5 x 1 (MU 1) = 1.5, MU 1: 1.5,
    MU 2: 0 (alone), MU 3: 1 (local, no peers).
    UAV latency = (1/M) sum_k late_k = 3 / 2 = 1.5 each; radar = (R_min - R_rad)^+ / R_min
    = 0.25 and 0. With no energies, the tuned reward is exactly -c_T x latency cost
    (MU), -c_T x latency - c_R x radar (UAV): lambda = (c_T, c_R) is the penalty."""
    p = PARAMS.replace(
        late_peer_weight=0.5, penalty_latency_j=2.0, penalty_radar_j=3.0, late_credit="count"
    )
    r_min = p.r_rad_min_bps
    info = {
        "alpha": jnp.asarray([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]),
        "latency_violation": jnp.asarray([True, True, False, True]),
        "r_rad": jnp.asarray([0.75 * r_min, 2.0 * r_min]),
        "e_mu": jnp.zeros(K),
        "e_edge_mu": jnp.zeros(K),
        "e_uav": jnp.zeros(M),
        "overshoot": jnp.zeros(M),
    }
    mu, uav = lagrangian.slot_costs(info, p)
    assert mu.shape == (K, 1) and uav.shape == (M, 2)
    np.testing.assert_allclose(mu[:, 0], [1.5, 1.5, 0.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(uav, [[1.5, 0.25], [1.5, 0.0]], rtol=1e-6)
    rew = rewards.tuned_rewards(info, jnp.ones(M), p)
    np.testing.assert_allclose(rew.mu, -2.0 * mu[:, 0], rtol=1e-6)
    np.testing.assert_allclose(rew.uav, -(2.0 * uav[:, 0] + 3.0 * uav[:, 1]), rtol=1e-6)
    # The trainer's env leaves the two prices out; the paper's rewards cannot.
    cfg = mappo.MAPPOConfig(**LAGR)
    q = lagrangian.training_params(cfg, p)
    assert (q.design.penalty_latency_j, q.design.penalty_radar_j, q.design.penalty_boundary_j) == (
        0.0,
        0.0,
        1.0,
    )
    assert lagrangian.training_params(mappo.MAPPOConfig(), p) is p
    with pytest.raises(ValueError, match=r"needs Design.reward = 'tuned'.*not 'paper'"):
        lagrangian.training_params(cfg, scenarios.get("tiny"))


# ----------------------------------------------------------------------------- multipliers


def _run(cfg, costs):
    """The multipliers after each of the rollouts' J = costs[i] (one slot each)."""
    h = cfg.hyper()
    state, out = lagrangian.init(cfg, h), []
    for lat, rad in costs:
        metrics = {"latency_violation": jnp.asarray([lat]), "radar_violation": jnp.asarray([rad])}
        state, log = lagrangian.step(state, metrics, h)
        assert float(log["charts/lambda_latency"]) == float(state.lam[0])
        assert float(log["charts/cost_radar"]) == pytest.approx(rad)
        out.append(jax.device_get(state))
    return out


def test_pid_update_by_hand_with_the_clamp_and_anti_windup():
    """d = (0.1, 0.2), Ki = 2, Kp = 1, Kd = 0.5, lambda_0 = I_0 = (0.3, 0), J_prev = 0.

    1: J = (0.3, 0.1), e = (0.2, -0.1): I = (0.3 + 0.4, max(0, 0 - 0.2)) = (0.7, 0),
       D = (0.3, 0.1), lambda = (0.2 + 0.7 + 0.15, max(0, -0.1 + 0 + 0.05)) = (1.05, 0).
    2: J = (0.2, 0.5), e = (0.1, 0.3): I = (0.9, 0.6) (radar from 0, not from -0.2),
       D = (0, 0.4), lambda = (0.1 + 0.9, 0.3 + 0.6 + 0.2) = (1.0, 1.1).
    3: J = (0, 0), e = (-0.1, -0.2): I = (0.7, 0.2), D = 0, lambda = (0.6, 0.0)."""
    cfg = mappo.MAPPOConfig(
        **LAGR, latency_limit=0.1, radar_limit=0.2, lambda_lr=2.0, lambda_kp=1.0,
        lambda_kd=0.5, lambda_latency_init=0.3, lambda_radar_init=0.0,
    )  # fmt: skip
    got = _run(cfg, [(0.3, 0.1), (0.2, 0.5), (0.0, 0.0)])
    lam = [s.lam for s in got]
    np.testing.assert_allclose(lam, [[1.05, 0.0], [1.0, 1.1], [0.6, 0.0]], atol=1e-6)
    np.testing.assert_allclose(
        [s.integral for s in got], [[0.7, 0], [0.9, 0.6], [0.7, 0.2]], atol=1e-6
    )
    np.testing.assert_allclose(got[-1].prev, [0.0, 0.0])


def test_dual_ascent_without_the_p_and_d_terms():
    """Kp = Kd = 0: lambda <- max(0, lambda + lr (J - d)), lr = 1, d = 0.1, lambda_0 =
    0.25: J = 0 four times gives 0.15, 0.05, 0, 0 (clamped, and it stays there); then
    J = 0.6 gives 0.5 at once (no wound-up negative integral to climb out of)."""
    cfg = mappo.MAPPOConfig(
        **LAGR, latency_limit=0.1, lambda_lr=1.0, lambda_latency_init=0.25,
    )  # fmt: skip
    got = _run(cfg, [(0.0, 0.0)] * 4 + [(0.6, 0.0)])
    np.testing.assert_allclose([s.lam[0] for s in got], [0.15, 0.05, 0.0, 0.0, 0.5], atol=1e-6)


def test_the_upper_bound_clamps_lambda_and_its_integral():
    """lambda_max = 1, Ki = 2, d = 0.1, lambda_0 = I_0 = 0.5: J = 0.5 three times gives
    I = min(1, 0.5 + 0.8) = 1 and stays there (not 2.1, 2.9: no windup), lambda = 1; then
    J = 0 gives I = lambda = 1 - 0.2 = 0.8 at once. Kp = 1 adds e = 0.4 on top of I = 1,
    and the bound still holds lambda at 1. Without a bound (0) the integral winds up."""
    kw = dict(**LAGR, latency_limit=0.1, lambda_lr=2.0, lambda_latency_init=0.5)
    got = _run(mappo.MAPPOConfig(**kw, lambda_max=1.0), [(0.5, 0.0)] * 3 + [(0.0, 0.0)])
    np.testing.assert_allclose([s.lam[0] for s in got], [1.0, 1.0, 1.0, 0.8], atol=1e-6)
    np.testing.assert_allclose([s.integral[0] for s in got], [1.0, 1.0, 1.0, 0.8], atol=1e-6)
    got = _run(mappo.MAPPOConfig(**kw, lambda_max=1.0, lambda_kp=1.0), [(0.5, 0.0)] * 2)
    np.testing.assert_allclose([s.lam[0] for s in got], [1.0, 1.0], atol=1e-6)
    got = _run(mappo.MAPPOConfig(**kw), [(0.5, 0.0)] * 3)
    np.testing.assert_allclose([s.lam[0] for s in got], [1.3, 2.1, 2.9], atol=1e-6)
    with pytest.raises(ValueError, match=r"lambda_max = 0.25 is below an initial multiplier"):
        mappo.MAPPOConfig(**kw, lambda_max=0.25)


def test_combined_advantage_by_hand():
    """A = (A_r - sum lambda_c A_c) / (1 + sum lambda_c). UAV: (A_r, A_lat, A_rad) = (1, 2,
    -1), lambda = (0.5, 2): (1 - (1 - 2)) / 3.5 = 4/7. An MU uses lambda_latency alone:
    (3, 2) -> (3 - 1) / 1.5 = 4/3. lambda = 0 is A_r; no multipliers ("penalty") is adv."""
    lam = jnp.asarray([0.5, 2.0])
    state = lagrangian.Multipliers(lam, lam, jnp.zeros(2))
    uav = jnp.asarray([[1.0, 2.0, -1.0]])
    np.testing.assert_allclose(lagrangian.advantage(state, uav, "uav"), [4 / 7], rtol=1e-6)
    np.testing.assert_allclose(lagrangian.combine(uav, lam), [4 / 7], rtol=1e-6)
    mu = jnp.asarray([[3.0, 2.0], [1.0, 0.0]])
    np.testing.assert_allclose(lagrangian.advantage(state, mu, "mu"), [4 / 3, 2 / 3], rtol=1e-6)
    assert float(lagrangian.combine(uav, jnp.zeros(2))[0]) == 1.0
    assert lagrangian.advantage(None, mu, "mu") is mu


def test_value_norm_per_head_and_the_cost_value_heads():
    """A ValueNorm of shape (2,) keeps each head's statistics as a scalar one would; the
    critics give one value per head ([.., n, 1 + C]) under "lagrangian"."""
    x = jax.random.normal(jax.random.PRNGKey(0), (5, 3, 2)) * jnp.asarray([1.0, 10.0]) + 4.0
    vn = mappo.ValueNorm.init((2,)).update(x).update(2 * x)
    for c in range(2):
        one = mappo.ValueNorm.init().update(x[..., c]).update(2 * x[..., c])
        np.testing.assert_allclose(vn.normalize(x)[..., c], one.normalize(x[..., c]), rtol=1e-5)
    obs = env.reset(jax.random.PRNGKey(0), PARAMS)[0]
    mu, uav = observations.flat(obs.mu), observations.flat(obs.uav)
    key = jax.random.PRNGKey(1)
    for algo in ("atb-mappo", "beta-mappo"):
        for constraints, want in (("penalty", ((K,), (M,))), ("lagrangian", ((K, 2), (M, 3)))):
            cfg = mappo.MAPPOConfig(algo=algo, constraints=constraints)
            nets = mappo.make_nets(cfg, PARAMS)
            critics = (nets.critic_mu, nets.critic_uav)
            for net, own, shape in zip(critics, (mu, uav), want, strict=True):
                args = (mu, uav) if algo == "atb-mappo" else (mappo.joint_state(mu, uav), own)
                out = jax.eval_shape(lambda a, net=net: net.apply(net.init(key, *a), *a), args)
                assert out.shape == shape


# ----------------------------------------------------------------------------- trainer


def test_the_multiplier_rises_while_violated_and_falls_to_zero_once_met(tmp_path):
    """Real updates on tiny (about 24 % of tasks late at the start). With d = 0 the
    latency constraint is violated: lambda_latency rises by lr x J every update. With
    d = 1 (traced: the same compiled program) it holds: lambda falls and stays at 0,
    and with d = 0 again it rises from 0 at once (the integral did not wind up below 0).
    Every step is the dual ascent of the J the update measured; a checkpoint keeps it."""
    cfg = mappo.MAPPOConfig(
        algo="beta-mappo", num_envs=2, rollout_steps=10, total_steps=200, epochs=1,
        num_minibatches=1, hidden=(16,), **LAGR, latency_limit=0.0, lambda_lr=4.0,
        lambda_latency_init=0.5,
    )  # fmt: skip
    tr = mappo.make_trainer(cfg, PARAMS)
    assert tr.params.design.penalty_latency_j == 0.0 and tr.params.design.penalty_radar_j == 0.0
    runner = jax.jit(tr.init)(jax.random.PRNGKey(0))
    update = jax.jit(tr.update)
    lam, limits = [0.5], [0.0] * 3 + [1.0] * 3 + [0.0]
    for d in limits:
        runner = runner._replace(hyper={**runner.hyper, "latency_limit": jnp.float32(d)})
        runner, m = update(runner)
        m = jax.device_get(m)
        assert m["charts/cost_latency"] == pytest.approx(m["env/latency_violation"], rel=1e-6)
        want = max(0.0, lam[-1] + 4.0 * (m["charts/cost_latency"] - d))
        assert m["charts/lambda_latency"] == pytest.approx(want, rel=1e-5, abs=1e-6)
        assert np.isfinite(m["losses/value_latency_mu"]) and np.isfinite(
            m["losses/value_radar_uav"]
        )
        lam.append(float(m["charts/lambda_latency"]))
    assert update._cache_size() == 1
    assert lam[1] > lam[0] + 0.2 and lam[2] > lam[1] and lam[3] > lam[2]  # violated: rises
    assert lam[4] < lam[3] and lam[5] == lam[6] == 0.0  # met: falls to 0, stays
    assert float(runner.lagrange.integral[0]) > 0.0 and lam[7] > 0.0  # rises again at once
    training.save_checkpoint(tmp_path, runner)
    back = training.load_checkpoint(tmp_path, training.runner_template(cfg, PARAMS))
    for a, b in zip(back.lagrange, runner.lagrange, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_penalty_checkpoint_is_the_one_written_before_the_multipliers(tmp_path):
    """Under "penalty" the runner's `lagrange` is None and is not stored: the payload is
    the one a runner without that field wrote, and such a checkpoint loads."""
    cfg = mappo.MAPPOConfig(algo="beta-mappo", num_envs=2, rollout_steps=10, hidden=(8,))
    template = training.runner_template(cfg, PARAMS)
    assert template.lagrange is None
    zeros = lambda t: np.zeros(t.shape, t.dtype)  # noqa: E731
    runner = jax.tree_util.tree_map(zeros, template)
    before = {k: v for k, v in runner._asdict().items() if k != "lagrange"}
    training.save_checkpoint(tmp_path, runner)
    payload = (tmp_path / training.CHECKPOINT).read_bytes().split(b"\n", 2)[2]
    assert payload == serialization.to_bytes(before)
    back = training.load_checkpoint(tmp_path, template)
    assert back.lagrange is None and int(back.update) == 0


# ----------------------------------------------------------------------------- config


def test_config_validation_names_the_value_and_the_range():
    with pytest.raises(ValueError, match=r"constraints = 'hard'; allowed: penalty, lagrangian"):
        mappo.MAPPOConfig(constraints="hard")
    with pytest.raises(ValueError, match=r"latency_limit = 1.5; allowed: a finite value \[0, 1\]"):
        mappo.MAPPOConfig(**LAGR, latency_limit=1.5)
    with pytest.raises(ValueError, match=r"radar_limit = -0.1; allowed: a finite value \[0, 1\]"):
        mappo.MAPPOConfig(**LAGR, radar_limit=-0.1)
    with pytest.raises(ValueError, match=r"lambda_lr = -1.0; allowed: a finite value >= 0"):
        mappo.MAPPOConfig(**LAGR, lambda_lr=-1.0)
    with pytest.raises(ValueError, match=r"lambda_kd = nan; allowed: a finite value >= 0"):
        mappo.MAPPOConfig(**LAGR, lambda_kd=float("nan"))
    with pytest.raises(ValueError, match=r"lambda_radar_init = inf; allowed"):
        mappo.MAPPOConfig(**LAGR, lambda_radar_init=float("inf"))
    with pytest.raises(ValueError, match=r"lambda_max = -1.0; allowed: a finite value >= 0"):
        mappo.MAPPOConfig(**LAGR, lambda_max=-1.0)
    with pytest.raises(ValueError, match=r"latency_limit = 0.05 needs constraints = 'lagrangian'"):
        mappo.MAPPOConfig(latency_limit=0.05)
    cfg = mappo.MAPPOConfig(**LAGR, lambda_lr=3.0, radar_limit=0.2)
    # Traced: the compile key keeps the mode and resets the numbers.
    key = cfg.compile_key()
    assert key.constraints == "lagrangian" and key.lambda_lr == mappo.MAPPOConfig.lambda_lr
    assert float(cfg.hyper()["radar_limit"]) == pytest.approx(0.2)
    # Back to "penalty" with the fields at their defaults is valid.
    back = dataclasses.replace(cfg, constraints="penalty", lambda_lr=5.0, radar_limit=0.1)
    assert back == mappo.MAPPOConfig()
