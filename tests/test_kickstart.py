"""Kickstarting MAPPO from a heuristic teacher (MAPPOConfig.teacher / bc_coef / bc_steps).

The teacher labels the states the rollout visits; the PPO loss adds bc_coef x -log pi of
those labels, the weight falling linearly to 0 over the first bc_steps env steps.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import env, mdp, observations, presets, scenarios
from uav_iscc.algos import actions, association, heads, heuristics, kickstart, mappo, mappo_config
from uav_iscc.design import EnvSpec

PARAMS = scenarios.get("tiny", **presets.design_overrides("tuned"))  # M = 2, K = 4
K, M = PARAMS.num_mus, PARAMS.num_uavs
N = 3


def test_config_needs_a_known_teacher_for_a_positive_weight():
    with pytest.raises(ValueError, match=r"bc_coef = 0.5 needs a teacher.*energy-min"):
        mappo.MAPPOConfig(bc_coef=0.5)
    with pytest.raises(ValueError, match=r"teacher = 'oracle'; allowed: '' \(none\) or one"):
        mappo.MAPPOConfig(teacher="oracle", bc_coef=1.0)
    with pytest.raises(ValueError, match=r"bc_steps = -1"):
        mappo.MAPPOConfig(teacher="energy-min", bc_coef=1.0, bc_steps=-1)
    cfg = mappo.MAPPOConfig(teacher="energy-min", bc_coef=1.0)
    # The weight is traced, so the compile key (weight at its default 0) is still valid.
    assert cfg.compile_key().bc_coef == 0.0 and cfg.compile_key().teacher == "energy-min"


def test_kickstart_weight_schedule_by_hand():
    """num_envs x rollout_steps = 20 env steps per update, bc_steps = 100: B = 5 updates,
    weight 2 x (1 - u/5) = 2, 1.6, 1.2, 0.8, 0.4, then 0 from update 5 on; bc_steps = 0
    keeps it constant. The other hyperparameters do not move."""
    cfg = mappo.MAPPOConfig(
        num_envs=2, rollout_steps=10, total_steps=200, teacher="energy-min", bc_coef=2.0,
        bc_steps=100,
    )  # fmt: skip
    h = cfg.hyper()
    got = [float(mappo.annealed(cfg, h, jnp.int32(u))["bc_coef"]) for u in range(8)]
    assert got == pytest.approx([2.0, 1.6, 1.2, 0.8, 0.4, 0.0, 0.0, 0.0])
    a = mappo.annealed(cfg, h, jnp.int32(3))
    assert all(float(a[k]) == float(h[k]) for k in h if k != "bc_coef")
    const = dataclasses.replace(cfg, bc_steps=0)
    assert float(mappo.annealed(const, h, jnp.int32(7))["bc_coef"]) == 2.0


@pytest.mark.parametrize("motion", mappo_config.MOTIONS)
def test_motion_units_invert_the_uav_action(motion):
    """`motion_units` is the inverse of `uav_action`'s motion part inside the box: every
    acceleration of norm <= a_max whose command stays in the box comes back exactly."""
    cfg = mappo.MAPPOConfig(uav_motion=motion)
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    a_max, v_max = PARAMS.a_max_mps2, PARAMS.v_max_mps
    accel = jax.random.uniform(k1, (50, M, 2), minval=-0.7, maxval=0.7) * a_max
    vel = jax.random.uniform(k2, (50, M, 2), minval=-0.7, maxval=0.7) * v_max
    obs = env.reset(jax.random.PRNGKey(1), PARAMS)[0].uav
    obs = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (50, *x.shape)), obs)
    obs = obs._replace(own=obs.own._replace(velocity=vel / v_max))
    x = actions.motion_units(cfg, accel, vel, PARAMS)
    assert float(x.min()) >= 0.0 and float(x.max()) <= 1.0
    raw = jnp.concatenate([x, jnp.zeros((50, M, K))], axis=-1)
    np.testing.assert_allclose(actions.uav_action(cfg, raw, obs, PARAMS).accel, accel, atol=2e-5)


@jax.jit
def _reset_and_random_mu(keys_s: jax.Array, keys_a: jax.Array, params: EnvSpec):
    states = jax.vmap(lambda k: env.reset(k, params)[1])(keys_s)
    return states, jax.vmap(lambda k: mdp.random_actions(k, params).mu)(keys_a)


def _states_and_random_mu_actions(n: int, seed: int = 2, params: EnvSpec = PARAMS):
    """n reset states (PRNGKey(seed)) and n random MU actions (PRNGKey(seed + 1)), in one
    compiled program rather than op by op."""
    split, key = jax.random.split, jax.random.PRNGKey
    return _reset_and_random_mu(split(key(seed), n), split(key(seed + 1), n), params)


def test_teacher_labels_are_the_heuristics_actions():
    """The labels of a batch of states are energy-min's own actions there: its association,
    its (rho, eta) kept in [BC_EPS, 1 - BC_EPS], and the motion of its UAV rule given the
    MUs' actual actions, in the actor's units. With the weight at 0 they are zeros."""
    cfg = mappo.MAPPOConfig(
        num_envs=N, arch="structured", uav_motion="velocity", teacher="energy-min", bc_coef=1.0
    )
    states, mu_act = _states_and_random_mu_actions(N)
    teach = jax.jit(kickstart.teacher(cfg, PARAMS))
    key = jax.random.PRNGKey(4)
    (assoc, x), motion = teach(states, mu_act, key, jnp.bool_(True))
    rule, p_t = heuristics.get("energy-min"), heuristics.policy_params("energy-min", PARAMS)

    @jax.jit
    def reference(key, states, mu_act):  # the rule itself, batched (one program, not op by op)
        k_mu, k_uav = jax.random.split(key)
        mu = jax.vmap(rule.mu, in_axes=(0, 0, None))(jax.random.split(k_mu, N), states, p_t)
        uav = jax.vmap(rule.uav, in_axes=(0, 0, 0, None))(
            jax.random.split(k_uav, N), states, mu_act, p_t
        )
        return mu, uav

    mu, uav = reference(key, states, mu_act)
    np.testing.assert_array_equal(assoc, mu.assoc)
    assert np.any(np.asarray(assoc) > 0)  # somebody offloads: the labels are not trivial
    want = np.clip(np.stack([mu.rho, mu.eta], -1), kickstart.BC_EPS, 1 - kickstart.BC_EPS)
    np.testing.assert_allclose(x, want, rtol=1e-6)
    v = PARAMS.v_max_mps
    v_cmd = np.clip(np.asarray(states.uav_vel + uav.accel * PARAMS.slot_s), -v, v)
    np.testing.assert_allclose(motion, (v_cmd + v) / (2 * v), rtol=1e-5, atol=1e-6)
    off = teach(states, mu_act, key, jnp.bool_(False))
    assert all(float(jnp.abs(leaf).max()) == 0.0 for leaf in jax.tree_util.tree_leaves(off))


def test_kickstarting_raises_the_teachers_log_prob():
    """Five updates with bc_coef = 1 make the teacher's actions on a held batch of labelled
    states more likely than at init, and more likely than five updates of the same compiled
    program with the weight at 0 (PPO alone): the term moves the actor towards the teacher.
    The held batch: 20 fresh states under random MU actions, labelled by the trainer's own
    teacher (one small program rather than a compiled rollout)."""
    tuned = presets.train_overrides("tuned", "atb-mappo")
    keep = ("arch", "assoc", "beta_param", "uav_motion")
    cfg = dataclasses.replace(
        mappo.MAPPOConfig(**{k: v for k, v in tuned.items() if k in keep}),
        num_envs=2, rollout_steps=10, total_steps=100, epochs=3, num_minibatches=1,
        hidden=(32, 32), actor_lr=2e-3, teacher="energy-min", bc_coef=1.0,
    )  # fmt: skip
    tr = mappo.make_trainer(cfg, PARAMS)
    init, update = jax.jit(tr.init), jax.jit(tr.update)
    key = jax.random.PRNGKey(0)
    with_bc = cfg.hyper()  # bc_coef = 1 (labelled rollouts); every init passes hyper: one program
    n_held = 20
    teach = kickstart.teacher(dataclasses.replace(cfg, num_envs=n_held), PARAMS)
    states, mu_act = _states_and_random_mu_actions(n_held, seed=9)

    @jax.jit
    def bc_loss(w: dict) -> jax.Array:  # -log pi(labels) per MU and per UAV, on held states
        mu_obs = jax.vmap(observations.mu_observation, in_axes=(0, None))(states, PARAMS)
        uav_obs = jax.vmap(observations.uav_observation, in_axes=(0, 0, None))(
            states, mu_act, PARAMS
        )
        teach_mu, teach_uav = teach(states, mu_act, jax.random.PRNGKey(10), jnp.bool_(True))
        out = association.mu_outputs(cfg, tr.nets, w["actor_mu"], mu_obs, PARAMS, teach_mu)
        mu = -jnp.mean(heads.mu_policy(cfg, out, None, teach_mu).logp)
        out_uav = tr.nets.actor_uav.apply(w["actor_uav"], *heads.uav_inputs(cfg, uav_obs))
        return mu + -jnp.mean(heads.motion_log_prob(cfg, out_uav, teach_uav))

    def trained(bc_coef: float) -> dict:
        runner = init(key, {**cfg.hyper(), "bc_coef": jnp.float32(bc_coef)})
        for _ in range(5):
            runner, _ = update(runner)
        return runner.weights

    start = float(bc_loss(init(key, with_bc).weights))
    kick, ppo = float(bc_loss(trained(1.0))), float(bc_loss(trained(0.0)))
    assert kick < start - 0.5 and kick < ppo - 0.5, (start, kick, ppo)


def _all_on(uav: int, n: int) -> env.MUAction:
    """Every MU offloads everything (rho = 1, eta = 0) to UAV `uav` (1-based), n states."""
    one = env.MUAction(jnp.full(K, uav, jnp.int32), jnp.ones(K), jnp.zeros(K))
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), one)


_reactive = jax.jit(jax.vmap(heuristics.energy_min_reactive, in_axes=(None, 0, 0, None)))


def test_reactive_labels_need_a_teacher_that_has_them():
    with pytest.raises(ValueError, match=r"teacher_labels = 'reactive' needs .*energy-min"):
        mappo.MAPPOConfig(teacher="greedy", bc_coef=1.0, teacher_labels="reactive")
    with pytest.raises(ValueError, match=r"teacher_labels = 'dagger'; allowed"):
        mappo.MAPPOConfig(teacher="energy-min", bc_coef=1.0, teacher_labels="dagger")


def test_reactive_association_answers_only_the_mus_before():
    """MU k's association label is a best response to the actual choices of MUs 0..k-1
    (and energy-min's own for the rest): two actual actions that agree on MUs < k give the
    same labels to MUs 0..k, whatever the later MUs did."""
    n, k = 6, 2
    states, a = _states_and_random_mu_actions(n, seed=5)
    crowd = _all_on(1, n)
    b = jax.tree_util.tree_map(lambda x, c: x.at[:, k:].set(c[:, k:]), a, crowd)
    la = _reactive(jax.random.PRNGKey(0), states, a, PARAMS)
    lb = _reactive(jax.random.PRNGKey(0), states, b, PARAMS)
    np.testing.assert_array_equal(la.assoc[:, : k + 1], lb.assoc[:, : k + 1])
    assert np.any(np.asarray(la.assoc) > 0)  # somebody offloads: the labels are not trivial


def test_reactive_labels_leave_a_full_uav():
    """With f_max so low that the MUs before the last one fill UAV 1 (their frequencies
    under `_as_choice` sum to at least f_max), the last MU's label is not UAV 1, while
    energy-min's joint action, which ignores the actual choices, does send MUs there."""
    n = 8
    low = PARAMS.replace(uav_cpu_max_hz=PARAMS.uav_cpu_max_hz * 0.05)
    states, _ = _states_and_random_mu_actions(n, seed=7, params=low)
    crowd = _all_on(1, n)

    @jax.jit
    def choices_and_joint(states, crowd):  # one program, not op by op
        model = jax.vmap(heuristics.uplink_model, in_axes=(0, None))(states, low)
        act, _ = jax.vmap(heuristics._as_choice, in_axes=(0, 0, 0, None))(states, crowd, model, low)
        joint = jax.vmap(heuristics.get("energy-min").mu, in_axes=(None, 0, None))(
            jax.random.PRNGKey(0), states, low
        )
        return act, joint

    act, joint = choices_and_joint(states, crowd)
    used = np.asarray(act.freq[:, : K - 1]).sum(axis=1)
    assert np.all(used >= low.uav_cpu_max_hz * (1 - 1e-6)), used  # the premise
    labels = _reactive(jax.random.PRNGKey(0), states, crowd, low)
    assert np.all(np.asarray(labels.assoc[:, K - 1]) != 1)
    assert np.any(np.asarray(joint.assoc) == 1)


def test_teacher_every_must_fit_the_rollout():
    with pytest.raises(ValueError, match=r"teacher_every = 0; allowed: an integer >= 1"):
        mappo.MAPPOConfig(teacher="energy-min", bc_coef=1.0, teacher_every=0)
    with pytest.raises(ValueError, match=r"teacher_every = 30 must be at most rollout_steps = 20"):
        mappo.MAPPOConfig(rollout_steps=20, teacher="energy-min", bc_coef=1.0, teacher_every=30)
    cfg = mappo.MAPPOConfig(rollout_steps=20, teacher="energy-min", bc_coef=1.0, teacher_every=3)
    assert kickstart.labelled_slots(cfg) == (0, 3, 6, 9, 12, 15, 18)


@pytest.mark.parametrize(
    "every, n_lab, leftover",
    [(1, 15, 0), (5, 3, 0), (3, 5, 1)],  # 20 slots x 3 envs, 4 minibatches
)
def test_minibatch_order_is_a_partition_with_the_labelled_samples_first(every, n_lab, leftover):
    """One epoch's order covers each of the T N samples once; with teacher_every = k, each
    minibatch's first n = L // 4 entries are samples of labelled slots (t = 0, k, 2k, ..;
    sample t N + n), for L = ceil(T / k) N labelled samples: 12 at k = 5 (n = 3, all of
    them), 21 at k = 3 (n = 5, one left over among the others)."""
    cfg = mappo.MAPPOConfig(
        num_envs=3, rollout_steps=20, num_minibatches=4, teacher="energy-min", bc_coef=1.0,
        teacher_every=every,
    )  # fmt: skip
    assert kickstart.label_layout(cfg) == (n_lab, None)
    order = np.asarray(kickstart.minibatch_order(cfg, jax.random.PRNGKey(every)))
    assert order.shape == (4, 15)
    assert sorted(order.ravel()) == list(range(60))
    slot = order // 3
    if every == 1:
        return
    assert np.all(slot[:, :n_lab] % every == 0)
    assert np.sum(slot[:, n_lab:] % every == 0) == leftover
    other = np.asarray(kickstart.minibatch_order(cfg, jax.random.PRNGKey(99)))
    assert not np.array_equal(order, other)  # a random partition, not a fixed one


def test_teacher_every_labels_only_its_slots_of_the_same_rollout():
    """The teacher does not act, so a rollout with teacher_every = 5 is the rollout with
    every slot labelled, except that the labels of slots t % 5 != 0 are zeros."""
    base = dict(
        num_envs=2, rollout_steps=10, arch="structured", hidden=(16,), embed=8,
        uav_motion="velocity", teacher="energy-min", bc_coef=1.0, num_minibatches=2,
    )  # fmt: skip
    trajs = []
    for every in (1, 5):
        cfg = mappo.MAPPOConfig(**base, teacher_every=every)
        tr = mappo.make_trainer(cfg, PARAMS)
        trajs.append(jax.jit(tr.rollout)(jax.jit(tr.init)(jax.random.PRNGKey(3)))[0])
    full, some = trajs
    np.testing.assert_array_equal(full.logp_mu, some.logp_mu)
    labelled = np.arange(10) % 5 == 0
    for a, b in zip(
        jax.tree_util.tree_leaves((full.teach_mu, full.teach_uav)),
        jax.tree_util.tree_leaves((some.teach_mu, some.teach_uav)),
        strict=True,
    ):
        np.testing.assert_array_equal(np.asarray(a)[labelled], np.asarray(b)[labelled])
        assert not np.any(np.asarray(b)[~labelled])
    assert np.all(np.asarray(some.teach_mu[1])[labelled] >= kickstart.BC_EPS)  # labels, not zeros


def test_fewer_labelled_samples_than_minibatches_weight_the_first_ones():
    """1 env x 4 slots, teacher_every = 4: one labelled sample (slot 0) for 4 minibatches.
    The first minibatch starts with it and carries the kickstart term (weight 1), the
    others carry none (weight 0); the update still traces."""
    cfg = mappo.MAPPOConfig(
        num_envs=1, rollout_steps=4, num_minibatches=4, teacher="energy-min", bc_coef=1.0,
        teacher_every=4,
    )  # fmt: skip
    n, w = kickstart.label_layout(cfg)
    assert n == 1 and np.asarray(w).tolist() == [1.0, 0.0, 0.0, 0.0]
    order = np.asarray(kickstart.minibatch_order(cfg, jax.random.PRNGKey(0)))
    assert order[0, 0] == 0 and sorted(order.ravel()) == [0, 1, 2, 3]
