"""The environment options of the `tuned` preset (docs/learning.md) and the functional
API's handling of invalid actions (docs/reliability.md), by hand on the tiny 2-UAV, 4-MU
shape of test_env.py.

Each option is a `design.Design` field, off in the paper's setting: `obs_relative` and
`obs_load` (extra observation parts), `cpu_shares = "least_energy"` (the UAV's CPU numbers
scale each MU's least-energy edge frequency) and `reward = "tuned"` (additive penalties).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_env import MUS, P, f32, make_actions, make_state, to_np

from uav_iscc import env, observations, rewards, slot
from uav_iscc.algos import association
from uav_iscc.physics import compute
from uav_iscc.physics.compute import Task

TUNED = P.replace(obs_relative=True, obs_load=True, cpu_shares="least_energy", reward="tuned")
KEY = jax.random.PRNGKey(7)
K, M, X = P.num_mus, P.num_uavs, P.area_side_m
_STEP = jax.jit(env.step_env)
_OBS = jax.jit(observations.observe)


def test_optional_observation_parts_by_hand():
    """UAV 0 at (250, 220), UAV 1 at (600, 400), targets at (300, 100) and (600, 400); MUs on
    the 200 m square of test_env; last slot MUs 0, 2 offloaded to UAV 1, MU 1 to UAV 0.
    MU 0 at (100, 100) sees UAV 0 at offset (150, 120)/1000 = (0.15, 0.12) and 3-D distance
    sqrt(22500 + 14400 + 40000)/1000 = 0.27731; the load of UAV 1 is 2/4 = 0.5, of UAV 0
    1/4. UAV 0's target offset (50, -120)/1000; with this slot's association MU 1 -> UAV 0
    UAV 0 sees MU 1 at (300 - 250, 100 - 220)/1000 = (0.05, -0.12). With the options off
    the parts are empty and the flat vector is the paper's."""
    last = env.MUAction(jnp.array([2, 1, 2, 0], jnp.int32), f32(0.5, (K,)), f32(0.0, (K,)))
    state = make_state(
        [(250.0, 220.0), (600.0, 400.0)], target_pos=[(300.0, 100.0), (600.0, 400.0)], last=last
    )
    obs = to_np(_OBS(state, TUNED))
    np.testing.assert_allclose(obs.mu.uav_offset[0, 0], [0.15, 0.12, 0.277308], rtol=1e-5)
    np.testing.assert_allclose(obs.mu.uav_load[:, :, 0], [[0.25, 0.5]] * K, rtol=1e-6)
    np.testing.assert_allclose(obs.uav.own.target_offset[0], [0.05, -0.12], rtol=1e-5)
    mu = env.MUAction(jnp.array([0, 1, 2, 0], jnp.int32), f32(0.5, (K,)), f32(0.0, (K,)))
    slots = to_np(jax.jit(observations.uav_observation)(state, mu, TUNED).mus)
    np.testing.assert_allclose(slots.offset[0, 1], [0.05, -0.12], rtol=1e-5)
    np.testing.assert_array_equal(slots.offset[0, [0, 2, 3]], 0.0)  # not served by UAV 0
    plain = to_np(_OBS(state, P))
    assert plain.mu.uav_offset.shape == (K, M, 0) and plain.uav.own.target_offset.shape == (M, 0)
    # The paper's parts are the same with the options on; the flat vector only grows.
    assert observations.flat(obs.mu).shape[-1] == observations.flat(plain.mu).shape[-1] + 4 * M
    np.testing.assert_array_equal(observations.flat(obs.mu)[:, :12], observations.flat(plain.mu))
    sizes = observations.obs_sizes(TUNED)
    assert sizes == (12 + 8, 49 + 2 + 2 * K)
    mu_box, uav_box = observations.flat_observation_space(TUNED)
    assert mu_box.contains(observations.flat(obs.mu)) and uav_box.contains(
        observations.flat(obs.uav)
    )


def test_least_energy_cpu_shares_by_hand():
    """MU 0 alone on UAV 0 (right below it), rho = 1, eta = 0, D = 1e6, C = 1000, J_m = 100,
    T = 1 s: load L = 1e9 cycles; no compression, so the least-energy edge time is the whole
    budget y = T (1 - 1e-4) - t_off and the frequency L / y. With r = 0 the edge finishes
    exactly then: latency = t_off + y < T, on time. With r = 1 twice that frequency. The
    paper's "request" reading of r = 0 would give no CPU at all (t_com saturated)."""
    state = make_state([(100.0, 100.0), (900.0, 900.0)])
    for r, factor in ((0.0, 1.0), (1.0, 2.0)):
        acts = make_actions([1, 0, 0, 0], rho=[1.0, 0, 0, 0], eta=0.0, cpu=r)
        _, _, _, _, i = to_np(_STEP(KEY, state, acts, TUNED))
        t_off = 1e6 / i["rate"][0]
        y = 1.0 * (1 - 1e-4) - t_off
        np.testing.assert_allclose(i["f_edge"][0], factor * 1e9 / y, rtol=1e-5)
        assert not i["latency_violation"][0]
        if r == 0.0:
            np.testing.assert_allclose(i["latency"][0], t_off + y, rtol=1e-5)
    acts = make_actions([1, 0, 0, 0], rho=[1.0, 0, 0, 0], eta=0.0, cpu=0.0)
    _, _, _, _, i = to_np(_STEP(KEY, state, acts, P))
    assert i["f_edge"][0] == 0.0 and i["latency_violation"][0]


def test_least_energy_shares_admit_the_most_mus_when_oversubscribed():
    """Four heavy MUs (D = 1.5e6, C = 1500: 2.25e9 cycles each) on UAV 0 with T = 0.7 s need
    3.3-4.0 GHz each (2.25e9 / (0.7 - t_off)), 14.5 GHz in all, more than f_max = 10 GHz.
    `slot.admit` admits them in order of least need while the sum fits (two here), each at
    its need, and the others share what is left: those on time, the rest late, f_max used
    in all (37g). Proportional scaling would have made all four late."""
    state = make_state([(200.0, 200.0), (900.0, 900.0)], bits=1.5e6, cpb=1500.0, deadline=0.7)
    acts = make_actions([1, 1, 1, 1], rho=1.0, eta=0.0, cpu=0.0)
    _, _, _, _, i = to_np(_STEP(KEY, state, acts, TUNED))
    t_off = 1.5e6 / i["rate"]
    need = 2.25e9 / (0.7 * (1 - 1e-4) - t_off)
    n_fit = int(np.sum(np.cumsum(np.sort(need)) <= P.uav_cpu_max_hz))
    assert need.sum() > P.uav_cpu_max_hz and n_fit == 2
    assert i["f_edge"].sum() == pytest.approx(P.uav_cpu_max_hz, rel=1e-5)
    admitted = np.argsort(need)[:n_fit]
    np.testing.assert_allclose(i["f_edge"][admitted], need[admitted], rtol=1e-4)
    assert not i["latency_violation"][admitted].any()
    assert i["latency_violation"].sum() == K - n_fit


def test_admit_by_hand():
    """want (2, 3, 6) GHz, need (1, 2, 5) GHz, f_max = 8: sorted by need all three needs
    (8 GHz) fit exactly, no room for extras: (1, 2, 5). With f_max = 10 the extras (1, 1, 1)
    share the 2 GHz left: (1 + 2/3, 2 + 2/3, 5 + 2/3). With f_max = 6: MUs 0, 1 admitted
    (3 GHz), their extras (1 + 1) fit in the 3 left (2 used), the late MU 2 gets the last 1."""
    want = np.array([[2.0, 3.0, 6.0]], np.float32)
    need = np.array([[1.0, 2.0, 5.0]], np.float32)
    admit = jax.jit(slot.admit)  # one compile: f_max is an argument
    for f_max, expected in (
        (8.0, [1.0, 2.0, 5.0]),
        (10.0, [5 / 3, 8 / 3, 17 / 3]),
        (6.0, [2.0, 3.0, 1.0]),
    ):
        np.testing.assert_allclose(admit(want, need, np.float32(f_max)), expected, rtol=1e-6)


def test_tuned_rewards_by_hand():
    """reward = "tuned" (rewards.tuned_rewards): MU k gets -(e_k + omega e^edge_k) - c_T [late];
    UAV m gets -(omega e_m + (K/M) mean_k (e_k + c_T [late_k])) - c_R shortfall/R_min
    - c_O overshoot/v_max - c_C (P_C - 1), recomputed here from the slot's info with
    c = 1 J. UAV 1 is 700 m from its target (no R_min) and flies into the wall (overshoot)."""
    state = make_state(
        [(200.0, 200.0), (990.0, 500.0)],
        target_pos=[(200.0, 200.0), (300.0, 500.0)],
        uav_vel=[(0.0, 0.0), (20.0, 0.0)],
    )
    acts = make_actions([1, 1, 0, 2], rho=[1.0, 0.6, 0.0, 1.0], eta=0.2, cpu=0.5, accel=(5.0, 0))
    _, _, rew, _, i = to_np(_STEP(KEY, state, acts, TUNED))
    late = i["latency_violation"].astype(np.float64)
    want_mu = -(i["e_mu"] + TUNED.omega * i["e_edge_mu"]) - late
    np.testing.assert_allclose(rew.mu, want_mu, rtol=1e-5)
    team = np.mean(i["e_mu"] + late) * K / M
    short = np.maximum(TUNED.r_rad_min_bps - i["r_rad"], 0) / TUNED.r_rad_min_bps
    want_uav = -(TUNED.omega * i["e_uav"] + team) - short - i["overshoot"] / TUNED.v_max_mps
    np.testing.assert_allclose(rew.uav, want_uav, rtol=1e-5)  # no pair closer than d_min
    assert short[1] > 0.5 and short[0] < 1e-6 and i["overshoot"][1] > 0
    # e^edge_k is MU k's part of (29) + (30): summed over a UAV's MUs it is e_con + e_dd.
    np.testing.assert_allclose(i["alpha"] @ i["e_edge_mu"], i["e_con"] + i["e_dd"], rtol=1e-5)


def test_late_peer_weight_by_hand():
    """late_peer_weight w: MU k's late term is [late_k] + w x (late MUs of its UAV other
    than k). MUs 0, 1 at UAV 1, MU 3 at UAV 2, MU 2 local; MUs 0, 1, 2 late; w = 0.5,
    c_T = 2 J, no energy: MUs 0 and 1 pay 2 (1 + 0.5) = 3 J, MU 2 (local: no peers) 2 J,
    MU 3 (on time, alone) 0. The UAV rewards do not change with w."""
    info = {
        "alpha": jnp.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]),
        "latency_violation": jnp.array([True, True, True, False]),
        "e_mu": np.zeros(K, np.float32), "e_edge_mu": np.zeros(K, np.float32),
        "e_uav": np.zeros(M, np.float32), "overshoot": np.zeros(M, np.float32),
        "r_rad": np.full(M, TUNED.r_rad_min_bps, np.float32),
    }  # fmt: skip
    p_c = np.ones(M, np.float32)
    with_peers = TUNED.replace(late_peer_weight=0.5, penalty_latency_j=2.0)
    tuned = jax.jit(rewards.tuned_rewards, static_argnums=2)
    got = to_np(tuned(info, p_c, with_peers))
    np.testing.assert_allclose(got.mu, [-3.0, -3.0, -2.0, 0.0], rtol=1e-6)
    alone = to_np(tuned(info, p_c, with_peers.replace(late_peer_weight=0.0)))
    np.testing.assert_allclose(alone.mu, [-2.0, -2.0, -2.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(got.uav, alone.uav, rtol=1e-6)
    with pytest.raises(ValueError, match="late_peer_weight"):
        TUNED.replace(late_peer_weight=1.5)


def test_late_caused_by_hand():
    """`slot.late_caused`, the lateness an MU's own edge load causes: MUs 0-2 offload all
    their work (rho = 1, eta = 0, no upload time) to UAV 0, MU 3 computes locally; each
    task of MUs 0-2 is L = D C = 1e8 cycles, deadline 2.5 L / f_max; CPU shares as requests.
    (a) Requests 1, 1, 1: each MU gets f_max / 3, latency 3 L / f_max, all three late; with
    any one of them gone the other two get f_max / 2, latency 2 L / f_max, on time: each
    caused 2, the local MU 0. (b) Requests 1, 1, 0.2: shares f_max / 2.2, f_max / 2.2 and
    0.2 f_max / 2.2, latencies 2.2, 2.2 and 11 L / f_max: only MU 2 is late, and with MU 0
    (or 1) gone it still gets 0.2 f_max / 1.2 (6 L / f_max): no MU caused any lateness,
    while `late_credit = "count"` charges MUs 0 and 1 one late peer each."""
    f_max, L = P.uav_cpu_max_hz, 1e8
    bits = jnp.array([1e5, 1e5, 1e5, 1.0])  # MU 3's one local bit is on time
    task = Task(bits, f32(1e3, (K,)), f32(1e3, (K,)), f32(0.5, (K,)), f32(2.5 * L / f_max, (K,)))
    alpha = jnp.array([[1.0, 1.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    rho, eta, zero = f32(1.0, (K,)) * alpha[0], f32(0.0, (K,)), f32(0.0, (K,))
    caused = jax.jit(slot.late_caused, static_argnums=4)
    for requests, late, want, count in [
        ([1.0, 1.0, 1.0, 0.0], [1, 1, 1, 0], [2, 2, 2, 0], [2, 2, 2, 0]),
        ([1.0, 1.0, 0.2, 0.0], [0, 0, 1, 0], [0, 0, 0, 0], [1, 1, 0, 0]),
    ]:
        cpu = jnp.array([requests, [0.0] * K])
        job = slot.EdgeJob(task, rho, eta, zero, zero)
        demand = slot.edge_demand(cpu, alpha, job, P)
        f = slot._edge_frequencies(demand, P)
        latency = slot._latencies(job, f, P)[-1]
        np.testing.assert_array_equal(to_np(slot._late(latency, task)), np.array(late, bool))
        got = caused(alpha, jnp.array(late, bool), demand, job, P)
        np.testing.assert_array_equal(to_np(got), want)
        info = {"alpha": alpha, "late_caused": got}
        late_f = jnp.array(late, jnp.float32)
        for credit, peers in (("count", count), ("caused", want)):
            p = P.replace(late_credit=credit, late_peer_weight=1.0)
            np.testing.assert_allclose(
                to_np(rewards.late_credit(late_f, info, p)), np.array(late) + np.array(peers)
            )


def test_late_caused_is_a_subset_of_the_late_peers():
    """On oversubscribed slots (three MUs' least-energy frequencies at UAV 1 exceed f_max,
    as in the `admit` test above; MU 3 local) with `late_credit = "caused"`: an MU is
    charged only for late MUs of its own UAV (caused <= the count of its late peers), none
    when it computes locally, and some lateness is caused; the info holds the field only
    under "caused"."""
    p = TUNED.replace(late_credit="caused")
    state = make_state([(200.0, 200.0), (900.0, 900.0)], bits=1.5e6, cpb=1500.0, deadline=0.7)
    caused_any = False
    for rho, cpu in ((1.0, 0.0), (0.9, 0.5), (0.8, 1.0)):
        acts = make_actions([1, 1, 1, 0], rho=rho, eta=0.0, cpu=cpu)
        _, _, _, _, i = to_np(_STEP(KEY, state, acts, p))
        late = i["latency_violation"].astype(np.float32)
        count = i["alpha"].T @ (i["alpha"] @ late) - i["alpha"].sum(axis=0) * late
        assert late.sum() >= 1
        assert np.all(i["late_caused"] <= count + 1e-6) and i["late_caused"][3] == 0
        caused_any |= bool(i["late_caused"].sum() > 0)
    assert caused_any
    _, _, _, _, plain = _STEP(KEY, state, acts, TUNED)
    assert "late_caused" not in plain


@pytest.mark.parametrize("shares", ["least_energy", "request"])
def test_shares_without_is_the_env_share_with_the_mu_removed(shares):
    """`slot.shares_without` (one UAV row re-shared in the base admission order) against
    the definition: `_edge_frequencies` run again with MU k's column of alpha set to 0, on
    an oversubscribed slot (all four MUs at UAV 1 with random CPU numbers, then MU 3 local).
    Every peer's frequency agrees to float32 rounding."""
    p = TUNED.replace(cpu_shares=shares)
    state = make_state([(200.0, 200.0), (900.0, 900.0)], bits=1.5e6, cpb=1500.0, deadline=0.7)
    for assoc in ([1, 1, 1, 1], [2, 2, 2, 0]):
        cpu = jax.random.uniform(KEY, (M, K))
        acts = make_actions(assoc, rho=0.9, eta=0.2, cpu=0.0)
        _, _, _, _, i = _STEP(KEY, state, acts, p)
        task, j = state.task, state.uav_decompress_cycles[i["serving"]]
        job = slot.EdgeJob(task, i["rho"], i["eta"], j, i["t_off"])
        got = slot.shares_without(slot.edge_demand(cpu, i["alpha"], job, p), i["alpha"], p)

        def ref(k, alpha=i["alpha"], cpu=cpu, job=job):
            a = alpha * (jnp.arange(K) != k)[None, :]
            return slot._edge_frequencies(slot.edge_demand(cpu, a, job, p), p)

        want = jax.vmap(ref)(jnp.arange(K))
        peers = (i["alpha"].T @ i["alpha"] > 0) & ~jnp.eye(K, dtype=bool)
        np.testing.assert_allclose(to_np(got)[peers], to_np(want)[peers], rtol=1e-6)
        assert np.any(to_np(peers))


def test_invalid_actions_are_repaired_and_flagged():
    """NaN rho, eta 1.5, assoc 7 (M = 2), NaN acceleration, CPU -0.5: the slot's values stay
    finite, the actions are repaired (NaN -> 0, clipped into the space), and the agents are
    flagged in info; valid agents are not flagged, and a finite acceleration outside the
    box keeps its direction (only its norm is limited, eq. (33))."""
    state = make_state([(200.0, 200.0), (800.0, 800.0)])
    acts = env.Actions(
        env.MUAction(
            jnp.array([1, 7, 2, 0], jnp.int32),
            jnp.array([jnp.nan, 0.5, 0.3, 0.2]),
            jnp.array([0.1, 1.5, 0.2, 0.0]),
        ),
        env.UAVAction(
            jnp.array([[jnp.nan, 1.0], [30.0, 40.0]]),
            jnp.array([[0.5, 0.5, 0.5, -0.5], [0.5, 0.5, 0.5, 0.5]]),
        ),
    )
    _, nxt, rew, _, i = to_np(_STEP(KEY, state, acts, P))
    for name, v in i.items():
        assert np.all(np.isfinite(v)), name
    assert np.all(np.isfinite(rew.mu)) and np.all(np.isfinite(rew.uav))
    np.testing.assert_array_equal(i["invalid_action_mu"], [True, True, False, False])
    np.testing.assert_array_equal(i["invalid_action_uav"], [True, True])
    assert i["rho"][0] == 0.0 and nxt.last_mu_action.eta[1] == 1.0
    assert nxt.last_mu_action.assoc[1] == M  # 7 clipped to the last UAV
    np.testing.assert_allclose(nxt.uav_vel[0], [0.0, 1.0], atol=1e-5)  # NaN x -> 0
    v = nxt.uav_vel[1]  # (30, 40) scaled to a_max = 5: (3, 4) m/s after 1 s
    np.testing.assert_allclose(v, [3.0, 4.0], rtol=1e-5)
    ok = make_actions([1, 2, 0, 0], rho=0.5, eta=0.5)
    _, _, _, _, i = to_np(_STEP(KEY, state, ok, P))
    assert not i["invalid_action_mu"].any() and not i["invalid_action_uav"].any()


def test_least_energy_edge_time_by_hand():
    """compute.least_energy_edge_time: with no compression (eta = 0) the edge takes the whole
    budget b; with compression the minimum of k1 W c_dc^2/(b - y)^2 + omega k2 L^3/y^2 is
    y* = b / (1 + (k1 W c_dc^2 / (omega k2 L^3))^(1/3)). Here rho = 1, eta = 1, D = 1e6,
    J = 200 (c_dc = W = 2e8), L = 1e6 (1000 + 100) = 1.1e9, b = 0.8:
    (1e-27 * 2e8 * 4e16 / (1e-3 * 1e-27 * 1.331e27))^(1/3) = (8e-3 / 1.331e-3)^(1/3)
    = 1.81853, y* = 0.8 / 2.81853 = 0.28384 s, inside [L / f_m^max, b - c_dc / f_k^max]
    = [0.11, 0.6]; a central difference of the cost there is 0 (a minimum)."""
    task = Task(*(np.array([v], np.float32) for v in (1e6, 1000.0, 200.0, 0.4, 1.0)))

    @jax.jit
    def edge_times(task: Task) -> tuple[jax.Array, ...]:
        one = jnp.ones(1)
        slow = P.replace(mu_cpu_max_hz=2.5e8)
        return (
            compute.least_energy_edge_time(task, one, 0 * one, jnp.array([1e9]), 0.8 * one, P),
            compute.least_energy_edge_time(task, one, one, jnp.array([1.1e9]), 0.8 * one, P),
            compute.least_energy_edge_time(task, one, one, jnp.array([1.1e9]), 0.8 * one, slow),
        )

    y0, y1, y2 = edge_times(task)
    assert float(y0[0]) == pytest.approx(0.8, rel=1e-6)
    y1 = float(y1[0])
    assert y1 == pytest.approx(0.28384, rel=3e-4)  # float32

    def cost(y: float) -> float:
        return 1e-27 * 2e8 * 4e16 / (0.8 - y) ** 2 + 1e-3 * 1e-27 * 1.1e9**3 / y**2

    h = 1e-4
    assert abs(cost(y1 + h) - cost(y1 - h)) / (2 * h) < 1e-3 * cost(y1)
    assert cost(y1) < min(cost(y1 - 0.05), cost(y1 + 0.05))
    # Compression that cannot finish: c_dc = 2e8 at f_k^max = 2.5e8 Hz takes the whole 0.8 s,
    # so no edge time is left (the caller then treats the option as infeasible).
    assert float(y2[0]) <= 1e-6 and math.isfinite(float(y2[0]))


def test_mu_positions_used_are_the_test_envs():  # guards the hand values above
    assert MUS[0] == (100.0, 100.0) and MUS[1] == (300.0, 100.0)


def test_committed_load_by_hand():
    """The association round's view (association.committed_load), K = 4 MUs and M = 2 UAVs choosing
    assoc = [2, 0, 2, 1] (UAV 1, local, UAV 1, UAV 0) with rho = [0.5, 1, 0.25, 1] and edge
    work [0.2, 0.4, 0.1, 0.3]. MU k sees the MUs j < k: counts x M/K = x 0.5 and
    sum rho_j work_j per UAV.
      k = 0: nothing;  k = 1: UAV 1 has MU 0: count 0.5, work 0.5 * 0.2 = 0.1
      k = 2: the same (MU 1 is local);  k = 3: UAV 1 has MUs 0, 2: 1.0, 0.1 + 0.025."""
    p = P.replace(num_mus=4, num_uavs=2)
    got = jax.jit(association.committed_load, static_argnums=3)(
        np.array([2, 0, 2, 1], np.int32), np.array([0.5, 1.0, 0.25, 1.0], np.float32),
        np.array([0.2, 0.4, 0.1, 0.3], np.float32), p,
    )  # fmt: skip
    want = [
        [[0.0, 0.0], [0.0, 0.0]],
        [[0.0, 0.0], [0.5, 0.1]],
        [[0.0, 0.0], [0.5, 0.1]],
        [[0.0, 0.0], [1.0, 0.125]],
    ]  # [k][m] = (count x M/K, work)
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_edge_work_by_hand():
    """D = 1 Mbit, C = 1000 cycles/bit, T = 0.5 s: D C / (T f_max) = 1e9 / (0.5 x 10 GHz)
    = 0.2 of a UAV's CPU, from the scaled task features an MU observes."""
    task = Task(*(np.array([v], np.float32) for v in (1e6, 1000.0, 100.0, 0.3, 0.5)))
    got = jax.jit(lambda task: association.edge_work(observations.task_features(task, P), P))(task)
    want = 1e6 * 1000.0 / (0.5 * P.uav_cpu_max_hz)
    np.testing.assert_allclose(got, [want], rtol=1e-6)
    assert P.uav_cpu_max_hz == 10e9 and want == pytest.approx(0.2)


def test_uplink_observation_by_hand_and_its_sic_order():
    """`obs_uplink`: MU 0 at (100, 100), UAV 0 at (250, 220), H = 200 m, so d^2 = 150^2 +
    120^2 + 200^2 = 76,900 m^2. With nobody transmitting last slot and the radar off (1e-12
    W) its expected SINR there is P rho / (d^2 N0) x eps / (eps + 1) x W_T W_R (the LOS part
    of eq. (7), matched at both arrays), R = B log2(1 + SINR), and it sees u/(1 + u) with
    u = D / (R T). An MU that transmitted last slot raises the others' values (interference),
    except at its own UAV for the MUs it is decoded after (SIC removes the stronger first);
    an MU's own last action never changes its own values."""
    quiet = TUNED.replace(obs_uplink=True, radar_power_max_w=1e-12)
    uavs = [(250.0, 220.0), (600.0, 400.0)]
    obs = to_np(_OBS(make_state(uavs), quiet)).mu
    eps = quiet.rician_k
    snr = quiet.mu_power_w * 10.0 ** (quiet.channel_gain_db / 10.0) / 76_900.0 / quiet.noise_w
    sinr = snr * eps / (eps + 1.0) * quiet.mu_antennas * quiet.uav_antennas
    u = 1e6 / (quiet.bandwidth_hz * math.log2(1.0 + sinr) * 1.0)
    np.testing.assert_allclose(obs.uav_uplink[0, 0, 0], u / (1.0 + u), rtol=1e-4)
    assert obs.uav_uplink.shape == (K, M, 1) and np.all((obs.uav_uplink > 0) & (obs.uav_uplink < 1))

    def seen(last_assoc):
        last = env.MUAction(jnp.array(last_assoc, jnp.int32), f32(0.5, (K,)), f32(0.0, (K,)))
        return to_np(_OBS(make_state(uavs, last=last), quiet)).mu.uav_uplink[..., 0]

    base = seen([0, 0, 0, 0])
    # At UAV 0 MU 3 at (300, 300) is the nearest (strongest, decoded first), MU 0 the farthest.
    strong = seen([0, 0, 0, 1])  # MU 3 offloaded to UAV 0
    weak = seen([1, 0, 0, 0])  # MU 0 offloaded to UAV 0
    np.testing.assert_allclose(strong[3], base[3], rtol=1e-6)  # its own action: no effect
    np.testing.assert_allclose(weak[0], base[0], rtol=1e-6)
    np.testing.assert_allclose(strong[:3, 0], base[:3, 0], rtol=1e-6)  # SIC removed MU 3 first
    assert np.all(strong[:3, 1] > base[:3, 1])  # but at UAV 1 it interferes with everybody
    assert np.all(weak[1:] > base[1:])  # MU 0, decoded last at UAV 0, interferes everywhere
    assert _OBS(make_state(uavs), TUNED).mu.uav_uplink.shape == (K, M, 0)  # off: empty


def test_uplink_observation_is_finite_with_the_uavs_at_one_point():
    """MADDPG's UAVs once all flew into the corner (0, 0) of `default`: there the radar
    signals of the five co-located UAVs make the noise-plus-radar covariance ~5e8 and not
    positive definite in float32, the Cholesky of the rate proxy returned inf / NaN, and
    the NaN observation in the replay buffer made every MADDPG weight NaN (the actors then
    decode to local-only). Such a proxy now counts as no uplink: u/(1 + u) = 1."""
    from uav_iscc import presets, scenarios

    params = scenarios.get("default", **presets.design_overrides("tuned"))
    _, state = env.reset(jax.random.PRNGKey(0), params)
    for pos in (jnp.zeros((params.num_uavs, 2)), jnp.tile(state.uav_pos[:1], (params.num_uavs, 1))):
        obs = to_np(_OBS(state.replace(uav_pos=pos), params))
        for leaf in jax.tree_util.tree_leaves(obs):
            assert np.all(np.isfinite(leaf))
        assert np.all((obs.mu.uav_uplink >= 0) & (obs.mu.uav_uplink <= 1))
    # Away from that corner case the values are the proxy's, strictly inside (0, 1).
    up = to_np(_OBS(state, params)).mu.uav_uplink
    assert np.all((up > 0) & (up < 1))
