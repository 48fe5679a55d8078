"""The multi-agent MDP of Sec. III-A: API, rewards (eqs. (40)-(48)), two-phase observations,
auto-reset, determinism, batching and the per-UAV cap.

Every step runs through one jitted program (`_PLAY`) on one fixed tiny shape (M = 2 UAVs,
K = 4 MUs, 2x2 antennas); states and actions are built by hand with the exact dtypes that
`step` returns, so nothing recompiles. Expected values are worked out by hand in the
comments, or recomputed from the reported info with the paper's formulas in numpy.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import env, observations, rewards, scenarios, slot
from uav_iscc.physics.compute import Task

P = scenarios.get("tiny", uav_antennas=2, mu_antennas=2)
K, M = P.num_mus, P.num_uavs  # 4, 2
X = P.area_side_m  # 1000 m
E1 = 2.0 - math.exp(-1.0)  # P(x, zeta, eta) one eta past the limit: 1.6321205588

# Four MUs on a 200 m square; their mean is (200, 200).
MUS = [(100.0, 100.0), (300.0, 100.0), (100.0, 300.0), (300.0, 300.0)]

MU_KEYS = "e_loc e_dc e_off e_mu t_loc t_dc t_off t_dd t_com latency rate latency_violation"
UAV_KEYS = "e_fly e_con e_dd e_rad e_uav r_rad radar_violation collision boundary_violation"


def _play(key, state, actions, params):
    """step(key), step_env(k_step) and reset(k_reset), with step's own key split."""
    k_step, k_reset = jax.random.split(key)
    return (
        env.step(key, state, actions, params),
        env.step_env(k_step, state, actions, params),
        env.reset(k_reset, params),
    )


_PLAY = jax.jit(_play)
_RESET = jax.jit(env.reset)
_UAV_OBS = jax.jit(lambda s, mu, p: observations.flat(observations.uav_observation(s, mu, p)))
_OBSERVE = jax.jit(lambda s, p: flat_obs(observations.observe(s, p)))
_FLAT_OBS = jax.jit(lambda obs: flat_obs(obs))  # `observations.flat` would run op by op
_FEATURES = jax.jit(observations.task_features, static_argnums=1)


def flat_obs(obs: observations.Observations) -> observations.Observations:
    """Both observations as the flat vectors actors see (`observations.flat`)."""
    return observations.Observations(observations.flat(obs.mu), observations.flat(obs.uav))


# The paper's flat layout (`observations.flat` with the optional parts off): UAV rows are the own
# part, 7 + 2 (M - 1) wide, then 10 per MU (served, position, task (5), rho, eta).
UAV_OWN = 7 + 2 * (M - 1)
PER_MU = 10
N_ENVS = 3


@functools.cache
def obs_sizes() -> tuple[int, int]:
    """(MU_SIZE, UAV_SIZE), `observations.obs_sizes(P)`: it runs op by op, so not at import."""
    return observations.obs_sizes(P)


def _batch(key, states, actions, params):
    """batch_step and batch_reset (N_ENVS environments) in one program: one compile."""
    return env.batch_step(key, states, actions, params), env.batch_reset(key, params, N_ENVS)


_BATCH = jax.jit(_batch)
KEY = jax.random.PRNGKey(7)


# --------------------------------------------------------------------------- helpers


def f32(x, shape) -> jax.Array:
    return jnp.asarray(np.broadcast_to(np.asarray(x, np.float32), shape).copy())


def strong(tree):
    """Same values, non-weak dtypes (as `step` returns them), so jit does not recompile."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)), tree)


def to_np(tree):
    return jax.tree_util.tree_map(np.asarray, tree)


def make_state(
    uav_pos,
    mu_pos=MUS,
    *,
    uav_vel=0.0,
    target_pos=None,
    bits=1e6,
    cpb=1000.0,
    jk=200.0,
    ratio=0.5,
    deadline=1.0,
    j_uav=100.0,
    t=0,
    last=None,
) -> env.EnvState:
    """A hand-built state; targets default to right below the UAVs."""
    target_pos = uav_pos if target_pos is None else target_pos
    if last is None:
        last = env.MUAction(jnp.zeros(K, jnp.int32), f32(0.0, (K,)), f32(0.0, (K,)))
    return env.EnvState(
        t=jnp.asarray(t, jnp.int32),
        uav_pos=f32(uav_pos, (M, 2)),
        uav_vel=f32(uav_vel, (M, 2)),
        target_pos=f32(target_pos, (M, 2)),
        mu_pos=f32(mu_pos, (K, 2)),
        mu_speed=f32(2.0, (K,)),
        mu_dir=f32(0.0, (K,)),
        mu_mean_dir=f32(0.0, (K,)),
        task=Task(
            f32(bits, (K,)), f32(cpb, (K,)), f32(jk, (K,)), f32(ratio, (K,)), f32(deadline, (K,))
        ),
        uav_decompress_cycles=f32(j_uav, (M,)),
        last_mu_action=last,
    )


def make_actions(assoc, rho=0.0, eta=0.0, accel=0.0, cpu=1.0) -> env.Actions:
    return env.Actions(
        env.MUAction(jnp.asarray(np.asarray(assoc, np.int32)), f32(rho, (K,)), f32(eta, (K,))),
        env.UAVAction(f32(accel, (M, 2)), f32(cpu, (M, K))),
    )


def play(state, actions, params=P, key=KEY):
    """(step outputs, step_env outputs, reset outputs) as numpy trees."""
    return to_np(_PLAY(key, state, actions, params))


def pen(x, zeta, eta):
    """P(x, zeta, eta) = 2 - exp(-max((x - zeta)/eta, 0)), model notes item 17."""
    return 2.0 - np.exp(-np.maximum((np.asarray(x, np.float64) - zeta) / eta, 0.0))


def alpha_of(assoc) -> np.ndarray:
    """alpha_{k,m} as [M, K] from the MU choices (no cap): assoc = m + 1 -> UAV m."""
    a = np.asarray(assoc)
    return (a[None, :] == np.arange(1, M + 1)[:, None]).astype(np.float64)


def mu_reward_np(state, info, assoc, p=P):
    """Eq. (40): r_k = -(omega sum_m alpha_km e_m + e_k) P(latency_k, T_k, T_k)."""
    alpha = alpha_of(assoc)
    base = p.omega * (alpha.T @ info["e_uav"]) + info["e_mu"]
    d = np.asarray(state.task.deadline)
    return -base * pen(info["latency"], d, d)


def uav_reward_np(state, next_uav_pos, info, assoc, p=P):
    """Eq. (44) with penalties (45)-(48), written out independently of rewards.rewards."""
    alpha = alpha_of(assoc)
    mu_pos = np.asarray(state.mu_pos, np.float64)
    d = np.asarray(state.task.deadline)
    p_lat = pen(info["latency"], d, d)
    out = np.zeros(M)
    for m in range(M):
        mine = alpha[m] > 0
        if mine.any():
            e_bar = info["e_mu"][mine].mean() + p.varpi * info["e_uav"][m]
            centroid = mu_pos[mine].mean(axis=0)
            p_t = p_lat[mine].mean()
        else:  # a UAV with no MUs: no MU energy, centroid of all MUs, no latency penalty
            e_bar = p.varpi * info["e_uav"][m]
            centroid = mu_pos.mean(axis=0)
            p_t = 1.0
        p_dist = pen(np.linalg.norm(next_uav_pos[m] - centroid), p.d_th_m, p.area_side_m)
        p_c = 1.0
        for i in range(M):
            if i != m:
                d_mi = np.linalg.norm(next_uav_pos[m] - next_uav_pos[i])
                p_c += pen(p.d_min_m - d_mi, 0.0, p.d_min_m) - 1.0
        p_o = 1.0 + info["overshoot"][m] / p.v_max_mps
        p_r = 1.0 + max(p.r_rad_min_bps - info["r_rad"][m], 0.0) / p.r_rad_min_bps
        out[m] = -(p.k1 * e_bar + p.k2 * p_dist) * p_t * p_o * p_c * p_r
    return out


def assert_tree_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def assert_tree_close(a, b, rtol=1e-5):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if x.dtype.kind in "biu":
            np.testing.assert_array_equal(x, y)
        else:
            np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-6)


# A generic slot: UAV 0 serves MUs 0 and 2, UAV 1 serves MU 1, MU 3 is local; UAVs move.
GEN_STATE = make_state(
    [(250.0, 220.0), (600.0, 400.0)],
    uav_vel=[(3.0, -4.0), (-10.0, 0.0)],
    target_pos=[(200.0, 300.0), (700.0, 700.0)],
    bits=[0.6e6, 1.2e6, 1.0e6, 1.4e6],
    cpb=[600.0, 1400.0, 900.0, 1100.0],
    ratio=[0.2, 0.3, 0.4, 0.5],
    deadline=[0.7, 0.8, 0.9, 1.0],
    j_uav=[60.0, 140.0],
)
GEN_ASSOC = [1, 2, 1, 0]
GEN_ACTIONS = make_actions(
    GEN_ASSOC,
    rho=[0.3, 0.9, 0.6, 0.5],
    eta=[0.2, 1.0, 0.0, 0.7],
    accel=[(2.0, 1.0), (0.0, -3.0)],
    cpu=[[0.4, 1.0, 0.8, 1.0], [0.0, 0.7, 1.0, 0.3]],
)


# --------------------------------------------------------------------------- 1. API


def test_reset_shapes_and_initial_state():
    obs, state = _RESET(KEY, P)
    obs, state = to_np(_FLAT_OBS(obs)), to_np(state)
    MU_SIZE, UAV_SIZE = obs_sizes()
    # (38): 1 index + 5 task + 2 own position + 2 per UAV = 8 + 2*2 = 12.
    assert MU_SIZE == 12 and obs.mu.shape == (K, 12)
    # (42): 1 + 2 pos + 2 vel + 2 target + 2 per other UAV + 10 per MU = 7 + 2 + 40 = 49.
    assert UAV_SIZE == 49 and obs.uav.shape == (M, 49)
    assert state.t == 0
    assert np.all((state.uav_pos >= 0) & (state.uav_pos <= X))
    assert np.all((state.mu_pos >= 0) & (state.mu_pos <= X))
    assert np.linalg.norm(state.uav_pos[0] - state.uav_pos[1]) >= P.d_min_m
    np.testing.assert_array_equal(state.uav_vel, 0.0)
    assert np.all((state.task.bits >= P.task_bits_min) & (state.task.bits <= P.task_bits_max))
    assert np.all(
        (state.task.deadline >= P.deadline_min_s) & (state.task.deadline <= P.deadline_max_s)
    )
    # No association yet: every MU slot of the UAV observation is empty.
    np.testing.assert_array_equal(obs.uav[:, 9:], 0.0)
    assert np.all(np.isfinite(obs.mu)) and np.all(np.isfinite(obs.uav))


def test_reset_state_has_the_dtypes_step_returns():
    """A reset state must type-match a stepped one, or jit(step) compiles twice per shape
    (once for the first slot of an episode, once for every later slot)."""
    _, state = _RESET(KEY, P)
    start = make_state([(100.0, 100.0), (900.0, 900.0)])
    (_, nxt, *_), _, _ = _PLAY(KEY, start, make_actions([0] * K), P)

    def avals(tree):
        return jax.tree_util.tree_map(lambda x: (x.dtype, x.shape, x.aval.weak_type), tree)

    assert avals(state) == avals(nxt)


def test_step_returns_and_info_keys():
    (obs, nxt, rew, done, info), _, _ = play(GEN_STATE, GEN_ACTIONS)
    assert isinstance(obs, observations.Observations) and isinstance(rew, rewards.Rewards)
    assert isinstance(obs.mu, observations.MUObservation) and isinstance(
        obs.uav, observations.UAVObservation
    )
    assert isinstance(nxt, env.EnvState)
    obs = to_np(_FLAT_OBS(obs))
    MU_SIZE, UAV_SIZE = obs_sizes()
    assert obs.mu.shape == (K, MU_SIZE) and obs.uav.shape == (M, UAV_SIZE)
    assert rew.mu.shape == (K,) and rew.uav.shape == (M,)
    assert done.shape == () and done.dtype == np.bool_
    for name in MU_KEYS.split():
        assert info[name].shape == (K,), name
    for name in UAV_KEYS.split():
        assert info[name].shape == (M,), name
    assert info["objective"].shape == ()
    for name in ["latency_violation", "radar_violation", "collision", "boundary_violation"]:
        assert info[name].dtype == np.bool_, name
    assert nxt.t == 1
    for leaf in jax.tree_util.tree_leaves((obs, rew, info)):
        assert np.all(np.isfinite(leaf))


def test_info_totals_are_consistent():
    """e_k (28) = e_loc + e_dc + e_off; e_m (36) = e_fly + e_dd + e_con + e_rad; latency (24)
    = t_dc + max(t_loc, t_off + t_dd + t_com); objective (P:OB) = omega sum e_m + sum e_k."""
    _, (_, _, _, _, i), _ = play(GEN_STATE, GEN_ACTIONS)
    np.testing.assert_allclose(i["e_mu"], i["e_loc"] + i["e_dc"] + i["e_off"], rtol=1e-6)
    np.testing.assert_allclose(
        i["e_uav"], i["e_fly"] + i["e_dd"] + i["e_con"] + i["e_rad"], rtol=1e-6
    )
    edge = i["t_off"] + i["t_dd"] + i["t_com"]
    np.testing.assert_allclose(i["latency"], i["t_dc"] + np.maximum(i["t_loc"], edge), rtol=1e-6)
    np.testing.assert_allclose(
        i["objective"], P.omega * i["e_uav"].sum() + i["e_mu"].sum(), rtol=1e-6
    )
    np.testing.assert_array_equal(
        i["latency_violation"], i["latency"] > np.asarray(GEN_STATE.task.deadline) * (1 + 1e-6)
    )
    # e_off (27) = P_k t_off and t_off (21) = tau D / R with tau = rho (eta beta + 1 - eta).
    np.testing.assert_allclose(i["e_off"], P.mu_power_w * i["t_off"], rtol=1e-6)
    task = to_np(GEN_STATE.task)
    rho, eta = np.array([0.3, 0.9, 0.6, 0.0]), np.array([0.2, 1.0, 0.0, 0.0])  # MU 3 local
    tau = rho * (eta * task.ratio + 1 - eta)
    sent = tau > 0
    np.testing.assert_allclose(
        i["t_off"][sent], (tau * task.bits)[sent] / i["rate"][sent], rtol=1e-5
    )
    assert i["t_off"][3] == 0.0 and i["rate"][3] == 0.0


# --------------------------------------------------------------------------- 2. rewards


def test_penalty_function_values():
    penalty = jax.jit(rewards.penalty)  # one compile per shape instead of op by op
    # Inside the limit (x <= zeta) the penalty is exactly 1.
    assert float(penalty(0.5, 1.0, 1.0)) == 1.0
    assert float(penalty(1.0, 1.0, 1.0)) == 1.0
    assert float(penalty(-50.0, 0.0, 3.0)) == 1.0
    # x = zeta + eta: 2 - e^-1 = 1.6321206.
    np.testing.assert_allclose(penalty(2.0, 1.0, 1.0), E1, rtol=1e-6)
    np.testing.assert_allclose(penalty(450.0, 350.0, 100.0), E1, rtol=1e-6)
    # x = zeta + 3 eta: 2 - e^-3 = 1.9502129; far outside it tends to 2.
    np.testing.assert_allclose(penalty(2.5, 1.0, 0.5), 2 - math.exp(-3), rtol=1e-6)
    np.testing.assert_allclose(penalty(1e9, 1.0, 1.0), 2.0, rtol=1e-6)
    # Continuous: just past the limit it is barely above 1 (a ceiling would jump to 2 - e^-1).
    assert 1.0 < float(penalty(1.001, 1.0, 1.0)) < 1.0011
    # Vectorised.
    np.testing.assert_allclose(
        penalty(np.array([0.0, 1.0, 2.0], np.float32), 1.0, 1.0), [1.0, 1.0, E1], rtol=1e-6
    )


def test_unassociated_mu_computes_locally_and_its_latency_counts():
    # MU 0: assoc 0 but asks rho 0.7, eta 0.4 -> forced local. D = 1e6, C = 500, T = 1 s:
    #   f = min(1e9, 1e6*500/1) = 5e8 Hz; t_loc = 5e8/5e8 = 1.0 s (on the deadline, P = 1);
    #   e_loc = 1e-27 * 5e8 * (5e8)^2 = 0.125 J; r = -0.125.
    # MU 1: assoc 0, D = 1.5e6, C = 1000, T = 0.75 s: 1.5e9 cycles need 2e9 Hz > f_max, so
    #   f = 1e9, t_loc = 1.5 s, e_loc = 1e-27 * 1.5e9 * 1e18 = 1.5 J;
    #   P(1.5, 0.75, 0.75) = 2 - e^-1, r = -1.5 (2 - e^-1) = -2.4481808.
    state = make_state(
        [(200.0, 200.0), (800.0, 800.0)],
        bits=[1e6, 1.5e6, 1e6, 1e6],
        cpb=[500.0, 1000.0, 1000.0, 1000.0],
        deadline=[1.0, 0.75, 1.0, 1.0],
    )
    actions = make_actions([0, 0, 1, 2], rho=[0.7, 1.0, 0.5, 0.5], eta=[0.4, 1.0, 0.5, 0.5])
    (_, _, rew, _, info), _, _ = play(state, actions)
    for k in (0, 1):
        assert info["rho"][k] == 0.0 and info["eta"][k] == 0.0
        assert info["e_off"][k] == 0.0 and info["t_off"][k] == 0.0 and info["rate"][k] == 0.0
        assert info["e_dc"][k] == 0.0 and info["t_com"][k] == 0.0 and info["t_dd"][k] == 0.0
        np.testing.assert_array_equal(info["alpha"][:, k], 0.0)
    np.testing.assert_allclose(info["f_mu"][:2], [5e8, 1e9], rtol=1e-6)
    np.testing.assert_allclose(info["latency"][:2], [1.0, 1.5], rtol=1e-6)
    np.testing.assert_allclose(info["e_loc"][:2], [0.125, 1.5], rtol=1e-5)
    np.testing.assert_allclose(rew.mu[:2], [-0.125, -1.5 * E1], rtol=1e-5)
    assert not info["latency_violation"][0] and info["latency_violation"][1]


def test_edge_computing_chain_by_hand():
    """UAV 0 serves MUs 0 and 1 (right below it), rho = eta = 0.5, D = 1e6, C = 1000,
    J = 200, beta = 0.5, T = 1 s, J_m = 100. Worked out by hand:

    - CPU shares: UAV 0 asks 1.0 for all four MUs but only its two count, sum 2 -> scaled
      by 1/2: f^e = 10 GHz / 2 = 5e9 Hz each (an unpaired MU's request takes nothing).
    - DVFS (item 12): the local branch dominates (t_e = t_off + 0.105 s < t_loc), so
      f_k = D (rho eta J + (1 - rho) C)/T = 1e6 (0.25*200 + 0.5*1000) = 5.5e8 Hz;
      t_loc = 0.5e9/5.5e8 = 0.9090909 s, t_dc = 0.5e8/5.5e8 = 0.0909091 s (sum = T).
      e_loc = 1e-27 * 5e8 * (5.5e8)^2 = 0.15125 J, e_dc = 1e-27 * 5e7 * 3.025e17 = 0.015125 J.
    - Edge: t_com = 0.5e9/5e9 = 0.1 s, t_dd = 0.25e6*100/5e9 = 0.005 s;
      e_con = 1e-27 * (5e9)^2 * 0.5e9 = 12.5 J per MU, e_dd = 1e-27 * 2.5e19 * 2.5e7 = 0.625 J.
    - Hover: ||v|| = 0, so e_fly = P1 + P2 = 59.03 + 79.07 = 138.10 J.
    - MUs 2, 3 local: f = min(1e9, 1e9) = 1e9, t_loc = 1 s, e_loc = 1e-27 * 1e9 * 1e18 = 1 J.
    """
    state = make_state(
        [(500.0, 500.0), (900.0, 100.0)], mu_pos=[(500.0, 500.0)] * 2 + [(100.0, 900.0)] * 2
    )
    actions = make_actions([1, 1, 0, 0], rho=[0.5, 0.5, 0.9, 0.9], eta=0.5, cpu=1.0)
    (_, _, rew, _, i), _, _ = play(state, actions)
    np.testing.assert_allclose(i["f_edge"][:2], [5e9, 5e9], rtol=1e-6)
    np.testing.assert_allclose(i["f_mu"], [5.5e8, 5.5e8, 1e9, 1e9], rtol=1e-6)
    np.testing.assert_allclose(i["t_loc"], [1 / 1.1, 1 / 1.1, 1.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(i["t_dc"][:2], [0.1 / 1.1] * 2, rtol=1e-5)
    np.testing.assert_allclose(i["e_loc"], [0.15125, 0.15125, 1.0, 1.0], rtol=1e-5)
    np.testing.assert_allclose(i["e_dc"], [0.015125, 0.015125, 0.0, 0.0], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(i["t_com"][:2], [0.1, 0.1], rtol=1e-5)
    np.testing.assert_allclose(i["t_dd"][:2], [0.005, 0.005], rtol=1e-5)
    np.testing.assert_allclose(i["e_con"], [25.0, 0.0], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(i["e_dd"], [1.25, 0.0], rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(i["e_fly"], [138.10, 138.10], rtol=1e-5)
    # t_off = tau D / R, tau = 0.5 (0.5*0.5 + 0.5) = 0.375.
    np.testing.assert_allclose(i["t_off"][:2], 0.375e6 / i["rate"][:2], rtol=1e-5)
    lat = 0.1 / 1.1 + np.maximum(1 / 1.1, i["t_off"][:2] + 0.105)
    np.testing.assert_allclose(i["latency"][:2], lat, rtol=1e-5)
    np.testing.assert_allclose(rew.mu, mu_reward_np(state, i, [1, 1, 0, 0]), rtol=1e-5)


def test_full_offload_with_compression_is_on_time():
    """Model notes item 12 (corrected DVFS) through the env: MUs 0, 1 right below UAV 0,
    rho = 1, eta = 0.5, D = 1e6, C = 1000, J = 200, beta = 0.5, T = 1 s, J_m = 100, CPU
    requests 1 each -> f^e = 5e9 Hz: t_com = 1e9/5e9 = 0.2 s, t_dd = 0.5e6*100/5e9 = 0.01 s,
    tau = 0.75, t_off = 0.75e6/R, t_e = t_off + 0.21 s. The MU compresses c_dc = 0.5e6*200
    = 1e8 cycles at f = max(1e8/1, 1e8/(1 - t_e)) = 1e8/(1 - t_e): t_dc = 1 - t_e, so the
    latency is exactly T and the task is on time (the old f = 1e8 Hz made t_dc = 1 s and the
    latency 1 + t_e). e_dc = 1e-27 * 1e8 * f^2."""
    state = make_state(
        [(500.0, 500.0), (900.0, 100.0)], mu_pos=[(500.0, 500.0)] * 2 + [(100.0, 900.0)] * 2
    )
    actions = make_actions([1, 1, 0, 0], rho=[1.0, 1.0, 0.0, 0.0], eta=0.5, cpu=1.0)
    (_, _, _, _, i), _, _ = play(state, actions)
    t_e = 0.75e6 / i["rate"][:2] + 0.21
    assert np.all(t_e < 0.9)
    np.testing.assert_allclose(i["f_mu"][:2], 1e8 / (1.0 - t_e), rtol=1e-5)
    np.testing.assert_allclose(i["t_dc"][:2], 1.0 - t_e, rtol=1e-5)
    np.testing.assert_allclose(i["latency"][:2], 1.0, rtol=1e-6)
    assert not i["latency_violation"][:2].any()
    np.testing.assert_allclose(i["e_dc"][:2], 1e-27 * 1e8 * (1e8 / (1.0 - t_e)) ** 2, rtol=1e-4)


def test_mu_reward_eq40_recomputed():
    (_, _, rew, _, info), _, _ = play(GEN_STATE, GEN_ACTIONS)
    np.testing.assert_allclose(info["alpha"], alpha_of(GEN_ASSOC))
    np.testing.assert_allclose(rew.mu, mu_reward_np(GEN_STATE, info, GEN_ASSOC), rtol=1e-5)
    # The MU's share of its UAV's energy is weighted by omega: doubling omega adds exactly
    # omega * e_m * P_T once more to the MU's loss (same key, so the same slot).
    (_, _, rew2, _, _), _, _ = play(GEN_STATE, GEN_ACTIONS, P.replace(omega=2 * P.omega))
    d = np.asarray(GEN_STATE.task.deadline)
    extra = P.omega * (alpha_of(GEN_ASSOC).T @ info["e_uav"]) * pen(info["latency"], d, d)
    np.testing.assert_allclose(rew2.mu - rew.mu, -extra, rtol=1e-4, atol=1e-7)


def test_uav_reward_eq44_recomputed_while_moving():
    (_, _, rew, _, info), (_, nxt, *_), _ = play(GEN_STATE, GEN_ACTIONS)
    expected = uav_reward_np(GEN_STATE, np.asarray(nxt.uav_pos, np.float64), info, GEN_ASSOC)
    np.testing.assert_allclose(rew.uav, expected, rtol=1e-5)


def test_uav_reward_hand_values_no_mus_and_centroid():
    """UAV 0 serves nobody (MUs 0, 2 local; 1, 3 go to UAV 1) and hovers at (200, 650):
    centroid of ALL MUs = (200, 200), distance 450 m, P(450, 350, 1000) = 2 - e^-0.1 =
    1.0951626; e_bar = varpi e_0 and P_T = 1. UAV 1 hovers at (300, 200), the centroid of
    MUs 1 (300, 100) and 3 (300, 300): distance 0, P_dist = 1; e_bar = mean(e_1, e_3) +
    varpi e_m. The UAVs are 461 m apart (P_C = 1), inside the area (P_O = 1)."""
    state = make_state(
        [(200.0, 650.0), (300.0, 200.0)], target_pos=[(200.0, 650.0), (300.0, 200.0)]
    )
    assoc = [0, 2, 0, 2]
    (_, _, rew, _, i), (_, nxt, *_), _ = play(state, make_actions(assoc, rho=0.5, eta=0.5))
    np.testing.assert_allclose(nxt.uav_pos, state.uav_pos)  # hovering
    p_r = 1.0 + np.maximum(P.r_rad_min_bps - i["r_rad"], 0.0) / P.r_rad_min_bps
    p_dist0 = 2.0 - math.exp(-0.1)
    expected0 = -(P.k1 * P.varpi * i["e_uav"][0] + P.k2 * p_dist0) * p_r[0]
    p_lat = pen(i["latency"], 1.0, 1.0)
    e_bar1 = 0.5 * (i["e_mu"][1] + i["e_mu"][3]) + P.varpi * i["e_uav"][1]
    expected1 = -(P.k1 * e_bar1 + P.k2 * 1.0) * 0.5 * (p_lat[1] + p_lat[3]) * p_r[1]
    np.testing.assert_allclose(rew.uav, [expected0, expected1], rtol=1e-5)
    assert not i["collision"].any() and not i["boundary_violation"].any()


@pytest.mark.parametrize(
    ("gap", "p_c"),
    [
        (1.5, 2.0 - math.exp(-0.5)),  # d_min - d = 1.5 = d_min/2 -> 1 + (1 - e^-0.5) = 1.3934693
        (0.0, 2.0 - math.exp(-1.0)),  # same point: 1 + (1 - e^-1) = 1.6321206
        (3.0, 1.0),  # exactly d_min apart: no penalty
    ],
)
def test_collision_penalty(gap, p_c):
    """(46): P_C = 1 + sum_i (P(d_min - d_mi, 0, d_min) - 1), == 1 when apart, > 1 when close."""
    state = make_state([(500.0, 500.0), (500.0 + gap, 500.0)], target_pos=[(500.0, 500.0)] * 2)
    (_, _, rew, _, i), (_, nxt, *_), _ = play(state, make_actions([0] * K))
    np.testing.assert_allclose(nxt.uav_pos, state.uav_pos)
    # No MUs: e_bar = varpi e_m and the centroid of all MUs is (200, 200); UAV 0 is
    # 300*sqrt(2) = 424.26 m from it, P_dist = 2 - exp(-0.074264) = 1.0715735.
    d_c = np.linalg.norm(np.asarray(state.uav_pos, np.float64) - 200.0, axis=1)
    p_dist = 2.0 - np.exp(-(d_c - 350.0) / 1000.0)
    assert p_dist[0] == pytest.approx(1.0715735, rel=1e-6)
    p_r = 1.0 + np.maximum(P.r_rad_min_bps - i["r_rad"], 0.0) / P.r_rad_min_bps
    base = -(P.k1 * P.varpi * i["e_uav"] + P.k2 * p_dist) * p_r
    np.testing.assert_allclose(rew.uav / base, [p_c, p_c], rtol=1e-5)
    np.testing.assert_array_equal(i["collision"], [gap < 3.0] * 2)


def test_boundary_penalty_and_stop_at_edge():
    """(47): UAV 0 at x = 999 m flying +20 m/s (= v_max), no acceleration: it wants x = 1019,
    overshoots by 19 m, P_O = 1 + 19/20 = 1.95; it stops at x = X with v_x = 0. It flies only
    1 m this slot, so its propulsion is that of 1 m/s, eq. (34) with x = 1/(2*3.6^2) = 0.038580:
    59.03 (1 + 3/14400) = 59.0423, 0.5*0.6*1.225*0.05*0.503*1 = 0.0092, and
    79.07 sqrt(sqrt(1 + x^2) - x) = 77.5597; total 136.6113 J. UAV 1 hovers: P1 + P2 = 138.10 J."""
    state = make_state(
        [(999.0, 500.0), (500.0, 500.0)],
        uav_vel=[(20.0, 0.0), (0.0, 0.0)],
        target_pos=[(999.0, 500.0), (500.0, 500.0)],
    )
    actions = make_actions([0] * K)
    (_, _, rew, _, i), (_, nxt, *_), _ = play(state, actions)
    np.testing.assert_allclose(i["overshoot"], [19.0, 0.0], atol=1e-3)
    np.testing.assert_array_equal(i["boundary_violation"], [True, False])
    np.testing.assert_allclose(nxt.uav_pos, [(1000.0, 500.0), (500.0, 500.0)], atol=1e-4)
    np.testing.assert_allclose(nxt.uav_vel, [(0.0, 0.0), (0.0, 0.0)], atol=1e-6)
    np.testing.assert_allclose(i["uav_speed"], [1.0, 0.0], atol=1e-4)
    np.testing.assert_allclose(i["e_fly"], [136.6113, 138.10], rtol=1e-5)
    expected = uav_reward_np(state, np.asarray(nxt.uav_pos, np.float64), i, [0] * K)
    np.testing.assert_allclose(rew.uav, expected, rtol=1e-5)
    # Isolate P_O: the same slot with the overshoot taken out of the recomputation.
    no_over = dict(i, overshoot=np.zeros(M))
    ratio = rew.uav / uav_reward_np(state, np.asarray(nxt.uav_pos, np.float64), no_over, [0] * K)
    np.testing.assert_allclose(ratio, [1.95, 1.0], rtol=1e-4)


def test_radar_power_rate_and_penalty_by_hand():
    """UAV 0 at (300, 500) right above its target; UAV 1 at (800, 500), its target 500 m away
    at (800, 0). Both targets lie broadside (u = 0, a = [1, 1]) and the UAVs see each other
    end-fire (u = +-1, a = [1, -1]), orthogonal for 2 antennas: MMSE removes all clutter.
    Per watt, gamma = |phi|^2 (rho/d^2)^2 W^2 / sigma^2 (echo amplitude sqrt(W), |a|^2 = W):
      UAV 0: 10^2.1 * (1e-3/4e4)^2 * 4 / 10^-9.5 = 9.9526e-4 /W
      UAV 1: 10^2.1 * (1e-3/2.9e5)^2 * 4 / 10^-9.5 = 1.8935e-5 /W
    gamma_th = (2^(2.2e4*2*2e-5) - 1)/(2*1e7*2e-5) = (2^0.88 - 1)/400 = 2.10094e-3 (eq. (18)
    with the prefactor 1/(2 T_p) = 25,000 bit/s, item 9), so
      UAV 0 needs 2.1109 W (< 10 W): the least power meeting R_min (a few % of margin
      allowed), P_R = 1, and R = 25000 log2(1 + 400 * 9.9526e-4 * P_rad);
      UAV 1 needs 111 W, gets P_max = 10 W, gamma = 1.8935e-4,
      R = 25000 log2(1 + 400*1.8935e-4) = 2633.2 bit/s, P_R = 1 + (22000 - 2633.2)/22000
      = 1.88031."""
    state = make_state([(300.0, 500.0), (800.0, 500.0)], target_pos=[(300.0, 500.0), (800.0, 0.0)])
    (_, _, rew, _, i), (_, nxt, *_), _ = play(state, make_actions([0] * K))
    assert 2.11093 * (1 - 1e-4) <= i["p_rad"][0] <= 2.11093 * 1.05
    np.testing.assert_allclose(i["p_rad"][1], 10.0, rtol=1e-6)
    np.testing.assert_allclose(i["e_rad"], i["p_rad"] * P.slot_s, rtol=1e-6)  # P_rad * 1 s
    r0 = 25000.0 * math.log2(1.0 + 400.0 * 9.9526e-4 * float(i["p_rad"][0]))
    np.testing.assert_allclose(i["r_rad"], [r0, 2633.23], rtol=1e-4)
    assert i["r_rad"][0] >= P.r_rad_min_bps * (1 - 1e-4)
    np.testing.assert_array_equal(i["radar_violation"], [False, True])
    no_short = dict(i, r_rad=np.full(M, P.r_rad_min_bps))
    ratio = rew.uav / uav_reward_np(state, np.asarray(nxt.uav_pos, np.float64), no_short, [0] * K)
    np.testing.assert_allclose(ratio, [1.0, 1.88031], rtol=1e-4)


# --------------------------------------------------------------------------- 3. two phases


def _slot(obs_row, k):
    """UAV observation slot of MU k: [mask, x, y, task (5), rho, eta]."""
    base = UAV_OWN + PER_MU * k
    return obs_row[base : base + PER_MU]


MU_ACT = env.MUAction(
    jnp.array([1, 2, 1, 0], jnp.int32),
    f32([0.1, 0.2, 0.3, 0.4], (K,)),
    f32([0.5, 0.6, 0.7, 0.8], (K,)),
)


def test_uav_observation_holds_rho_eta_of_paired_mus_only():
    state = GEN_STATE
    o = np.asarray(_UAV_OBS(state, MU_ACT, P))
    paired = {0: (0, 2), 1: (1,)}
    feats = np.asarray(_FEATURES(state.task, P))
    for m in range(M):
        for k in range(K):
            s = _slot(o[m], k)
            if k in paired[m]:
                assert s[0] == 1.0
                np.testing.assert_allclose(s[1:3], np.asarray(state.mu_pos)[k] / X, rtol=1e-6)
                np.testing.assert_allclose(s[3:8], feats[k], rtol=1e-6)
                want = [np.asarray(MU_ACT.rho)[k], np.asarray(MU_ACT.eta)[k]]
                np.testing.assert_allclose(s[8:], want, rtol=1e-6)
            else:
                np.testing.assert_array_equal(s, 0.0)
    # Own part: index m/(M-1), q_m/X, v_m/v_max, target/X, then q_{-m}/X.
    np.testing.assert_allclose(o[0, :7], [0, 0.25, 0.22, 0.15, -0.2, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(o[0, 7:9], [0.6, 0.4], rtol=1e-6)
    np.testing.assert_allclose(o[1, :9], [1, 0.6, 0.4, -0.5, 0.0, 0.7, 0.7, 0.25, 0.22])

    # Changing MU 1's rho (paired with UAV 1 only) leaves UAV 0's observation unchanged.
    rho, eta = np.array(MU_ACT.rho), np.array(MU_ACT.eta)  # float32 copies, as MU_ACT's
    rho[1], eta[3] = 0.95, 0.0
    changed = MU_ACT._replace(rho=rho, eta=eta)
    o2 = np.asarray(_UAV_OBS(state, changed, P))
    np.testing.assert_array_equal(o2[0], o[0])
    assert _slot(o2[1], 1)[8] == pytest.approx(0.95)
    # MU 3 is local: its eta is seen by nobody; UAV 1 sees only MU 1's new rho.
    rho1 = UAV_OWN + PER_MU * 1 + 8
    np.testing.assert_array_equal(np.delete(o2[1], rho1), np.delete(o[1], rho1))


def test_uav_observation_lists_the_other_uavs_in_index_order():
    """Eq. (42)'s q_-m: UAV m sees every other UAV's scaled position, j < m then j > m, for
    M = 4 (and none at M = 1)."""
    p4 = scenarios.get("tiny", num_uavs=4)
    state = env.reset(jax.random.PRNGKey(3), p4)[1]
    others = np.asarray(observations.uav_own_observation(state, p4).others)
    pos = np.asarray(state.uav_pos) / p4.area_side_m
    for m in range(4):
        np.testing.assert_allclose(others[m], pos[[j for j in range(4) if j != m]], rtol=1e-6)
    p1 = scenarios.get("tiny", num_uavs=1)
    one = observations.uav_own_observation(env.reset(jax.random.PRNGKey(3), p1)[1], p1)
    assert one.others.shape == (1, 0, 2)


def test_mu_observation_eq38_sees_own_position_and_all_uavs():
    obs = to_np(_OBSERVE(GEN_STATE, P))
    feats = np.asarray(_FEATURES(GEN_STATE.task, P))
    for k in range(K):
        row = obs.mu[k]
        assert row[0] == pytest.approx(k / (K - 1))
        np.testing.assert_allclose(row[1:6], feats[k], rtol=1e-6)
        np.testing.assert_allclose(row[6:8], np.array(MUS[k]) / X, rtol=1e-6)
        np.testing.assert_allclose(row[8:], [0.25, 0.22, 0.6, 0.4], rtol=1e-6)
    # Moving MU 2 changes MU 2's observation only: MUs do not see each other.
    mu_pos = np.array(GEN_STATE.mu_pos)  # float32, as GEN_STATE's
    mu_pos[2] = (900.0, 50.0)
    moved = GEN_STATE.replace(mu_pos=mu_pos)
    obs2 = to_np(_OBSERVE(moved, P))
    np.testing.assert_array_equal(np.delete(obs2.mu, 2, axis=0), np.delete(obs.mu, 2, axis=0))
    np.testing.assert_allclose(obs2.mu[2, 6:8], [0.9, 0.05], rtol=1e-6)


def test_step_obs_uses_last_mu_action_one_slot_lag():
    # rho 1.5 and eta -0.5 are out of range: stored (and observed) clipped to [0, 1].
    act = make_actions([1, 2, 1, 0], rho=[0.1, 1.5, 0.3, 0.4], eta=[0.5, -0.5, 0.7, 0.8])
    state = GEN_STATE.replace(last_mu_action=MU_ACT._replace(assoc=jnp.array([2, 2, 2, 2])))
    # Before the step, observe() shows the previous MU action (all with UAV 1).
    before = to_np(_OBSERVE(state, P))
    np.testing.assert_array_equal([_slot(before.uav[1], k)[0] for k in range(K)], 1.0)
    np.testing.assert_array_equal(before.uav[0, 9:], 0.0)

    _, (obs, nxt, _, _, _), _ = play(state, act)
    obs = to_np(_FLAT_OBS(obs))
    np.testing.assert_array_equal(nxt.last_mu_action.assoc, [1, 2, 1, 0])
    np.testing.assert_allclose(nxt.last_mu_action.rho, [0.1, 1.0, 0.3, 0.4], rtol=1e-6)
    np.testing.assert_allclose(nxt.last_mu_action.eta, [0.5, 0.0, 0.7, 0.8], rtol=1e-6)
    expect = np.asarray(_UAV_OBS(strong(nxt), act.mu, P))
    np.testing.assert_allclose(obs.uav, expect, rtol=1e-6)
    obs_again = to_np(_OBSERVE(strong(nxt), P))
    np.testing.assert_allclose(obs.mu, obs_again.mu, rtol=1e-6)
    assert _slot(obs.uav[1], 1)[8] == pytest.approx(1.0)  # MU 1's clipped rho, at UAV 1


def test_global_state_is_the_concatenation():
    MU_SIZE, UAV_SIZE = obs_sizes()

    @jax.jit
    def observe(state):  # one program: the global state and the flat vectors it joins
        obs = observations.observe(state, P)
        return observations.global_state(obs), flat_obs(obs)

    g, flat = to_np(observe(GEN_STATE))
    assert g.shape == (K * MU_SIZE + M * UAV_SIZE,)
    np.testing.assert_array_equal(
        g, np.concatenate([np.asarray(flat.mu).ravel(), np.asarray(flat.uav).ravel()])
    )
    # Agent order: MU agents 1..K, then UAV agents K+1..K+M.
    np.testing.assert_array_equal(g[:MU_SIZE], np.asarray(flat.mu[0]))
    np.testing.assert_array_equal(g[-UAV_SIZE:], np.asarray(flat.uav[-1]))


# --------------------------------------------------------------------------- 4. auto-reset


def test_step_auto_resets_at_the_last_slot():
    last_t = P.episode_length - 1
    state = GEN_STATE.replace(t=jnp.asarray(last_t, jnp.int32))
    (obs, nxt, rew, done, info), (_, nxt_e, rew_e, done_e, info_e), (obs_r, st_r) = play(
        state, GEN_ACTIONS
    )
    assert bool(done) and bool(done_e)
    assert nxt.t == 0 and nxt_e.t == P.episode_length  # step_env does not reset
    # A fresh episode from reset(split(key)[1]), computed by another program: equal to
    # float32 rounding (tests/conftest.py, "Across programs").
    assert_tree_close(nxt, st_r, rtol=1e-6)
    assert_tree_close(obs, obs_r, rtol=1e-6)
    # Rewards and info still belong to the finished slot.
    assert_tree_close(rew, rew_e)
    assert_tree_close(info, info_e)
    # step_env's next state is the flown one.
    assert not np.allclose(nxt_e.uav_pos, st_r.uav_pos)


def test_step_does_not_reset_mid_episode():
    state = GEN_STATE.replace(t=jnp.asarray(5, jnp.int32))
    (obs, nxt, rew, done, info), (obs_e, nxt_e, rew_e, done_e, info_e), _ = play(state, GEN_ACTIONS)
    assert not bool(done) and not bool(done_e) and nxt.t == 6
    assert_tree_close((obs, nxt, rew, info), (obs_e, nxt_e, rew_e, info_e))


def test_episode_length_from_params():
    state = make_state([(250.0, 220.0), (600.0, 400.0)])
    actions = make_actions([1, 2, 0, 1], rho=0.5, eta=0.5, cpu=0.5)
    key = jax.random.PRNGKey(3)
    dones, ts = [], []
    for _ in range(P.episode_length + 2):
        key, k = jax.random.split(key)
        (_, state, _, done, _), _, _ = _PLAY(k, state, actions, P)
        dones.append(bool(done))
        ts.append(int(state.t))
    # tiny: 20 slots. Done exactly after the 20th step, then the next episode starts at 0.
    assert dones == [False] * 19 + [True, False, False]
    assert ts == [*range(1, 20), 0, 1, 2]


# --------------------------------------------------------------------------- 5. determinism


def test_same_key_same_result_different_key_differs():
    a = play(GEN_STATE, GEN_ACTIONS, key=jax.random.PRNGKey(11))
    b = play(GEN_STATE, GEN_ACTIONS, key=jax.random.PRNGKey(11))
    assert_tree_equal(a, b)
    c = play(GEN_STATE, GEN_ACTIONS, key=jax.random.PRNGKey(12))
    (_, nxt_a, _, _, info_a), (_, nxt_c, _, _, info_c) = a[1], c[1]
    assert not np.allclose(info_a["rate"], info_c["rate"])  # fading redrawn
    # Positions move with the current (v, theta), deterministic; the Gauss-Markov noise
    # enters the next speed and heading, eqs. (3)-(4).
    np.testing.assert_array_equal(nxt_a.mu_pos, nxt_c.mu_pos)
    assert not np.allclose(nxt_a.mu_speed, nxt_c.mu_speed)
    assert not np.allclose(nxt_a.mu_dir, nxt_c.mu_dir)
    assert not np.allclose(nxt_a.task.bits, nxt_c.task.bits)  # new task tuple
    # The deterministic parts do not depend on the key.
    np.testing.assert_array_equal(nxt_a.uav_pos, nxt_c.uav_pos)
    np.testing.assert_array_equal(info_a["e_fly"], info_c["e_fly"])

    r1, r2 = to_np(_RESET(KEY, P)), to_np(_RESET(KEY, P))
    assert_tree_equal(r1, r2)
    r3 = to_np(_RESET(jax.random.PRNGKey(8), P))
    assert not np.allclose(r1[1].uav_pos, r3[1].uav_pos)
    assert not np.allclose(r1[1].mu_pos, r3[1].mu_pos)


def _batch_inputs():
    states = [
        GEN_STATE,
        GEN_STATE.replace(t=jnp.asarray(P.episode_length - 1, jnp.int32)),  # auto-resets
        make_state([(10.0, 990.0), (995.0, 5.0)], uav_vel=[(-20.0, 0.0), (0.0, -15.0)]),
    ]
    acts = [
        GEN_ACTIONS,
        GEN_ACTIONS,
        make_actions([2, 2, 1, 0], rho=1.0, eta=0.0, accel=[(-9.0, 9.0), (0.0, 0.0)], cpu=0.0),
    ]
    return states, acts


def _batch_against_per_env(states, acts, key):
    """_BATCH's outputs, after checking batch_step against `step` per environment."""
    stack = lambda *xs: np.stack(xs)  # noqa: E731 (numpy: the dtypes stay, no op-by-op jnp.stack)
    bstate = jax.tree_util.tree_map(stack, *states)
    bact = jax.tree_util.tree_map(stack, *acts)
    out, reset = to_np(_BATCH(key, bstate, bact, P))
    # batch_step splits its key into N and runs `step` per environment.
    for j, k in enumerate(jax.random.split(key, N_ENVS)):
        single, _, _ = play(states[j], acts[j], key=k)
        assert_tree_close(jax.tree_util.tree_map(lambda x, j=j: x[j], out), single, rtol=1e-4)
    return out, reset


def test_batch_step_without_a_finished_episode_matches_per_env_calls():
    """No environment is done: batch_step skips the reset draw (its `lax.cond`), and every
    environment's next state is its own final state, as `step` gives it."""
    states, acts = _batch_inputs()
    states[1] = GEN_STATE.replace(t=jnp.asarray(P.episode_length - 2, jnp.int32))
    out, _ = _batch_against_per_env(states, acts, jax.random.PRNGKey(22))
    np.testing.assert_array_equal(out[3], [False, False, False])
    np.testing.assert_array_equal(out[1].t, [1, P.episode_length - 1, 1])


def test_batch_step_and_batch_reset_match_per_env_calls():
    states, acts = _batch_inputs()
    key = jax.random.PRNGKey(21)
    out, (bobs, breset) = _batch_against_per_env(states, acts, key)
    assert out[3].shape == (N_ENVS,)
    np.testing.assert_array_equal(out[3], [False, True, False])
    np.testing.assert_array_equal(out[1].t, [1, 0, 1])  # the finished episode restarts
    MU_SIZE = obs_sizes()[0]
    assert _FLAT_OBS(bobs).mu.shape == (N_ENVS, K, MU_SIZE) and breset.t.shape == (N_ENVS,)
    # batch_reset splits its key into N and runs `reset` per environment.
    for j, k in enumerate(jax.random.split(key, N_ENVS)):
        one = to_np(_RESET(k, P))
        assert_tree_close(jax.tree_util.tree_map(lambda x, j=j: x[j], (bobs, breset)), one)
    # The environments are independent draws.
    assert not np.allclose(breset.uav_pos[0], breset.uav_pos[1])


# --------------------------------------------------------------------------- 6. cap


def test_max_mus_per_uav_cap_keeps_the_first_in_index_order():
    capped = P.replace(max_mus_per_uav=1)
    # MUs 0, 2, 3 pick UAV 0 (assoc 1) and MU 1 picks UAV 1: with cap 1 only MU 0 (the
    # first in index order) offloads to UAV 0; MU 1 is alone at UAV 1 and keeps it.
    mu = env.MUAction(jnp.array([1, 2, 1, 1], jnp.int32), f32(0.5, (K,)), f32(0.5, (K,)))

    @functools.partial(jax.jit, static_argnums=1)
    def association(mu, p):  # with the membership, in one program
        serving, offloads = slot.association(mu, p)
        return serving, offloads, slot.membership(serving, offloads, p)

    serving, offloads, alpha = association(mu, capped)
    np.testing.assert_array_equal(offloads, [True, True, False, False])
    np.testing.assert_array_equal(np.asarray(serving)[:2], [0, 1])
    np.testing.assert_array_equal(alpha, [[1, 0, 0, 0], [0, 1, 0, 0]])
    # Cap 2: MUs 0 and 2 offload, MU 3 (third in line) does not.
    _, off2, _ = association(mu, P.replace(max_mus_per_uav=2))
    np.testing.assert_array_equal(off2, [True, True, True, False])
    # No cap (default 0): a UAV serves any number of MUs (model notes item 1).
    _, off0, _ = association(mu, P)
    np.testing.assert_array_equal(off0, [True, True, True, True])
    # The UAV observation follows the capped association.
    o = np.asarray(_UAV_OBS(GEN_STATE, mu, capped))
    np.testing.assert_array_equal([_slot(o[0], k)[0] for k in range(K)], [1, 0, 0, 0])
    np.testing.assert_array_equal([_slot(o[1], k)[0] for k in range(K)], [0, 1, 0, 0])


def test_two_mus_same_uav_without_cap_both_offload():
    """Without a cap both MUs choosing the same UAV offload (alpha column sums to 1)."""
    (_, _, _, _, i), _, _ = play(GEN_STATE, make_actions([1, 1, 0, 0], rho=0.5, eta=0.5))
    np.testing.assert_array_equal(i["alpha"], [[1, 1, 0, 0], [0, 0, 0, 0]])
    assert np.all(i["rate"][:2] > 0) and np.all(i["rate"][2:] == 0)
