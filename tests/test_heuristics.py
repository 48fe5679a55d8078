"""The heuristic baselines of docs/baselines.md obey their definitions, checked through the env.

Every policy runs through `evaluation.run_episode` on the tiny scenario (M = 2, K = 4,
20 slots), in one program for the schemes that share their params (`episodes`), on the
same three episode keys, so all policies see the same MU trajectories and task draws.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import env, evaluation, presets, scenarios
from uav_iscc.algos import heuristics
from uav_iscc.algos.policy import Policy

PARAMS = scenarios.get("tiny")
KEYS = [jax.random.PRNGKey(i) for i in range(3)]
NEW = [
    "energy-min", "energy-min-le", "energy-min-nc", "no-computation", "accuracy-max",
    "local-only", "nearest-offload",
]  # fmt: skip


# The schemes evaluated with the same params (all but accuracy-max, whose radar runs at
# P_rad^max) share one program: `evaluation.run_episode` under a policy that picks the
# scheme's rules with `lax.switch` on a traced index, so the episode loop and the env step
# compile once for all of them, not once per scheme.
SAME_PARAMS = tuple(n for n in heuristics.POLICIES if n != "accuracy-max")


def switched(index: jax.Array, names: tuple[str, ...]) -> Policy:
    """The policy `names[index]` (a traced index: every scheme's rules are in the program)."""
    rules = [heuristics.get(n) for n in names]

    def mu(key: jax.Array, state: env.EnvState, params) -> env.MUAction:
        return jax.lax.switch(index, [r.mu for r in rules], key, state, params)

    def uav(key: jax.Array, state: env.EnvState, m: env.MUAction, params) -> env.UAVAction:
        return jax.lax.switch(index, [r.uav for r in rules], key, state, m, params)

    return Policy(mu, uav)


@functools.cache
def _episodes_program(names: tuple[str, ...]):
    params = heuristics.policy_params(names[0], PARAMS)
    assert all(heuristics.policy_params(n, PARAMS) == params for n in names)

    @jax.jit
    def run(index: jax.Array, keys: jax.Array) -> tuple[dict, dict]:
        episode = lambda k: evaluation.run_episode(k, params, switched(index, names))  # noqa: E731
        return jax.vmap(episode)(keys)

    return run


@functools.cache
def episodes(name: str) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(info, trajectory) of policy `name` under its own params, stacked over KEYS."""
    names = SAME_PARAMS if name in SAME_PARAMS else (name,)
    out = _episodes_program(names)(jnp.int32(names.index(name)), jnp.stack(KEYS))
    return jax.tree_util.tree_map(np.asarray, out)


def target_distance(traj: dict[str, np.ndarray]) -> np.ndarray:
    """UAV-target horizontal distance [episodes, T + 1, M]."""
    return np.linalg.norm(traj["uav_pos"] - traj["target_pos"][:, None], axis=-1)


def test_registry_and_params_transforms() -> None:
    """The registry holds exactly the schemes (greedy, random, NEW); each is evaluated in
    the environment it is given, accuracy-max also with the radar at P_rad^max, and
    nothing else of the params changes. Checked from the `tuned` preset's params (CPU
    action "least_energy", other rewards and observations) with more changes."""
    assert set(heuristics.POLICIES) == {"greedy", "random", *NEW}
    for name in heuristics.POLICIES:
        assert isinstance(heuristics.get(name), Policy)
    tuned = presets.design_overrides("tuned")
    p = PARAMS.replace(**tuned, omega=0.004, radar_power_max_w=6.0, num_mus=5)
    assert p.design.cpu_shares == "least_energy" and not p.radar_full_power
    acc = heuristics.policy_params("accuracy-max", p)
    assert acc == p.replace(radar_full_power=True)
    assert heuristics.accuracy_max_params(p) == acc
    for name in heuristics.POLICIES:
        if name != "accuracy-max":
            assert heuristics.policy_params(name, p) == p, name
    for bad in (lambda: heuristics.get("nope"), lambda: heuristics.policy_params("nope", p)):
        with pytest.raises(ValueError, match="unknown policy 'nope'; allowed: ") as err:
            bad()
        allowed = str(err.value).split("allowed: ")[1].split(", ")
        assert sorted(allowed) == sorted(heuristics.POLICIES)


@pytest.mark.parametrize("name", list(heuristics.POLICIES))
def test_jittable_and_finite(name: str) -> None:
    info, traj = episodes(name)
    for key, v in {**info, **traj}.items():
        if np.issubdtype(v.dtype, np.floating):
            assert np.all(np.isfinite(v)), f"{name}: {key} not finite"
    # Actions stay in range: requests never exceed a UAV's f_max.
    assert np.all(info["f_edge"] <= PARAMS.uav_cpu_max_hz * (1 + 1e-5))


def test_no_computation_never_computes_at_the_edge() -> None:
    info, traj = episodes("no-computation")
    assert not info["offloads"].any()
    assert np.all(info["rho"] == 0) and np.all(info["eta"] == 0)
    assert np.all(info["e_con"] == 0) and np.all(info["e_dd"] == 0)
    assert np.all(info["f_edge"] == 0)
    # UAVs fly to their sensing targets.
    d = target_distance(traj)
    assert np.all(d[:, -1] <= d[:, 0] + 1e-3)
    assert np.all(d[:, -1] < np.maximum(d[:, 0] - 50.0, 5.0))


def test_energy_min_nc_offloads_without_compressing() -> None:
    """energy-min-nc is energy-min with eta = 0: it offloads, but never compresses, so no
    compression or decompression energy is spent (eqs. (25), (30))."""
    info, _ = episodes("energy-min-nc")
    assert info["offloads"].any()
    assert np.all(info["eta"] == 0)
    assert np.all(info["e_dc"] == 0) and np.all(info["e_dd"] == 0)


def test_local_only_computes_everything_locally() -> None:
    info, _ = episodes("local-only")
    assert not info["offloads"].any()
    assert np.all(info["rho"] == 0)
    assert np.all(info["e_off"] == 0) and np.all(info["t_off"] == 0)
    assert np.all(info["rate"] == 0)
    assert np.all(info["e_con"] == 0) and np.all(info["e_dd"] == 0)


def test_nearest_offload_is_full_offload_to_the_nearest_uav() -> None:
    info, traj = episodes("nearest-offload")
    # Slot t is played from the positions at index t of the trajectory.
    mu, uav = traj["mu_pos"][:, :-1], traj["uav_pos"][:, :-1]  # [E, T, K, 2], [E, T, M, 2]
    nearest = np.argmin(np.linalg.norm(mu[..., :, None, :] - uav[..., None, :, :], axis=-1), -1)
    assert info["offloads"].all()
    np.testing.assert_array_equal(info["serving"], nearest)
    assert np.all(info["rho"] == 1) and np.all(info["eta"] == 0)
    # Even CPU split: every MU of UAV m gets f_max / |K_m|.
    n = info["alpha"].sum(-1)  # [E, T, M]
    expected = PARAMS.uav_cpu_max_hz / np.take_along_axis(n, info["serving"], axis=-1)
    np.testing.assert_allclose(info["f_edge"], expected, rtol=1e-5)


def test_accuracy_max_full_power_and_flies_to_targets() -> None:
    info, traj = episodes("accuracy-max")
    np.testing.assert_allclose(info["p_rad"], PARAMS.radar_power_max_w)
    d = target_distance(traj)
    assert np.all(np.diff(d, axis=1) <= 0.5), "distance to target must not grow"
    assert np.all(d[:, -1] < np.maximum(d[:, 0] - 50.0, 5.0))
    # The MUs still offload (energy-min's rule): most tasks go to a UAV, deadlines held.
    assert info["offloads"].mean() > 0.5
    assert info["latency_violation"].mean() < episodes("local-only")[0]["latency_violation"].mean()


def test_accuracy_max_senses_at_least_as_well_as_energy_min() -> None:
    acc, _ = episodes("accuracy-max")
    emin, _ = episodes("energy-min")
    assert acc["r_rad"].sum(-1).mean() > emin["r_rad"].sum(-1).mean()


def test_energy_min_beats_local_and_nearest_offload_on_the_objective() -> None:
    obj = {n: episodes(n)[0]["objective"].mean(axis=1) for n in NEW}  # per episode
    assert np.all(obj["energy-min"] <= obj["local-only"])
    assert np.all(obj["energy-min"] <= obj["nearest-offload"])
    # Same MU trajectories for every policy (the env's MU mobility ignores the actions), to
    # float32 rounding: the schemes' rules are different branches of the program.
    np.testing.assert_allclose(
        episodes("energy-min")[1]["mu_pos"], episodes("local-only")[1]["mu_pos"], rtol=1e-6
    )


def test_energy_min_meets_more_deadlines_than_local_only() -> None:
    v_min = episodes("energy-min")[0]["latency_violation"].mean()
    v_loc = episodes("local-only")[0]["latency_violation"].mean()
    assert v_loc > 0.3  # local is often infeasible
    assert v_min < v_loc
    assert v_min <= 0.05


def test_energy_min_actions_are_on_its_grid() -> None:
    info, _ = episodes("energy-min")
    rho, eta, off = info["rho"], info["eta"], info["offloads"]
    assert np.all((rho > 0) == off), "assoc = 0 exactly when nothing is offloaded"
    grid = np.asarray(heuristics.RHO_GRID, np.float32)
    assert np.all(np.isclose(rho[off][:, None], grid[None]).any(-1))
    eta_grid = np.asarray(heuristics.ETA_GRID, np.float32)
    assert np.all(np.isclose(eta[off][:, None], eta_grid[None]).any(-1))
    assert off.mean() > 0.5


def test_energy_min_is_vmappable() -> None:
    _, states = jax.jit(lambda k: env.batch_reset(k, PARAMS, 3))(jax.random.PRNGKey(7))
    policy = heuristics.get("energy-min")

    def act(key: jax.Array, state: env.EnvState) -> tuple[env.MUAction, env.UAVAction]:
        mu = policy.mu(key, state, PARAMS)
        return mu, policy.uav(key, state, mu, PARAMS)

    keys = jax.random.split(jax.random.PRNGKey(8), 3)
    mu_b, uav_b = jax.jit(jax.vmap(act))(keys, states)
    one = jax.jit(act)
    for i in range(3):
        mu_i, uav_i = one(keys[i], jax.tree_util.tree_map(lambda x, i=i: x[i], states))
        np.testing.assert_array_equal(mu_b.assoc[i], mu_i.assoc)
        np.testing.assert_allclose(mu_b.rho[i], mu_i.rho, atol=1e-6)
        np.testing.assert_allclose(uav_b.cpu[i], uav_i.cpu, rtol=1e-4, atol=1e-6)
    assert jnp.all(jnp.sum(uav_b.cpu, axis=-1) <= 1 + 1e-5)


def test_schemes_run_under_the_environments_cpu_rule() -> None:
    """Under CPU requests a scheme's UAV CPU action is its request shares; under
    least-energy shares it asks for nothing above each MU's least-energy frequency (r = 0,
    `heuristics.cpu_action`), like a learner of that environment that does not know
    better. The MU side and the flight do not depend on the rule."""
    _, states = jax.jit(lambda k: env.batch_reset(k, PARAMS, 2))(jax.random.PRNGKey(5))
    state = jax.tree_util.tree_map(lambda x: x[0], states)
    least = PARAMS.replace(cpu_shares="least_energy")
    key = jax.random.PRNGKey(6)
    for name in ("energy-min", "energy-min-le", "greedy", "nearest-offload", "accuracy-max"):
        policy = heuristics.get(name)
        by_rule = {}
        for p in (PARAMS, least):
            q = heuristics.policy_params(name, p)
            mu = jax.jit(policy.mu)(key, state, q)
            by_rule[p.design.cpu_shares] = (mu, jax.jit(policy.uav)(key, state, mu, q))
        (mu_r, uav_r), (mu_l, uav_l) = by_rule["request"], by_rule["least_energy"]
        np.testing.assert_array_equal(mu_r.assoc, mu_l.assoc)
        np.testing.assert_array_equal(mu_r.rho, mu_l.rho)
        np.testing.assert_array_equal(uav_r.accel, uav_l.accel)
        assert float(jnp.sum(uav_r.cpu)) > 0, name  # its MUs offload: it requests CPU
        np.testing.assert_array_equal(uav_l.cpu, 0.0)
