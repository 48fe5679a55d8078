"""The association oracle (`algos.assoc_oracle`) against brute force over every
association of `tiny`-sized slots (M = 2, K = 4: 3^4 = 81 associations), and its
relation to the allocation oracle it calls."""

from __future__ import annotations

import functools
import itertools

import jax
import numpy as np
import pytest

from uav_iscc import env, scenarios, slot
from uav_iscc.algos import assoc_oracle, heuristics, oracle

PARAMS = scenarios.get("tiny")
SLOTS = 6
ALL = np.array(list(itertools.product(range(PARAMS.num_uavs + 1), repeat=PARAMS.num_mus)))


@functools.cache
def slot_case(i: int) -> tuple[env.EnvState, jax.Array, env.MUAction]:
    """Slot i: a reset state (positions, tasks), the slot's fading key, energy-min's MUs."""
    _, state = jax.jit(env.reset)(jax.random.PRNGKey(100 + i), PARAMS)
    mu = jax.jit(heuristics.get("energy-min").mu)(jax.random.PRNGKey(0), state, PARAMS)
    return state, jax.random.PRNGKey(200 + i), mu


@pytest.mark.parametrize("i", range(SLOTS))
def test_search_finds_the_brute_force_optimum(i: int) -> None:
    """The local search, from energy-min's association, ends at the association that
    brute force finds best for the same score (fewest late MUs, then least allocation
    energy, `association_costs`); and the env objective of its final solve is at most
    that of the brute-force association under `oracle.solve_slot`."""
    state, key, mu = slot_case(i)
    late, cost = assoc_oracle.association_costs(state, ALL, PARAMS, key)
    best = int(np.lexsort((cost, late))[0])
    start = oracle.effective_assoc(mu, PARAMS)
    found, summary = assoc_oracle.search(state, PARAMS, key, [start])
    assert summary["late"] == late[best]
    # (float32 rates from batches of other shapes differ in the last bits)
    assert summary["energy"] <= cost[best] * (1 + 1e-5), (found, ALL[best])
    _, _, sol = assoc_oracle.solve_association(state, PARAMS, key, starts=[mu])
    _, _, brute = oracle.solve_slot(state, ALL[best], PARAMS, key)
    violations = lambda s: int(np.sum(s["metrics"]["latency_violation"]))  # noqa: E731
    assert violations(sol) <= violations(brute)
    if violations(sol) == violations(brute):
        assert sol["objective"] <= brute["objective"] * (1 + 1e-5)


@pytest.mark.parametrize("i", range(3))
def test_association_oracle_is_achievable_and_no_worse_than_its_start(i: int) -> None:
    """Its objective is the env's own at the actions it returns (an achievable value), and
    it is no worse than the allocation oracle on the association it starts from."""
    state, key, mu = slot_case(i)
    accel = jax.numpy.zeros((PARAMS.num_uavs, 2))
    mu_o, cpu, sol = assoc_oracle.solve_association(state, PARAMS, key, accel, starts=[mu])
    request = PARAMS.replace(cpu_shares="request")
    info, _ = jax.jit(slot.slot_metrics)(
        key, state, env.Actions(mu_o, env.UAVAction(accel, cpu)), request
    )
    assert float(info["objective"]) == pytest.approx(sol["objective"], rel=1e-6)
    _, _, own = oracle.solve_slot(state, mu, PARAMS, key, accel)
    late = lambda s: int(np.sum(s["metrics"]["latency_violation"]))  # noqa: E731
    assert (late(sol), sol["objective"]) <= (late(own), own["objective"])
    np.testing.assert_array_equal(np.asarray(mu_o.assoc), sol["assoc"])


def test_costs_count_local_mus_at_their_dvfs_energy() -> None:
    """All-local scores each MU's local energy at its DVFS frequency, kappa_1 f^2 D C with
    f = D C / T capped at f_max (eqs. (19), (25), item 12), and counts the MUs that the
    capped frequency cannot finish in time as late."""
    state, key, _ = slot_case(0)
    late, cost = assoc_oracle.association_costs(state, np.zeros((1, PARAMS.num_mus)), PARAMS, key)
    t = state.task
    cycles = np.asarray(t.bits, np.float64) * np.asarray(t.cycles_per_bit, np.float64)
    f = np.minimum(cycles / np.asarray(t.deadline, np.float64), PARAMS.mu_cpu_max_hz)
    assert cost[0] == pytest.approx(float(np.sum(PARAMS.kappa_mu * f**2 * cycles)), rel=1e-9)
    assert late[0] == int(np.sum(cycles / PARAMS.mu_cpu_max_hz > np.asarray(t.deadline)))
