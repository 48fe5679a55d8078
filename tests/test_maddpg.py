"""MADDPG (algos/maddpg.py): replay buffer, Polyak update, Gumbel-softmax, critic, resume,
learning on `tiny`, and the registry/CLI paths it shares with MAPPO.

Compiling one update takes about 20 s on CPU, so everything that trains uses the one
config `CFG` (the reference run, also the learning run) and `CFG_HALF` (its interrupted
first half).
"""

import csv
import dataclasses
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import algos, cli, env, mdp, observations, scenarios, training
from uav_iscc.agents.networks import QCritic
from uav_iscc.algos import actions, maddpg, mappo

PARAMS = scenarios.get("tiny")  # M = 2 UAVs, K = 4 MUs, 20-slot episodes
K, M = PARAMS.num_mus, PARAMS.num_uavs
SEED = 0
N_UPDATES = 30  # 30 x 4 envs x 20 slots = 2,400 env steps, 600 gradient steps
CFG = maddpg.MADDPGConfig(
    num_envs=4,
    rollout_steps=20,
    total_steps=4 * 20 * N_UPDATES,
    buffer_size=4 * 20 * N_UPDATES,
    batch_size=128,
    warmup_steps=400,
    noise_decay_steps=4 * 20 * N_UPDATES,  # explicit, so CFG_HALF explores like CFG
)
CFG_HALF = dataclasses.replace(CFG, total_steps=CFG.total_steps // 2)
EVAL_EPISODES, EVAL_SPLIT = 8, "validation"


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True))


# ----------------------------------------------------------------------------- config


def test_config_validation_names_field_value_and_range():
    with pytest.raises(ValueError, match=r"MADDPGConfig.batch_size = 0; allowed: an integer >= 1"):
        maddpg.MADDPGConfig(batch_size=0)
    tau_msg = r"MADDPGConfig.tau = 1.5; allowed: a finite value \(0, 1\]"
    with pytest.raises(ValueError, match=tau_msg):
        maddpg.MADDPGConfig(tau=1.5)
    with pytest.raises(ValueError, match=r"train_every = 3 must divide rollout_steps = 200"):
        maddpg.MADDPGConfig(train_every=3)
    with pytest.raises(ValueError, match=r"warmup_steps = -1; allowed: an integer >= 0"):
        maddpg.MADDPGConfig(warmup_steps=-1)
    with pytest.raises(ValueError, match="algo"):
        maddpg.MADDPGConfig(algo="atb-mappo")
    with pytest.raises(ValueError, match=r"compress = 0; allowed: True or False"):
        maddpg.MADDPGConfig(compress=0)
    x = jnp.array([[0.3, 0.7]])
    np.testing.assert_allclose(actions.acting_x(maddpg.MADDPGConfig(compress=False), x), [[0.3, 0]])
    assert maddpg.MADDPGConfig().num_updates == 30  # 60,000 / (10 x 200)
    assert CFG.gradient_steps == 20
    assert algos.ALGOS == ("atb-mappo", "beta-mappo", "pure-mappo", "maddpg")
    assert algos.config_class("maddpg") is maddpg.MADDPGConfig
    assert algos.config_class("pure-mappo") is mappo.MAPPOConfig
    assert algos.make_config("maddpg", tau=0.5).tau == 0.5
    with pytest.raises(ValueError, match="unknown algo"):
        algos.config_class("dqn")


# ----------------------------------------------------------------------------- pieces


def test_replay_buffer_ring_semantics():
    """Capacity 5: write 3, then 4 (wrapping), then sample only filled slots."""

    def items(a):
        a = np.asarray(a)
        return {"x": a.astype(np.float32), "v": np.stack([a, -a], -1).astype(np.int32)}

    @jax.jit
    def run(seeds):  # every step in one program; the buffers and samples after each
        empty = maddpg.Buffer.init({"x": jnp.zeros(()), "v": jnp.zeros(2, jnp.int32)}, 5)
        first = empty.add(items([1, 2, 3]))
        second = first.add(items([4, 5, 6, 7]))
        samples = (
            first.sample(jax.random.PRNGKey(seeds[0]), 500),
            second.sample(jax.random.PRNGKey(seeds[1]), 500),
        )
        return empty, first, second, samples

    empty, buf, buf_wrapped, (s, s_wrapped) = jax.device_get(run(np.array([0, 1])))
    assert empty.capacity == 5 and int(empty.size) == 0 and int(empty.ptr) == 0
    assert (int(buf.ptr), int(buf.size)) == (3, 3)
    np.testing.assert_array_equal(buf.data["x"], [1, 2, 3, 0, 0])
    # Only the filled slots 0..2 are drawn.
    assert set(s["x"].tolist()) == {1.0, 2.0, 3.0}
    np.testing.assert_array_equal(s["v"][:, 1], -s["v"][:, 0])  # items stay whole
    # 4 more: slots 3, 4, then wrap to 0, 1; the oldest (1, 2) are overwritten.
    buf = buf_wrapped
    assert (int(buf.ptr), int(buf.size)) == (2, 5)
    np.testing.assert_array_equal(buf.data["x"], [6, 7, 3, 4, 5])
    np.testing.assert_array_equal(buf.data["v"][:, 1], [-6, -7, -3, -4, -5])
    assert set(s_wrapped["x"].tolist()) == {3.0, 4.0, 5.0, 6.0, 7.0}
    # A buffer passed into another jitted program keeps its ring position.
    buf2 = jax.device_get(jax.jit(lambda b, i: b.add(i))(buf, items([8])))
    assert (int(buf2.ptr), int(buf2.size)) == (3, 5)
    np.testing.assert_array_equal(buf2.data["x"], [6, 7, 8, 4, 5])


def test_soft_update_by_hand():
    online = {"w": np.array([1.0, 2.0], np.float32), "b": {"c": np.float32(10.0)}}
    target = {"w": np.array([3.0, -2.0], np.float32), "b": {"c": np.float32(0.0)}}
    soft_update = jax.jit(maddpg.soft_update)  # tau traced: one program for both
    new = soft_update(online, target, 0.25)
    np.testing.assert_allclose(new["w"], [0.25 * 1 + 0.75 * 3, 0.25 * 2 - 0.75 * 2])
    np.testing.assert_allclose(new["b"]["c"], 2.5)
    assert _leaves_equal(soft_update(online, target, 1.0), online)


def test_gumbel_softmax_straight_through():
    @jax.jit
    def compute(logits, seeds):
        key = jax.random.PRNGKey(seeds[0])
        y = maddpg.gumbel_softmax(key, logits, 0.7)
        soft = maddpg.gumbel_softmax(key, logits, 0.7, hard=False)
        w = jnp.array([1.0, -2.0, 3.0])
        g = jax.grad(lambda lg: jnp.sum(maddpg.gumbel_softmax(key, lg, 0.7) @ w))(logits)
        g_soft = jax.grad(lambda lg: jnp.sum(maddpg.gumbel_softmax(key, lg, 0.7, False) @ w))(
            logits
        )
        keys = jax.random.split(jax.random.PRNGKey(seeds[1]), 4000)
        hard = jax.vmap(lambda k: maddpg.gumbel_softmax(k, logits[0], 5.0))(keys)
        return {
            "y": y,
            "argmax_one_hot": jax.nn.one_hot(jnp.argmax(soft, -1), 3),
            "soft_sum": jnp.sum(soft, -1),
            "g": g,
            "g_soft": g_soft,
            "hard_mean": hard.mean(0),
            "softmax": jax.nn.softmax(logits[0]),
        }

    logits = np.array([[0.5, -1.0, 2.0], [0.0, 0.0, 0.0]], np.float32)
    r = jax.device_get(compute(logits, np.array([3, 4])))
    # Forward: exactly one-hot, at the argmax of the soft sample.
    np.testing.assert_array_equal(r["y"], r["argmax_one_hot"])
    np.testing.assert_allclose(r["soft_sum"], 1.0, rtol=1e-6)
    # Backward: the soft sample's gradient, non-zero.
    np.testing.assert_allclose(r["g"], r["g_soft"], rtol=1e-6)
    assert np.all(np.abs(r["g"]).sum(-1) > 1e-3)
    # Gumbel-max: the hard samples follow softmax(logits), whatever the temperature.
    np.testing.assert_allclose(r["hard_mean"], r["softmax"], atol=0.03)


def test_critic_replace_is_each_agents_own_action_swapped():
    """Q_i(x, a_1..a_i'..a_n) by the linear first-layer shortcut equals the critic on the
    joint action with only a_i replaced; a Q_i also depends on the other agents' actions."""
    n, A, D, S = 4, 3, 5, 7
    critic = QCritic((16, 8))

    @jax.jit
    def compute(seed):
        ks = jax.random.split(jax.random.PRNGKey(seed), 5)
        s = jax.random.normal(ks[0], (2, S))
        a = jax.random.uniform(ks[1], (2, n, A))
        o = jax.random.normal(ks[2], (2, n, D))
        new = jax.random.uniform(ks[3], (2, n, A))
        w = critic.init(ks[4], s, a, o)
        return {
            "q": critic.apply(w, s, a, o),
            "fast": critic.apply(w, s, a, o, new),
            # Row i: the critic on the joint action with only a_i replaced.
            "swapped": jnp.stack(
                [critic.apply(w, s, a.at[:, i].set(new[:, i]), o) for i in range(n)]
            ),
            "noop": critic.apply(w, s, a, o, a),
            # Centralised: Q_0's gradient in every agent's action.
            "dq": jax.grad(lambda x: critic.apply(w, s, x, o)[:, 0].sum())(a),
        }

    r = jax.device_get(compute(0))
    q, fast = r["q"], r["fast"]
    assert q.shape == (2, n)
    for i in range(n):
        np.testing.assert_allclose(fast[:, i], r["swapped"][i][:, i], rtol=1e-5)
    np.testing.assert_allclose(r["noop"], q, rtol=1e-6)  # no-op replace
    # Centralised: Q_0 responds to agent 1's action.
    assert float(np.abs(r["dq"][:, 1]).sum()) > 0


def test_uav_obs_after_matches_env_observation():
    @jax.jit
    def compute(seeds):
        _, state = env.reset(jax.random.PRNGKey(seeds[0]), PARAMS)
        act = mdp.random_actions(jax.random.PRNGKey(seeds[1]), PARAMS).mu
        mu_obs = observations.mu_observation(state, PARAMS)
        want = observations.uav_observation(state, act, PARAMS)
        got = maddpg.uav_obs_after(
            observations.uav_own_observation(state, PARAMS), mu_obs, act, PARAMS
        )
        # A different MU action (every association shifted by one).
        other = act._replace(assoc=(act.assoc + 1) % (M + 1))
        moved = maddpg.uav_obs_after(want.own, mu_obs, other, PARAMS)
        return observations.flat(got), observations.flat(want), observations.flat(moved)

    got, want, moved = jax.device_get(compute(np.array([5, 6])))
    np.testing.assert_allclose(got, want, rtol=1e-6)
    # Not just a copy of what it is given: a different MU action changes the MU slots.
    assert not np.allclose(moved, want)


# ----------------------------------------------------------------------------- training


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of N_UPDATES through training.train_run."""
    d = tmp_path_factory.mktemp("maddpg") / "reference"
    runner = training.train_run(CFG, PARAMS, d, SEED, "tiny", progress=False)
    return d, runner


def test_reference_run_logs_and_round_trips(reference):
    d, runner = reference
    assert int(runner.update) == N_UPDATES
    with open(d / "metrics.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["update"]) for r in rows] == list(range(1, N_UPDATES + 1))
    for k in ("losses/q_mu", "losses/q_uav", "losses/actor_mu", "losses/actor_uav"):
        assert all(np.isfinite(float(r[k])) for r in rows), k
    for k in ("env/objective", "charts/reward_mu", "charts/episode_return_uav", "charts/SPS"):
        assert k in rows[0], k
    # Learning starts once the buffer holds warmup_steps = 400 transitions: at the last
    # of update 5's 20 gradient steps (5 x 80 transitions).
    assert [float(r["charts/gradient_steps"]) for r in rows[:6]] == [0.0] * 4 + [1.0, 20.0]
    assert float(rows[-1]["charts/buffer_size"]) == CFG.buffer_size
    assert training.read_config(d) == (CFG, PARAMS, SEED, "tiny")
    cfg, params, loaded, seed, scenario = training.load_run(d)
    assert (cfg, params, seed, scenario) == (CFG, PARAMS, SEED, "tiny")
    assert _leaves_equal(loaded, runner)


def test_resume_is_bit_exact(reference, tmp_path):
    _, ref = reference
    d = tmp_path / "run"
    half = training.train_run(CFG_HALF, PARAMS, d, SEED, "tiny", progress=False)
    assert int(half.update) == N_UPDATES // 2
    resumed = training.train_run(CFG, PARAMS, d, SEED, "tiny", resume=True, progress=False)
    assert int(resumed.update) == N_UPDATES
    # Actors, critics, targets, optimiser, replay buffer, env state and key.
    assert _leaves_equal(resumed, ref)


def test_maddpg_learns_and_cli_evaluates_several_runs(reference, tmp_path):
    """The deterministic MADDPG policy after 2,400 env steps on `tiny` vs uniformly random
    actions, on the same 8 seeded episodes (`uav-iscc evaluate RUN RUN --policy random`).

    Seeds 0-3 of this config gave 0.15, 0.19, 0.16, 0.22 x random's weighted energy
    (random 2.47 per slot); the untrained actor gives 0.71 x.
    """
    d, _ = reference
    copy = tmp_path / "copy"
    shutil.copytree(d, copy)
    out = tmp_path / "eval"
    argv = ["evaluate", str(d), str(copy), "--policy", "random", "--episodes", "8"]
    assert cli.main([*argv, "--split", EVAL_SPLIT, "--out", str(out)]) == 0
    with open(out / "evaluation.csv") as fh:
        rows = {r["policy"]: r for r in csv.DictReader(fh)}
    assert list(rows) == ["maddpg:reference", "maddpg:copy", "maddpg (2 runs)", "random"]
    ours = float(rows["maddpg:reference"]["weighted_energy_per_slot"])
    assert float(rows["maddpg:copy"]["weighted_energy_per_slot"]) == ours
    rand = float(rows["random"]["weighted_energy_per_slot"])
    print(f"\nweighted energy per slot: random {rand:.3f}, maddpg greedy {ours:.3f}")
    assert ours < 0.3 * rand, (ours, rand)
    assert (d / "eval_trajectory.png").exists()


def test_cli_refuses_overrides_on_resume(tmp_path, capsys):
    assert cli.main(["train", "--resume", str(tmp_path), "--train.tau", "0.5", "--quiet"]) == 2
    assert "config.json" in capsys.readouterr().err


def test_cli_casts_overrides_against_the_algos_config():
    assert cli.cast_overrides(maddpg.MADDPGConfig, {"tau": "0.1", "batch_size": "64"}) == {
        "tau": 0.1,
        "batch_size": 64,
    }
    with pytest.raises(cli.UsageError, match="unknown field 'epochs' of MADDPGConfig"):
        cli.cast_overrides(maddpg.MADDPGConfig, {"epochs": "3"})


def test_a_nonfinite_transition_skips_the_step_not_the_weights():
    """A NaN reward in every stored transition: each gradient step that samples one is
    skipped (before, one such step made every weight NaN and the NaN actors decoded to
    local-only with hovering UAVs), the weights stay finite and the skips are logged."""
    cfg = dataclasses.replace(CFG, warmup_steps=0, batch_size=16, rollout_steps=4)
    trainer = algos.make_trainer(cfg, PARAMS)
    runner = trainer.init(jax.random.PRNGKey(SEED))
    data = runner.buffer.data
    buf = runner.buffer._replace(
        data=data._replace(reward_mu=jnp.full_like(data.reward_mu, jnp.nan)),
        size=jnp.int32(cfg.buffer_size),
    )
    after, metrics = jax.jit(trainer.update)(runner._replace(buffer=buf))
    for leaf in jax.tree_util.tree_leaves(after.weights):
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert float(metrics["charts/nonfinite_share"]) == 1.0
    assert _leaves_equal(after.weights, runner.weights)


# ----------------------------------------------------------------------------- kickstart


def test_imitation_by_hand():
    """The kickstart errors of two samples, one labelled: per MU -log softmax(logits)[label]
    + |(rho, eta) - label|^2, per UAV |motion - label|^2, each the mean over the labelled
    samples only (the unlabelled one, with wild outputs, does not count)."""
    logits = jnp.array([[[0.0, jnp.log(3.0)], [0.0, 0.0]], [[9.0, -9.0], [9.0, -9.0]]])
    x = jnp.array([[[0.5, 0.2], [0.1, 0.9]], [[1.0, 1.0], [0.0, 0.0]]])
    y = jnp.array([[[0.3, 0.6, 0.5]], [[1.0, 1.0, 0.0]]])  # [B, M = 1, motion 2 + shares]
    b = maddpg.Transition(
        *([None] * 10),
        teach_mu=(
            jnp.array([[1, 0], [0, 1]]),
            jnp.array([[[0.4, 0.2], [0.1, 0.5]], [[0.0] * 2] * 2]),
        ),
        teach_uav=jnp.array([[[0.5, 0.6]], [[0.0, 0.0]]]),
        labelled=jnp.array([1.0, 0.0]),
    )
    cfg = maddpg.MADDPGConfig(teacher="energy-min", bc_coef=1.0)
    bc_mu, bc_uav = maddpg.imitation(cfg, b, {"logits": logits, "x": x}, y)
    # MU 1: p(choice 1) = 3/4, error 0.1^2; MU 2: p(choice 0) = 1/2, error 0.4^2.
    want_mu = ((-np.log(0.75) + 0.01) + (-np.log(0.5) + 0.16)) / 2
    np.testing.assert_allclose(float(bc_mu), want_mu, rtol=1e-5)
    np.testing.assert_allclose(float(bc_uav), 0.2**2, rtol=1e-5)
    # Without compression eta is no action: its error is not counted.
    no_eta = dataclasses.replace(cfg, compress=False)
    want = ((-np.log(0.75) + 0.01) + (-np.log(0.5) + 0.0)) / 2
    np.testing.assert_allclose(
        float(maddpg.imitation(no_eta, b, {"logits": logits, "x": x}, y)[0]), want, rtol=1e-5
    )


def test_each_critic_discounts_by_its_own_gamma():
    """gamma_mu enters the MU critics' targets only and gamma the UAV critics' only: on one
    replay minibatch, changing gamma_mu moves the MU critic's loss and leaves the UAV
    critic's, and the other way round."""
    cfg = dataclasses.replace(CFG, warmup_steps=0, batch_size=16, rollout_steps=4)
    trainer = algos.make_trainer(cfg, PARAMS)
    runner = jax.jit(trainer.update)(trainer.init(jax.random.PRNGKey(SEED)))[0]
    batch = runner.buffer.sample(jax.random.PRNGKey(1), 16)

    @jax.jit
    def q_losses(gamma_mu, gamma):
        h = {**runner.hyper, "gamma_mu": gamma_mu, "gamma": gamma}
        _, aux = maddpg.losses(
            trainer.nets, cfg, PARAMS, runner.weights, runner.target, h, batch,
            jax.random.PRNGKey(2),
        )  # fmt: skip
        return aux["losses/q_mu"], aux["losses/q_uav"]

    base = q_losses(0.98, 0.98)
    mu0, uav_kept = q_losses(0.0, 0.98)
    mu_kept, uav0 = q_losses(0.98, 0.0)
    assert float(mu0) != float(base[0]) and float(uav_kept) == float(base[1])
    assert float(uav0) != float(base[1]) and float(mu_kept) == float(base[0])


def test_kickstarted_maddpg_labels_its_buffer_and_moves_towards_the_teacher():
    """With a teacher on every 2nd slot, the buffer flags exactly the transitions of slots
    0, 2, .. (N at each) and holds zero labels elsewhere; ten updates with bc_coef = 1
    bring the actors' imitation error on the labelled transitions below its value at init
    and below ten updates of the same compiled program with the weight at 0."""
    cfg = dataclasses.replace(
        CFG, warmup_steps=0, batch_size=32, rollout_steps=4, buffer_size=160, total_steps=160,
        teacher="energy-min", bc_coef=1.0, teacher_every=2, actor_lr=3e-3,
    )  # fmt: skip
    trainer = algos.make_trainer(cfg, PARAMS)
    init, update = jax.jit(trainer.init), jax.jit(trainer.update)
    key = jax.random.PRNGKey(SEED)
    runner = update(init(key))[0]
    n = cfg.num_envs
    want = np.repeat(np.arange(cfg.rollout_steps) % 2 == 0, n).astype(np.float32)
    np.testing.assert_array_equal(runner.buffer.data.labelled[: want.size], want)
    unlabelled = ~want.astype(bool)
    assert np.all(np.asarray(runner.buffer.data.teach_uav[: want.size][unlabelled]) == 0)
    assert np.any(np.asarray(runner.buffer.data.teach_mu[0][: want.size][~unlabelled]) > 0)

    def trained(bc_coef: float):
        r = init(key, {**cfg.hyper(), "bc_coef": jnp.float32(bc_coef)})
        for _ in range(10):
            r, _ = update(r)
        return r

    kicked = trained(1.0)
    held = jax.tree_util.tree_map(lambda x: x[: kicked.buffer.capacity], kicked.buffer.data)

    @jax.jit
    def error(w):
        mu = trainer.nets.actor_mu.apply(w["actor_mu"], observations.flat(held.mu_obs))
        uav_obs = jax.vmap(maddpg.uav_obs_after, in_axes=(0, 0, 0, None))(
            held.uav_own, held.mu_obs, held.mu, PARAMS
        )
        y = trainer.nets.actor_uav.apply(w["actor_uav"], observations.flat(uav_obs))["x"]
        return sum(maddpg.imitation(cfg, held, mu, y))

    start = float(error(init(key).weights))
    kick, plain = float(error(kicked.weights)), float(error(trained(0.0).weights))
    assert kick < 0.8 * start and kick < 0.8 * plain, (start, kick, plain)


# ----------------------------------------------------------------------------- MATD3

# Every MATD3 option on, one gradient step per update (train_every = rollout_steps), the
# first after update 1 (the buffer then holds batch_size = 16 = 4 envs x 4 slots).
TD3 = dataclasses.replace(
    CFG, warmup_steps=0, batch_size=16, rollout_steps=4, train_every=4,
    twin_critics=True, target_noise=0.2, policy_delay=2,
)  # fmt: skip
SINGLE = dataclasses.replace(TD3, twin_critics=False, target_noise=0.0, policy_delay=1)


def _nets(w: dict, prefix: str) -> dict:
    return {k: v for k, v in w.items() if k.startswith(prefix)}


def _twin(w: dict, i: int) -> dict:
    """Twin i of every critic in weights `w`, the actors as they are."""
    return {**w, **jax.tree_util.tree_map(lambda x: x[i], _nets(w, "critic"))}


@pytest.fixture(scope="module")
def td3():
    """The runner states of TD3 at init and after each of its first three gradient steps,
    with their metrics (one compiled update)."""
    trainer = algos.make_trainer(TD3, PARAMS)
    update = jax.jit(trainer.update)
    runners, metrics = [jax.jit(trainer.init)(jax.random.PRNGKey(SEED))], []
    for _ in range(3):
        runner, m = update(runners[-1])
        runners.append(runner)
        metrics.append(m)
    return trainer, runners, metrics


def test_matd3_options_are_validated_and_cast_from_the_cli():
    bad = {
        "policy_delay": (0, r"policy_delay = 0; allowed: an integer >= 1 and <= 2147483647"),
        "target_noise": (-0.1, r"target_noise = -0.1; allowed: a finite value >= 0"),
        "target_noise_clip": (1.5, r"target_noise_clip = 1.5; allowed: a finite value \[0, 1\]"),
        "twin_critics": (1, r"twin_critics = 1; allowed: True or False"),
    }
    for name, (value, msg) in bad.items():
        with pytest.raises(ValueError, match=rf"MADDPGConfig\.{msg}"):
            maddpg.MADDPGConfig(**{name: value})
    over = {"twin_critics": "true", "target_noise": "0.2", "policy_delay": "2"}
    cast = cli.cast_overrides(maddpg.MADDPGConfig, over)
    assert cast == {"twin_critics": True, "target_noise": 0.2, "policy_delay": 2}
    cfg = maddpg.MADDPGConfig(**cast)
    assert cfg.smoothing and cfg.twin_critics and cfg.policy_delay == 2


def test_matd3_defaults_leave_the_runner_state_as_before():
    """Off by default, with the runner state of plain MADDPG: no smoothing numbers among the
    traced hyperparameters, one set of weights per critic. Smoothing's numbers are traced
    (configs that differ in them share a compilation), its being on is not."""
    cfg = maddpg.MADDPGConfig()
    assert (cfg.twin_critics, cfg.target_noise, cfg.target_noise_clip, cfg.policy_delay) == (
        False, 0.0, 0.5, 1,
    )  # fmt: skip
    extra = {"explore_after", "warmup_steps", "noise_decay_steps"}
    assert set(SINGLE.hyper()) == {*maddpg.HYPER, *extra}
    assert set(TD3.hyper()) == {*maddpg.HYPER, *maddpg.SMOOTHING, *extra}
    assert maddpg.RunnerState._fields == (
        "weights", "target", "opt_state", "buffer", "env_state", "stats", "hyper", "key",
        "update",
    )  # fmt: skip
    plain, twin = (training.runner_template(c, PARAMS) for c in (SINGLE, TD3))
    critic = jax.eval_shape(
        lambda: QCritic(SINGLE.hidden).init(
            jax.random.PRNGKey(0),
            jnp.zeros(plain.weights["critic_uav"]["params"]["state"]["kernel"].shape[:1]),
            jnp.zeros((M, 2 + K)),
            jnp.zeros(plain.weights["critic_uav"]["params"]["own"]["kernel"].shape[:1]),
        )
    )
    shapes = lambda t: [x.shape for x in jax.tree_util.tree_leaves(t)]  # noqa: E731
    assert shapes(plain.weights["critic_uav"]) == shapes(critic)
    assert shapes(twin.weights["critic_uav"]) == [(2, *s) for s in shapes(critic)]
    tree = jax.tree_util.tree_structure
    assert tree(plain.weights["critic_uav"]) == tree(critic) == tree(twin.weights["critic_uav"])
    assert shapes(plain.weights["actor_mu"]) == shapes(twin.weights["actor_mu"])
    same = dataclasses.replace(TD3, target_noise=0.05, target_noise_clip=0.3)
    assert same.compile_key() == TD3.compile_key() != SINGLE.compile_key()
    assert dataclasses.replace(TD3, target_noise=0.0).compile_key() != TD3.compile_key()


def test_twin_critics_are_independent_and_the_first_is_the_single_critic(td3):
    """The twins start apart; the first is the critic the same seed gives without twins,
    the actors are those without, and the targets start as copies."""
    twin = td3[1][0]
    one = jax.jit(algos.make_trainer(SINGLE, PARAMS).init)(jax.random.PRNGKey(SEED))
    for name in ("critic_mu", "critic_uav"):
        w = twin.weights[name]
        first, second = (jax.tree_util.tree_leaves(_twin(twin.weights, i)[name]) for i in (0, 1))
        # Every initialised kernel differs between the twins (the biases start at 0 in both).
        assert all(
            not np.array_equal(a, b) for a, b in zip(first, second, strict=True) if np.any(a)
        ), name
        assert _leaves_equal(_twin(twin.weights, 0)[name], one.weights[name])
        assert _leaves_equal(twin.target[name], w)
    assert _leaves_equal(_nets(twin.weights, "actor"), _nets(one.weights, "actor"))


def test_td_target_takes_the_smaller_twin_by_hand():
    r, q = jnp.array([1.0, 2.0]), jnp.array([[3.0, -1.0], [2.0, 4.0]])
    np.testing.assert_allclose(maddpg.td_target(TD3, r, 0.5, q), [1 + 0.5 * 2, 2 + 0.5 * -1])
    np.testing.assert_allclose(maddpg.td_target(SINGLE, r, 0.5, q[0]), [1 + 0.5 * 3, 2 - 0.5])


@pytest.fixture(scope="module")
def targets(td3):
    """Critic targets on one replay minibatch of the trained TD3 runner, in one program:
    the twins' (without smoothing), each target critic's own Q' alone (rewards 0, gamma 1,
    so y = Q' exactly), and with smoothing at the runner's noise, at noise 0 and without;
    twin 2 of each target critic moved so that the twins cross (below)."""
    trainer, runners, _ = td3
    runner = runners[-1]
    batch = runner.buffer.sample(jax.random.PRNGKey(1), 16)
    no_noise = dataclasses.replace(TD3, target_noise=0.0)

    @jax.jit
    def compute(target, hyper, b, key):
        y = lambda cfg, t, h, bb: maddpg.critic_targets(  # noqa: E731
            trainer.nets, cfg, PARAMS, t, h, bb, key
        )
        zero = b._replace(reward_mu=jnp.zeros_like(b.reward_mu), reward_uav=0 * b.reward_uav)
        ones = {**hyper, "gamma": 1.0, "gamma_mu": 1.0}
        single = dataclasses.replace(no_noise, twin_critics=False)
        alone = [y(single, _twin(target, i), ones, zero) for i in (0, 1)]
        return {
            "twin": y(no_noise, target, hyper, b),
            "q": alone,
            "smooth": y(TD3, target, hyper, b),
            "smooth0": y(TD3, target, {**hyper, "target_noise": 0.0}, b),
            "hyper": hyper,
        }

    def run(target):
        return jax.device_get(compute(target, runner.hyper, batch, jax.random.PRNGKey(2)))

    # Fresh twins can differ by about a constant, one the smaller everywhere: twin 2's
    # output is moved by the median gap (its head's bias) so that each is smaller somewhere.
    (q1_mu, q1_uav), (q2_mu, q2_uav) = run(runner.target)["q"]
    gaps = {"critic_mu": np.median(q1_mu - q2_mu), "critic_uav": np.median(q1_uav - q2_uav)}
    head = ("MLP_0", f"Dense_{len(TD3.hidden) - 1}", "bias")

    def moved(name, w):
        at_head = lambda p: tuple(getattr(k, "key", None) for k in p[-3:]) == head  # noqa: E731
        return jax.tree_util.tree_map_with_path(
            lambda p, x: x.at[1].add(gaps[name]) if at_head(p) else x, w
        )

    return batch, run({**runner.target, **{n: moved(n, runner.target[n]) for n in gaps}})


def test_twin_target_is_reward_plus_gamma_times_the_smaller_target_q(targets):
    """y = r + gamma min(Q1', Q2') by hand from each target critic's own Q', and each twin is
    the smaller one somewhere (so the minimum is taken per entry, not of one critic)."""
    b, t = targets
    (q1_mu, q1_uav), (q2_mu, q2_uav) = t["q"]
    h = t["hyper"]
    for r, gamma, q1, q2, y in (
        (b.reward_mu, h["gamma_mu"], q1_mu, q2_mu, t["twin"][0]),
        (b.reward_uav, h["gamma"], q1_uav, q2_uav, t["twin"][1]),
    ):
        assert np.any(q1 < q2) and np.any(q2 < q1)
        np.testing.assert_allclose(y, np.asarray(r) + gamma * np.minimum(q1, q2), rtol=1e-6)


def test_target_smoothing_at_noise_0_is_no_smoothing_and_otherwise_moves_the_target(targets):
    _, t = targets
    for i in (0, 1):
        np.testing.assert_array_equal(t["smooth0"][i], t["twin"][i])
        assert not np.allclose(t["smooth"][i], t["twin"][i])


def test_smoothing_noise_stays_within_its_clip_and_the_action_range():
    @jax.jit
    def smooth(x, noise, clip):
        h = {"target_noise": noise, "target_noise_clip": clip}
        return maddpg.smoothed(TD3, h, jax.random.PRNGKey(3), x)

    x = jnp.full((20_000,), 0.5)
    wide = np.asarray(smooth(x, 5.0, 0.1)) - 0.5  # almost every draw beyond the clip
    assert np.all(np.abs(wide) <= 0.1 + 1e-7)
    np.testing.assert_allclose([wide.min(), wide.max()], [-0.1, 0.1], rtol=1e-5)
    narrow = np.asarray(smooth(x, 0.05, 0.5)) - 0.5  # the clip at 10 std: Gaussian
    np.testing.assert_allclose([narrow.mean(), narrow.std()], [0.0, 0.05], atol=1e-3)
    edge = np.asarray(smooth(jnp.full((1000,), 0.98), 0.2, 0.5))
    assert edge.max() == 1.0 and edge.min() >= 0.98 - 0.5
    assert maddpg.smoothed(SINGLE, {}, jax.random.PRNGKey(3), x) is x  # off: untouched


def test_policy_delay_2_moves_the_actors_and_targets_every_second_critic_step(td3):
    """After gradient steps 1 and 3 the critics have moved and the actors (weights and Adam
    state) and every target network have not; after step 2 all have, the targets by one
    Polyak step towards the online networks."""
    _, (r0, r1, r2, r3), metrics = td3
    assert [float(m["charts/gradient_steps"]) for m in metrics] == [1.0, 1.0, 1.0]
    for before, after, policy in ((r0, r1, False), (r1, r2, True), (r2, r3, False)):
        for name in ("critic_mu", "critic_uav"):
            assert not _leaves_equal(after.weights[name], before.weights[name]), name
        for name in ("actor_mu", "actor_uav"):
            moved = not _leaves_equal(after.weights[name], before.weights[name])
            adam = after.opt_state.inner_states[name], before.opt_state.inner_states[name]
            assert moved == policy and _leaves_equal(*adam) != policy, name
        assert _leaves_equal(after.target, before.target) != policy
    want = maddpg.soft_update(r2.weights, r1.target, float(TD3.tau))
    for got, w in zip(*map(jax.tree_util.tree_leaves, (r2.target, want)), strict=True):
        np.testing.assert_allclose(got, w, rtol=1e-6, atol=1e-7)


def test_after_motion_is_the_env_next_position_seen_from_target_and_mus():
    """`critic_after_motion`: the offsets after_motion gives are those from the position the
    env's own step (eq. (31)) puts the UAV in; a velocity command straight at the target
    shortens the offset; without the option the feature is empty."""
    cfg = dataclasses.replace(CFG, uav_motion="velocity", critic_after_motion=True)

    @jax.jit
    def compute(seeds):
        _, state = env.reset(jax.random.PRNGKey(seeds[0]), PARAMS)
        acts = mdp.random_actions(jax.random.PRNGKey(seeds[1]), PARAMS)
        obs = observations.uav_observation(state, acts.mu, PARAMS)
        y = jax.random.uniform(jax.random.PRNGKey(seeds[2]), (M, 2 + K))
        feat = maddpg.after_motion(cfg, y, obs, PARAMS)
        step = env.Actions(acts.mu, actions.uav_action(cfg, y, obs, PARAMS))
        _, nxt, _, _, _ = env.step_env(jax.random.PRNGKey(seeds[3]), state, step, PARAMS)
        # Velocity command v* = v_max * (p - q)/|p - q| ([0, 1] units 0.5 + 0.5 v*/v_max).
        d = state.target_pos - state.uav_pos
        toward = 0.5 + 0.5 * d / jnp.linalg.norm(d, axis=-1, keepdims=True)
        y_to = y.at[:, :2].set(toward)
        feat_to = maddpg.after_motion(cfg, y_to, obs, PARAMS)
        off = maddpg.after_motion(CFG, y, obs, PARAMS)
        return feat, nxt.uav_pos, state, obs, feat_to, off

    feat, q_next, state, obs, feat_to, off = jax.device_get(compute(np.array([3, 4, 5, 6])))
    X = PARAMS.area_side_m
    assert feat.shape == (M, 3 + 3 * K) and off.shape == (M, 0)
    np.testing.assert_allclose(feat[:, :2], (state.target_pos - q_next) / X, atol=1e-6)
    np.testing.assert_allclose(feat[:, 2], np.linalg.norm(feat[:, :2], axis=-1), atol=1e-6)
    served = np.asarray(obs.mus.served)  # [M, K]
    want_mus = served[..., None] * (np.asarray(obs.mus.position) - q_next[:, None, :] / X)
    np.testing.assert_allclose(feat[:, 3 : 3 + 2 * K], want_mus.reshape(M, 2 * K), atol=1e-6)
    np.testing.assert_allclose(
        feat[:, 3 + 2 * K :], served * np.linalg.norm(want_mus, axis=-1), atol=1e-6
    )
    # Flying at the target: the offset after the slot is shorter than before it.
    before = np.linalg.norm(state.target_pos - state.uav_pos, axis=-1) / X
    assert np.all(feat_to[:, 2] < before)
