"""Property tests of one environment slot and of rollouts (hypothesis).

Random valid actions with their bounds included (rho, eta in {0, 1} or uniform; assoc in
0..M; accelerations beyond a_max; CPU shares in [0, 1], all zeros included) and random
positions, including the degenerate ones: a UAV exactly above an MU or above its target,
UAVs on the corners and edges of the area, two UAVs at the same point. Invariants: every
output finite, energies, latencies and rates >= 0, ||v|| <= v_max, everything inside
[0, X]^2, rewards <= 0 with the bounds the penalty structure implies.

One jitted `step` for one fixed tiny shape (M = 2, K = 3, 2x2 antennas); hypothesis feeds
it numpy arrays of fixed dtype, so it compiles once.

Then the reset layouts (fixed UAV starts by hand, clustered MUs against a Gaussian's mean
distance) and every scenario: a reset and a few random slots per scenario, one jitted
scan each (one compile per preset shape; `slow`: ~70 s on a cold JAX cache, ~8 s warm).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from uav_iscc import env, mdp, scenarios
from uav_iscc.design import EnvSpec
from uav_iscc.physics.compute import Task

P = EnvSpec(num_uavs=2, num_mus=3, uav_antennas=2, mu_antennas=2, episode_length=20)
M, K = P.num_uavs, P.num_mus
X, V_MAX = P.area_side_m, P.v_max_mps

_STEP = jax.jit(env.step)
_RESET = jax.jit(env.reset)

ENERGIES = ("e_loc", "e_dc", "e_off", "e_mu", "e_fly", "e_con", "e_dd", "e_rad", "e_uav")
LATENCIES = ("t_loc", "t_dc", "t_off", "t_dd", "t_com", "latency")


def strong(tree):
    """Same values with the non-weak dtypes `step` returns (avoids a second compile)."""
    return jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)), tree)


def f32(x):
    return jnp.asarray(np.asarray(x, np.float32))


# --------------------------------------------------------------------------- strategies

unit = st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0))
coord = st.one_of(st.sampled_from([0.0, X]), st.floats(0.0, X))
point = st.tuples(coord, coord)


def in_range(lo: float, hi: float):
    return st.one_of(st.sampled_from([lo, hi]), st.floats(lo, hi))


@st.composite
def velocities(draw):
    speed = draw(st.one_of(st.sampled_from([0.0, V_MAX]), st.floats(0.0, V_MAX)))
    angle = draw(st.floats(-math.pi, math.pi))
    v = speed * np.array([math.cos(angle), math.sin(angle)])
    # cos/sin rounding may lift ||v|| a hair above v_max: keep the state itself valid.
    return v * min(1.0, V_MAX / max(np.linalg.norm(v), 1e-12))


@st.composite
def states(draw) -> env.EnvState:
    mu_pos = np.array([draw(point) for _ in range(K)])
    target = np.array([draw(point) for _ in range(M)])
    uav = np.zeros((M, 2))
    for m in range(M):
        mode = draw(st.sampled_from(["free", "above_mu", "above_target", "corner", "same"]))
        if mode == "above_mu":
            uav[m] = mu_pos[draw(st.integers(0, K - 1))]
        elif mode == "above_target":
            uav[m] = target[m]
        elif mode == "corner":
            uav[m] = draw(st.sampled_from([(0.0, 0.0), (X, 0.0), (0.0, X), (X, X)]))
        elif mode == "same" and m > 0:
            uav[m] = uav[m - 1]
        else:
            uav[m] = draw(point)
    task = Task(
        f32([draw(in_range(P.task_bits_min, P.task_bits_max)) for _ in range(K)]),
        f32([draw(in_range(P.cycles_per_bit_min, P.cycles_per_bit_max)) for _ in range(K)]),
        f32([draw(in_range(P.compress_cycles_min, P.compress_cycles_max)) for _ in range(K)]),
        f32([draw(in_range(P.compress_ratio_min, P.compress_ratio_max)) for _ in range(K)]),
        f32([draw(in_range(P.deadline_min_s, P.deadline_max_s)) for _ in range(K)]),
    )
    last = env.MUAction(
        jnp.asarray(np.array([draw(st.integers(0, M)) for _ in range(K)], np.int32)),
        f32([draw(unit) for _ in range(K)]),
        f32([draw(unit) for _ in range(K)]),
    )
    return env.EnvState(
        t=jnp.asarray(draw(st.integers(0, P.episode_length - 1)), jnp.int32),
        uav_pos=f32(uav),
        uav_vel=f32([draw(velocities()) for _ in range(M)]),
        target_pos=f32(target),
        mu_pos=f32(mu_pos),
        mu_speed=f32([draw(st.floats(0.0, 6.0)) for _ in range(K)]),
        mu_dir=f32([draw(st.floats(-math.pi, math.pi)) for _ in range(K)]),
        mu_mean_dir=f32([draw(st.floats(-math.pi, math.pi)) for _ in range(K)]),
        task=task,
        uav_decompress_cycles=f32(
            [draw(in_range(P.decompress_cycles_min, P.decompress_cycles_max)) for _ in range(M)]
        ),
        last_mu_action=last,
    )


@st.composite
def actions(draw) -> env.Actions:
    accel = st.one_of(st.sampled_from([0.0, P.a_max_mps2, -P.a_max_mps2]), st.floats(-60, 60))
    if draw(st.booleans()):
        cpu = np.zeros((M, K))  # no CPU granted at all
    else:
        cpu = np.array([[draw(unit) for _ in range(K)] for _ in range(M)])
    return env.Actions(
        env.MUAction(
            jnp.asarray(np.array([draw(st.integers(0, M)) for _ in range(K)], np.int32)),
            f32([draw(unit) for _ in range(K)]),
            f32([draw(unit) for _ in range(K)]),
        ),
        env.UAVAction(f32([[draw(accel), draw(accel)] for _ in range(M)]), f32(cpu)),
    )


def random_actions(rng: np.random.Generator) -> env.Actions:
    """numpy-drawn actions for rollouts, bounds hit with positive probability."""

    def share(shape):
        u = rng.uniform(size=shape)
        return np.where(rng.uniform(size=shape) < 0.2, np.round(u), u)

    return env.Actions(
        env.MUAction(
            jnp.asarray(rng.integers(0, M + 1, K).astype(np.int32)), f32(share(K)), f32(share(K))
        ),
        env.UAVAction(
            f32(rng.normal(0.0, 8.0, (M, 2))),
            f32(np.zeros((M, K)) if rng.uniform() < 0.2 else share((M, K))),
        ),
    )


# --------------------------------------------------------------------------- invariants


def check_slot(state, acts, out):
    """Invariants of one slot; `state`, `acts` are the inputs, `out` step's outputs."""
    obs, nxt, rew, done, info = jax.tree_util.tree_map(np.asarray, out)
    for name, v in info.items():
        assert np.all(np.isfinite(v)), name
    for leaf in (*jax.tree_util.tree_leaves(obs), *rew):
        assert np.all(np.isfinite(leaf))
    for leaf in jax.tree_util.tree_leaves(nxt):
        assert np.all(np.isfinite(leaf))
    for name in (*ENERGIES, *LATENCIES, "rate", "r_rad", "p_rad", "f_mu", "f_edge"):
        assert np.all(info[name] >= 0), (name, info[name])
    assert np.all(info["p_rad"] <= P.radar_power_max_w * (1 + 1e-6))
    assert np.all(info["f_mu"] <= P.mu_cpu_max_hz * (1 + 1e-6))
    # Each UAV grants at most f_m^max over its MUs (eq. (37g)).
    assert np.all(info["alpha"] @ info["f_edge"] <= P.uav_cpu_max_hz * (1 + 1e-5))
    # Kinematics: ||v|| <= v_max, positions inside the area (UAVs and MUs).
    assert np.all(np.linalg.norm(nxt.uav_vel, axis=-1) <= V_MAX + 1e-4)
    assert np.all(info["uav_speed"] <= V_MAX + 1e-4)
    assert np.all((nxt.uav_pos >= 0) & (nxt.uav_pos <= X))
    assert np.all((nxt.mu_pos >= 0) & (nxt.mu_pos <= X))
    assert np.all(nxt.mu_speed >= 0)
    # Unassociated MUs compute locally: nothing offloaded, nothing sent.
    assoc = np.asarray(acts.mu.assoc)
    local = assoc == 0
    assert np.all(info["rho"][local] == 0) and np.all(info["e_off"][local] == 0)
    assert np.all(info["alpha"][:, local] == 0)
    assert np.all(info["alpha"].sum(axis=0) <= 1)  # at most one UAV per MU
    limit = np.asarray(state.task.deadline, np.float64) * (1 + 1e-6)
    clear = np.abs(info["latency"] - limit) > 1e-5 * limit  # away from the float tie
    assert np.all(info["latency_violation"][clear] == (info["latency"] > limit)[clear])
    # Rewards <= 0. MU, eq. (40): the latency penalty lies in [1, 2), so
    # -2 base < r_k <= -base with base = omega sum_m alpha e_m + e_k >= 0.
    base = P.omega * (info["alpha"].T @ info["e_uav"]) + info["e_mu"]
    assert np.all(rew.mu <= -base * (1 - 1e-5) + 1e-9)
    assert np.all(rew.mu >= -2 * base * (1 + 1e-5) - 1e-9)
    # UAV, eq. (44): every penalty factor is >= 1 and P_dist >= 1, so r_m <= -k2.
    assert np.all(rew.uav <= -P.k2 * (1 - 1e-5))
    assert np.all(rew.mu <= 0) and np.all(rew.uav <= 0)
    # Auto-reset bookkeeping.
    t = int(state.t)
    assert bool(done) == (t == P.episode_length - 1)
    assert int(nxt.t) == (t + 1) % P.episode_length


# --------------------------------------------------------------------------- properties


def _fixed_state(uav, mu, target, vel, t=0) -> env.EnvState:
    return env.EnvState(
        t=jnp.asarray(t, jnp.int32),
        uav_pos=f32(uav),
        uav_vel=f32(vel),
        target_pos=f32(target),
        mu_pos=f32(mu),
        mu_speed=f32([0.0, 6.0, 2.0]),
        mu_dir=f32([0.0, math.pi / 4, -math.pi]),
        mu_mean_dir=f32([0.0, math.pi / 4, -math.pi]),
        task=Task(
            f32([P.task_bits_max] * K),
            f32([P.cycles_per_bit_max] * K),
            f32([P.compress_cycles_max] * K),
            f32([P.compress_ratio_min] * K),
            f32([P.deadline_min_s] * K),
        ),
        uav_decompress_cycles=f32([P.decompress_cycles_max] * M),
        last_mu_action=env.MUAction(jnp.zeros(K, jnp.int32), f32([0.0] * K), f32([0.0] * K)),
    )


def _fixed_actions(assoc, rho, eta, accel, cpu) -> env.Actions:
    return env.Actions(
        env.MUAction(jnp.asarray(np.array(assoc, np.int32)), f32(rho), f32(eta)),
        env.UAVAction(f32(accel), f32(cpu)),
    )


_C = V_MAX / math.sqrt(2)
DEGENERATE = {
    # Both UAVs at the same point, right above MU 0 and above both targets; all offload
    # everything to UAV 0, which grants no CPU at all.
    "same_point_above_mu_and_target": (
        _fixed_state([(300, 300)] * 2, [(300, 300), (300, 300), (0, 0)], [(300, 300)] * 2,
                     [(0, 0), (0, 0)]),
        _fixed_actions([1, 1, 1], [1, 1, 1], [1, 1, 0], [(0, 0), (0, 0)], np.zeros((M, K))),
    ),
    # Corners, at full speed outwards, accelerating far beyond a_max outwards.
    "corners_flying_out": (
        _fixed_state([(0, 0), (X, X)], [(0, 0), (X, X), (0, X)], [(0, 0), (X, X)],
                     [(-_C, -_C), (_C, _C)]),
        _fixed_actions([1, 2, 0], [0.5, 1, 1], [0, 1, 1], [(-60, -60), (60, 60)],
                       np.ones((M, K))),
    ),
    # On an edge, last slot of the episode (auto-reset), everyone local, MU at a corner.
    "edge_last_slot_all_local": (
        _fixed_state([(X, 500), (0, 500)], [(X, 0), (X, 500), (0, 500)], [(X, 500), (0, 0)],
                     [(V_MAX, 0), (0, -V_MAX)], t=P.episode_length - 1),
        _fixed_actions([0, 0, 0], [1, 0, 1], [1, 1, 0], [(5, 0), (0, -5)], np.ones((M, K))),
    ),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(DEGENERATE))
def test_degenerate_slots(case):
    state, acts = DEGENERATE[case]
    for seed in (0, 1):
        check_slot(state, acts, _STEP(jax.random.PRNGKey(seed), state, acts, P))


@settings(max_examples=60, deadline=None)
@given(state=states(), acts=actions(), seed=st.integers(0, 2**31 - 1))
def test_one_slot_invariants(state, acts, seed):
    out = _STEP(jax.random.PRNGKey(seed), state, acts, P)
    check_slot(state, acts, out)


@settings(max_examples=60, deadline=None)
@given(state=states(), acts=actions(), seed=st.integers(0, 2**31 - 1))
def test_one_slot_geometry_is_what_was_drawn(state, acts, seed):
    """Collision and boundary flags agree with the geometry after the move."""
    _, _, _, _, info = _STEP(jax.random.PRNGKey(seed), state, acts, P)
    info = jax.tree_util.tree_map(np.asarray, info)
    pos = np.asarray(state.uav_pos, np.float64)
    vel = np.asarray(state.uav_vel, np.float64)
    # Flown position before the edge clip (independent recomputation of eq. (31)).
    a = np.asarray(acts.uav.accel, np.float64)
    a = a * np.minimum(1.0, P.a_max_mps2 / np.maximum(np.linalg.norm(a, axis=-1), 1e-12))[:, None]
    v1 = vel + a * P.slot_s
    v1 = v1 * np.minimum(1.0, V_MAX / np.maximum(np.linalg.norm(v1, axis=-1), 1e-12))[:, None]
    wanted = pos + 0.5 * (vel + v1) * P.slot_s
    over = np.linalg.norm(wanted - np.clip(wanted, 0, X), axis=-1)
    np.testing.assert_allclose(info["overshoot"], over, atol=2e-3)
    inside = np.clip(wanted, 0, X)
    gap = np.linalg.norm(inside[0] - inside[1])
    if abs(gap - P.d_min_m) > 1e-2:
        np.testing.assert_array_equal(info["collision"], [gap < P.d_min_m] * 2)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_rollout_keeps_invariants(seed):
    """30 slots of random actions from a random reset, through one auto-reset (20 slots)."""
    key = jax.random.PRNGKey(seed)
    rng = np.random.default_rng(seed)
    key, k0 = jax.random.split(key)
    _, state = _RESET(k0, P)
    state = strong(state)
    s = jax.tree_util.tree_map(np.asarray, state)
    assert int(s.t) == 0
    assert np.all((s.uav_pos >= 0) & (s.uav_pos <= X))
    assert np.linalg.norm(s.uav_pos[0] - s.uav_pos[1]) >= P.d_min_m
    assert np.all((s.target_pos >= 0.1 * X) & (s.target_pos <= 0.9 * X))
    dones = 0
    for _ in range(30):
        key, k = jax.random.split(key)
        acts = random_actions(rng)
        out = _STEP(k, state, acts, P)
        check_slot(state, acts, out)
        dones += bool(out[3])
        state = out[1]
    assert dones == 1


# --------------------------------------------------------------------------- reset layouts


_BATCH_RESET = jax.jit(env.batch_reset, static_argnums=2)


def _reset_states(params: EnvSpec, n: int, seed: int = 0) -> env.EnvState:
    """n reset states (numpy) of `params`, one compile per (shape, n)."""
    return jax.tree_util.tree_map(np.asarray, _BATCH_RESET(jax.random.PRNGKey(seed), params, n)[1])


def _pairwise_min(pos: np.ndarray) -> np.ndarray:
    """Smallest UAV-UAV distance of each state, pos [N, M, 2] -> [N]."""
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    d[:, np.arange(pos.shape[1]), np.arange(pos.shape[1])] = np.inf
    return d.min(axis=(1, 2))


# Fig. 11's fixed start: UAV i at ((i mod n) + 1/2, (i div n) + 1/2) * spacing with
# n = ceil(sqrt(M)) and spacing 20 m (docs/model.md): M = 5 -> n = 3, M = 3 -> n = 2,
# M = 10 -> n = 4.
FIXED_STARTS = {
    "default": [(10, 10), (30, 10), (50, 10), (10, 30), (30, 30)],
    "s2-fixed": [(10, 10), (30, 10), (10, 30)],
    "s4-fixed": [(10, 10), (30, 10), (50, 10), (70, 10), (10, 30), (30, 30), (50, 30),
                 (70, 30), (10, 50), (30, 50)],
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(FIXED_STARTS))
def test_reset_fixed_uav_start_is_the_corner_grid(name: str) -> None:
    """`uav_start = "fixed"`: every reset puts the UAVs on the same lower-left grid (hand
    values above, whatever the key), at rest, >= spacing = 20 m >= d_min = 3 m apart; the
    MUs are still drawn inside the area and differ between resets."""
    p = scenarios.get(name, uav_start="fixed")
    assert p.fixed_start_spacing_m == 20.0
    s = _reset_states(p, 3)
    for i in range(3):
        np.testing.assert_allclose(s.uav_pos[i], FIXED_STARTS[name], atol=1e-5)
    np.testing.assert_array_equal(s.uav_vel, 0.0)
    assert np.all(_pairwise_min(s.uav_pos) >= 20.0 - 1e-4)
    assert np.all((s.mu_pos >= 0) & (s.mu_pos <= p.area_side_m))
    assert not np.allclose(s.mu_pos[0], s.mu_pos[1])


def _spread_around_group_means(mu_pos: np.ndarray, groups: int) -> float:
    """Mean distance of each MU from the mean of its group (MU k in group k mod `groups`,
    the cluster assignment of docs/model.md), over resets: mu_pos [N, K, 2]."""
    K = mu_pos.shape[1]
    out = []
    for c in range(groups):
        members = mu_pos[:, np.arange(K) % groups == c]  # [N, n_c, 2]
        out.append(np.linalg.norm(members - members.mean(axis=1, keepdims=True), axis=-1))
    return float(np.mean(np.concatenate(out, axis=1)))


@pytest.mark.parametrize(
    ("name", "clusters", "std"), [("s1-random", 1, 80.0), ("s3-random", 4, 100.0)]
)
def test_reset_clustered_mus_are_clustered(name: str, clusters: int, std: float) -> None:
    """`mu_layout = "clustered"` (64 resets): MUs inside the area and, around their cluster's
    sample mean, at the mean distance of a 2-D Gaussian of std s with n members per cluster:
    s sqrt(pi/2) sqrt(1 - 1/n) (x - mean is Gaussian with variance s^2 (1 - 1/n) per axis):
    s1: 80 * 1.25331 * sqrt(14/15) = 96.87 m; s3 (4 clusters of 15): 100 * ... = 121.08 m
    (centres in [200, 800]^2, >= 2 s from the edges, so the clip changes little).
    The same preset with uniform MUs is ~4x more spread: a uniform point of the 1 km square
    is on average (sqrt 2 + ln(1 + sqrt 2))/6 X = 382.6 m from the centre (~370 m from a
    15-point sample mean)."""
    p = scenarios.get(name)
    assert (p.mu_layout, p.num_clusters, p.cluster_std_m) == ("clustered", clusters, std)
    X = p.area_side_m
    clustered = _reset_states(p, 64).mu_pos
    uniform = _reset_states(p.replace(mu_layout="uniform"), 64).mu_pos
    for pos in (clustered, uniform):
        assert np.all((pos >= 0) & (pos <= X))
    n = p.num_mus // clusters
    expected = std * math.sqrt(math.pi / 2) * math.sqrt(1 - 1 / n)
    got = _spread_around_group_means(clustered, clusters)
    assert got == pytest.approx(expected, rel=0.05)  # measured within 2 % (seeds 0-2)
    spread_uniform = _spread_around_group_means(uniform, clusters)
    assert 340.0 < spread_uniform < 400.0  # measured 367-371 m
    assert spread_uniform > 3 * got


# --------------------------------------------------------------------------- every preset


def _preset_rollout(key: jax.Array, params: EnvSpec, slots: int = 4):
    """Reset, then `slots` auto-reset steps with `mdp.random_actions`: (reset state, per-slot
    (observation, next state, rewards, info)), one jitted scan."""
    k0, k1 = jax.random.split(key)
    _, s0 = env.reset(k0, params)

    def body(s, k):
        k_act, k_step = jax.random.split(k)
        obs, nxt, rew, _, info = env.step(k_step, s, mdp.random_actions(k_act, params), params)
        return nxt, (obs, nxt, rew, info)

    _, out = jax.lax.scan(body, s0, jax.random.split(k1, slots))
    return s0, out


_PRESET_ROLLOUT = jax.jit(_preset_rollout)


@pytest.mark.slow
@pytest.mark.parametrize("name", scenarios.names())
def test_every_preset_rollout_keeps_invariants(name: str) -> None:
    """Every scenario, 4 slots of random actions from a reset: reset UAVs >= d_min
    apart and inside the area; every info value and reward finite; energies, latencies,
    rates >= 0; radar power <= P_max; each UAV grants <= f_max; ||v|| <= v_max; UAVs and
    MUs inside [0, X]^2; the next observations finite; rewards <= 0 (the paper's rewards,
    which every preset uses)."""
    p = scenarios.get(name)
    X, v_max = p.area_side_m, p.v_max_mps
    out = _PRESET_ROLLOUT(jax.random.PRNGKey(11), p)
    s0, (obs, nxt, rew, info) = jax.tree_util.tree_map(np.asarray, out)
    assert _pairwise_min(s0.uav_pos[None])[0] >= p.d_min_m
    for s in (s0, nxt):
        assert np.all((s.uav_pos >= 0) & (s.uav_pos <= X))
        assert np.all((s.mu_pos >= 0) & (s.mu_pos <= X))
        assert np.all(np.linalg.norm(s.uav_vel, axis=-1) <= v_max + 1e-4)
    for k, v in info.items():
        assert np.all(np.isfinite(v)), k
    assert np.all(np.isfinite(rew.mu)) and np.all(np.isfinite(rew.uav))
    assert p.design.reward == "paper" and np.all(rew.mu <= 0) and np.all(rew.uav <= 0)
    for leaf in jax.tree_util.tree_leaves(obs):
        assert np.all(np.isfinite(leaf))
    for k in (*ENERGIES, *LATENCIES, "rate", "r_rad", "p_rad", "f_mu", "f_edge"):
        assert np.all(info[k] >= 0), k
    assert np.all(info["p_rad"] <= p.radar_power_max_w * (1 + 1e-6))
    granted = np.einsum("tmk,tk->tm", info["alpha"], info["f_edge"])
    assert np.all(granted <= p.uav_cpu_max_hz * (1 + 1e-5))
    assert np.all(info["uav_speed"] <= v_max + 1e-4)
    assert info["e_mu"].shape == (4, p.num_mus) and info["e_uav"].shape == (4, p.num_uavs)
    # Random actions offload: some MU of some slot sent data at a positive rate.
    assert np.any(info["rate"] > 0)


def test_start_layouts_share_one_program_and_keep_their_draws() -> None:
    """Fig. 11's pairs (s1/s2: 15 MUs, 3 UAVs; s3/s4: 60, 10) differ only in traced start
    layouts, so one jitted program draws both starts (one trace per size). Its positions
    are those of the concrete params' Python branch, and the clustered MUs those of the
    draw before `num_clusters` was traced: centres drawn n at a time,
    (0.2 + 0.6 U[n, 2]) X, MU k at centre k mod n plus std-scaled normals, clipped."""
    traces = []

    @jax.jit
    def starts(key: jax.Array, p: EnvSpec) -> tuple[jax.Array, jax.Array]:
        traces.append(p.num_mus)
        return env._initial_uav_positions(key, p), env._initial_mu_positions(key, p)

    # The Python branch: the params static, one program per scenario.
    branch = jax.jit(
        lambda key, p: (env._initial_uav_positions(key, p), env._initial_mu_positions(key, p)),
        static_argnums=1,
    )

    @jax.jit
    def draws(key: jax.Array) -> tuple[jax.Array, ...]:
        k_u, k_c, k_n = jax.random.split(key, 3)
        return jax.random.uniform(k_u, (60, 2)), k_c, jax.random.normal(k_n, (60, 2))

    key = jax.random.PRNGKey(3)
    u, k_c, normal = (np.asarray(x) for x in draws(key))
    for name in ("s1-random", "s2-fixed", "s3-random", "s4-fixed"):
        p = scenarios.get(name)
        uav, mu = starts(key, p)
        for got, want in zip((uav, mu), branch(key, p), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-6)  # two programs: rounding
        K, n, X = p.num_mus, p.num_clusters, p.area_side_m
        if p.mu_layout == "clustered":
            centres = (0.2 + 0.6 * np.asarray(jax.random.uniform(k_c, (n, 2)))) * X
            noise = p.cluster_std_m * normal[:K]  # normal draws: the first K of 60 as well
            want = np.clip(centres[np.arange(K) % n] + noise, 0.0, X)
        else:
            want = u[:K] * X
        np.testing.assert_allclose(mu, want, rtol=1e-6, atol=1e-3)
    assert traces == [15, 60]
