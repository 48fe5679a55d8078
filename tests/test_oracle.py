"""The optimisation reference (`algos.oracle`) against the heuristics and a brute force.

All objectives are the env's own (`slot.slot_metrics` at the returned actions and the same
fading key), so every comparison is between achievable values of the same slot.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import env, evaluation, scenarios, seeds, slot
from uav_iscc.algos import heuristics, oracle
from uav_iscc.metrics import summarize
from uav_iscc.physics import compute, energy

PARAMS = scenarios.get("tiny")
HEURISTICS = ["energy-min", "greedy", "nearest-offload", "local-only", "no-computation"]
HEURISTICS += ["accuracy-max"]
REL = 1e-6  # float32 objectives of ~0.1-1 J


@functools.cache
def tiny_states() -> list[tuple[env.EnvState, jax.Array]]:
    """(state, slot key) pairs along two energy-min episodes of `tiny` (every 4th slot)."""
    out = []
    policy = heuristics.get("energy-min")
    for seed in (0, 1):
        _, state = oracle._reset(jax.random.PRNGKey(seed), PARAMS)
        for t, k in enumerate(jax.random.split(jax.random.PRNGKey(10 + seed), 12)):
            mu, uav, k_env = oracle._base_actions(k, state, policy, PARAMS)
            if t % 4 == 0:
                out.append((state, k))
            state, _ = oracle._step(k_env, state, env.Actions(mu, uav), PARAMS)
    return out


def heuristic_slot(name: str, state: env.EnvState, k: jax.Array):
    """(params, mu, uav, slot key, env metrics) of heuristic `name` in this slot."""
    params = heuristics.policy_params(name, PARAMS)
    mu, uav, k_env = oracle._base_actions(k, state, heuristics.get(name), params)
    key = oracle.slot_key(k_env)
    m = oracle._metrics(key, state, env.Actions(mu, uav), params)
    return params, mu, uav, key, {n: np.asarray(v) for n, v in m.items()}


@pytest.mark.parametrize("name", HEURISTICS)
def test_never_worse_than_a_heuristic(name: str) -> None:
    """Same association, positions, accelerations and fading: the oracle's objective is at
    most the heuristic's whenever the heuristic meets its deadlines, and it never misses
    more deadlines than the heuristic."""
    compared = 0
    for state, k in tiny_states():
        params, mu, uav, key, m = heuristic_slot(name, state, k)
        a, cpu, info = oracle.solve_slot(state, mu, params, key, uav.accel)
        om = info["metrics"]
        np.testing.assert_array_equal(np.asarray(a.assoc), oracle.effective_assoc(mu, params))
        assert om["latency_violation"].sum() <= m["latency_violation"].sum()
        assert np.all(np.asarray(cpu).sum(axis=1) <= 1.0 + 1e-6)
        if not m["offloads"].any():  # all local: nothing to allocate, the same slot
            np.testing.assert_allclose(info["objective"], float(m["objective"]), rtol=REL)
        if not m["latency_violation"].any():
            compared += 1
            assert info["objective"] <= float(m["objective"]) * (1 + REL), (name, compared)
            assert not om["latency_violation"].any()
    # Local-only rules miss deadlines in every sampled slot (58 % of tasks cannot finish
    # locally); nearest-offload often does. The others must be compared often.
    assert compared >= {"local-only": 0, "no-computation": 0, "nearest-offload": 1}.get(name, 4)


def test_local_association_reproduces_local_only() -> None:
    """Association all-local: rho = eta = 0, no CPU, and local-only's objective."""
    for state, k in tiny_states()[:3]:
        params, _, uav, key, m = heuristic_slot("local-only", state, k)
        a, cpu, info = oracle.solve_slot(
            state, np.zeros(PARAMS.num_mus, np.int32), params, key, uav.accel
        )
        assert np.all(np.asarray(a.assoc) == 0) and np.all(np.asarray(a.rho) == 0)
        assert np.all(np.asarray(a.eta) == 0) and np.all(np.asarray(cpu) == 0)
        np.testing.assert_allclose(info["objective"], float(m["objective"]), rtol=1e-6)
        np.testing.assert_allclose(info["metrics"]["e_mu"], m["e_mu"], rtol=1e-6)


def test_rho_zero_counts_as_local() -> None:
    K = PARAMS.num_mus
    mu = env.MUAction(jnp.array([1, 2, 1, 0]), jnp.array([0.0, 0.5, 0.3, 0.9]), jnp.zeros(K))
    np.testing.assert_array_equal(oracle.effective_assoc(mu, PARAMS), [0, 2, 1, 0])


def _random_model_inputs(seed: int, n: int = 1000) -> tuple[oracle._MU, tuple]:
    """n random MUs over `PARAMS`' task ranges, as the oracle's float64 `_MU` rows, and
    random (rho, eta, edge frequency) [n, 1] within the solver's bounds."""
    rng = np.random.default_rng(seed)
    p = PARAMS
    u = object.__new__(oracle._MU)
    u.task = compute.Task(
        *(
            rng.uniform(lo, hi, (n, 1))
            for lo, hi in (
                (p.task_bits_min, p.task_bits_max),
                (p.cycles_per_bit_min, p.cycles_per_bit_max),
                (p.compress_cycles_min, p.compress_cycles_max),
                (0.1, 0.9),
                (0.2, 1.0),
            )
        )
    )
    u.Jm = rng.uniform(p.decompress_cycles_min, p.decompress_cycles_max, (n, 1))
    u.R = rng.uniform(1e6, 1e8, (n, 1))
    u.params = p
    rho = rng.uniform(oracle.RHO_MIN, 1.0, (n, 1))
    eta = rng.uniform(0.0, 1.0, (n, 1))
    f_edge = rng.uniform(1e-6, 1.0, (n, 1)) * p.uav_cpu_max_hz
    return u, (rho, eta, f_edge)


def test_polish_twin_mirrors_the_physics() -> None:
    """The polish's edge cost `oracle._polish_edge_cost` (omega kappa_2 f^2 L) equals
    omega `energy.edge_energy` (eqs. (29) + (30)) but for float64 rounding, on random MUs
    and random points of the polish's bounds; and `compute.offloaded_branch`, which the
    polish calls (t_off + L / f^e), is the env's t_off + t_dd + t_com (eqs. (22), (23)) but
    for rounding."""
    u, (rho, eta, f_edge) = _random_model_inputs(0)
    t_off = compute.offload_latency(u.task, rho, eta, u.R)
    load = compute.edge_cycles(u.task, rho, eta, u.Jm)
    twin = oracle._polish_edge_cost(load, f_edge, PARAMS)
    owner = PARAMS.omega * energy.edge_energy(load, f_edge, PARAMS)
    assert twin.dtype == owner.dtype == np.float64
    np.testing.assert_allclose(twin, owner, rtol=1e-14, atol=0.0)
    branch = compute.offloaded_branch(t_off, load, f_edge)
    terms = compute.edge_branch_latency(
        t_off,
        compute.decompression_latency(u.task, rho, eta, u.Jm, f_edge),
        compute.edge_latency(u.task, rho, f_edge),
    )
    np.testing.assert_allclose(branch, terms, rtol=1e-14, atol=0.0)


# --------------------------------------------------------------------------- brute force

SMALL = scenarios.get("tiny").replace(num_uavs=1, num_mus=2)


@jax.jit
def _mu_table(key, state, j, rho, eta, req, params):
    """MU j at every (rho, eta, CPU request) point, through slot.slot_metrics; the other MU
    transmits (rho = 0.5) with request 0, so it neither changes MU j's rate nor adds edge
    energy. Returns (MU j's energy + omega edge energy, MU j late)."""
    K, M = params.num_mus, params.num_uavs

    def one(r, e, c):
        mu = env.MUAction(
            jnp.ones(K, jnp.int32), jnp.full(K, 0.5).at[j].set(r), jnp.zeros(K).at[j].set(e)
        )
        uav = env.UAVAction(jnp.zeros((M, 2)), jnp.zeros((M, K)).at[0, j].set(c))
        m, _ = slot.slot_metrics(key, state, env.Actions(mu, uav), params)
        return m["e_mu"][j] + params.omega * jnp.sum(m["e_con"] + m["e_dd"]), m[
            "latency_violation"
        ][j]

    return jax.vmap(one)(rho, eta, req)


def brute_force(key, state, n_rho=25, n_eta=11, n_req=201) -> float:
    """Least allocation energy of the 1-UAV, 2-MU slot over the product grid
    rho in {0.04, ..., 1} x eta in {0, 0.1, ..., 1} x request in {0, 0.005, ..., 1} per MU,
    with r_1 + r_2 <= 1 (no rescaling); inf if no grid point meets both deadlines.

    Exhaustive over the product grid: the slot's energy is MU 1's terms plus MU 2's (each
    MU's latency and energy depend only on its own (rho, eta, request) once both transmit),
    so the grid minimum is min_{r1 + r2 <= 1} V_1(r1) + V_2(r2), V_j(r) the best of MU j's
    (rho, eta) grid at request r.
    """
    R, E, F = np.meshgrid(
        np.linspace(0, 1, n_rho + 1)[1:],
        np.linspace(0, 1, n_eta),
        np.linspace(0, 1, n_req),
        indexing="ij",
    )
    pts = [jnp.asarray(x.ravel(), jnp.float32) for x in (R, E, F)]
    V = []
    for j in range(2):
        cost, late = _mu_table(key, state, jnp.int32(j), *pts, SMALL)
        cost = np.where(np.asarray(late), np.inf, np.asarray(cost, np.float64)).reshape(R.shape)
        V.append(cost.min(axis=(0, 1)))
    r = np.linspace(0, 1, n_req)
    total = np.where(r[:, None] + r[None, :] <= 1 + 1e-9, V[0][:, None] + V[1][None, :], np.inf)
    return float(total.min())


def small_states() -> list[tuple[env.EnvState, jax.Array]]:
    """Three slots with the UAV above the MUs' centroid and one with it 400 m away."""
    out = []
    for s in (0, 1, 3, 5):
        k1, k2 = jax.random.split(jax.random.PRNGKey(100 + s))
        _, state = env.reset(k1, SMALL)
        centre = jnp.mean(state.mu_pos, 0, keepdims=True)
        shift = jnp.array([[400.0, 0.0]]) if s == 5 else 0.0
        out.append((state.replace(uav_pos=jnp.clip(centre + shift, 0, 1000)), k2))
    return out


def test_matches_brute_force() -> None:
    """On 1 UAV and 2 MUs the oracle is within 2 % of the brute force's grid minimum
    (allocation energy) and not above it by more than 2e-4. Grid resolution: a request
    step of 0.005 f_max = 50 MHz is 2.5-5 % of the ~1-2 GHz an MU needs here; rounding
    the frequency up by that much raises its edge energy (~f^2) by up to 5-10 %, about a
    third of the allocation energy, i.e. <= ~3 %. The offload share's step is 0.04 (25
    points; a quarter of the slot_metrics calls of a 0.01 step). Measured on these slots:
    the oracle 0.46-0.99 % below the grid minimum (with a 0.01 step: 0.12-0.30 % below,
    and 1.0e-4 above it on one slot, where the brute force's point meets the deadline
    within the env's float32 tolerance (1e-6 T) that the oracle does not use: it keeps
    1e-5 T in hand). Also: whenever the grid holds a point that meets both deadlines, the
    oracle meets both."""
    feasible = 0
    for state, key in small_states():
        _, _, info = oracle.solve_slot(state, np.ones(2, np.int32), SMALL, key)
        m = info["metrics"]
        alloc = info["objective"] - SMALL.omega * float(np.sum(m["e_fly"] + m["e_rad"]))
        bf = brute_force(key, state)
        if np.isfinite(bf):
            feasible += 1
            assert not m["latency_violation"].any()
            assert alloc <= bf * (1 + 2e-4) + 1e-8
            assert (bf - alloc) / alloc <= 0.02
        else:
            assert info["late"].any()
    assert feasible >= 3


# --------------------------------------------------------------------------- evaluation


def test_oracle_gap_and_episode_summary() -> None:
    """oracle_gap on energy-min's own episode: it meets its deadlines in most visited
    slots, and there the oracle (same association, positions and fading) is no worse.
    The oracle's episodes: the summary is `summarize` of its infos, the trajectory is
    energy-min's (same keys, same association and motion), and every slot's objective is
    at most energy-min's where energy-min meets its deadlines."""
    policy = heuristics.get("energy-min")
    record = evaluation.episodes(policy, PARAMS, 1, "validation")
    gap = evaluation.oracle_gap(record, PARAMS, every=5)
    assert gap["slots"] == 4
    assert gap["on_time_slots"] >= 2, gap
    assert gap["gap_pct_on_time_slots"] >= -1e-4
    assert gap["oracle_latency_violation_pct"] <= gap["policy_latency_violation_pct"]
    with pytest.raises(ValueError, match="every"):
        evaluation.oracle_gap(record, PARAMS, every=0)

    key = seeds.episode_keys("validation", 1)[0]  # evaluate's first episode key
    infos, traj = oracle.run_oracle_episode(key, PARAMS)
    summary, _ = oracle.evaluate_oracle(PARAMS, episodes=1, split="validation")
    want = {k: v for k, v in summarize({k: v[None] for k, v in infos.items()}).items()}
    for k, v in want.items():
        assert summary[k] == pytest.approx(v, rel=1e-6), k
    assert summary["oracle_solve_s_median"] > 0
    # energy-min itself on the same keys, slot by slot as evaluation.run_episode does.
    k_reset, k_run = jax.random.split(key)
    _, state = oracle._reset(k_reset, PARAMS)
    compared = 0
    for t, k in enumerate(jax.random.split(k_run, PARAMS.episode_length)):
        mu, uav, k_env = oracle._base_actions(k, state, policy, PARAMS)
        state, info = oracle._step(k_env, state, env.Actions(mu, uav), PARAMS)
        np.testing.assert_allclose(traj["uav_pos"][t + 1], np.asarray(state.uav_pos), rtol=1e-6)
        assert infos["latency_violation"][t].sum() <= np.asarray(info["latency_violation"]).sum()
        if not np.asarray(info["latency_violation"]).any():
            compared += 1
            assert infos["objective"][t] <= float(info["objective"]) * (1 + REL)
    assert compared >= PARAMS.episode_length // 2
