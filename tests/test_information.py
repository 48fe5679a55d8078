"""Who knows what: which observation parts read other MUs' state (docs/model.md, "Who knows
what (observations)").

Eq. (38) gives MU k its own index, task and position and every UAV's position, nothing of
the other MUs. On the `tiny` scenario, every MU offloading last slot, each test changes one
thing of ONE other MU j (its position, task, motion, or last-slot association, rho or eta)
and compares MU k's observation part by part: under the `paper` env params no part
changes; under `tuned` exactly the parts that `observations.MU_PEER_INPUTS` declares for that input
change. A new part that reads other MUs without being declared there fails here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import env, observations, presets, scenarios
from uav_iscc.algos import association
from uav_iscc.design import EnvSpec

PRESETS = {name: scenarios.get("tiny", **presets.design_overrides(name)) for name in presets.NAMES}
# The tuned observation (the uplink part from the UAVs' interference broadcast) with the
# uplink part computed from the full state instead.
PRESETS["tuned-state"] = PRESETS["tuned"].replace(obs_uplink_source="state")


def _peer_inputs(params: EnvSpec) -> dict[str, frozenset[str]]:
    """`observations.MU_PEER_INPUTS` under `params`' uplink source."""
    if params.design.obs_uplink_source == "broadcast":
        return {**observations.MU_PEER_INPUTS, "uav_uplink": observations.BROADCAST_UPLINK_INPUTS}
    return observations.MU_PEER_INPUTS


_MU_OBS = jax.jit(observations.mu_observation, static_argnums=1)
_UAV_OBS = jax.jit(observations.uav_observation, static_argnums=2)


def _state(params: EnvSpec) -> env.EnvState:
    """A reset of `tiny` where every MU offloaded last slot (MU k to UAV k mod M), so that
    each MU's last-slot choice and position matter to the parts that read them."""
    _, state = env.reset(jax.random.PRNGKey(3), params)
    K, M = params.num_mus, params.num_uavs
    last = env.MUAction(
        (1 + jnp.arange(K) % M).astype(jnp.int32), jnp.full((K,), 0.5), jnp.full((K,), 0.3)
    )
    return state.replace(last_mu_action=last)


def _perturbations(state: env.EnvState, j: int, params: EnvSpec) -> dict[str, env.EnvState]:
    """One state per input of MU j, that input changed and nothing else."""
    X, M = params.area_side_m, params.num_uavs
    far = jnp.where(state.mu_pos[j] < X / 2, 0.95 * X, 0.05 * X)  # the farthest corner
    last = state.last_mu_action
    task = jax.tree_util.tree_map(lambda a: a.at[j].set(0.9 * a[j]), state.task)
    return {
        "mu_pos": state.replace(mu_pos=state.mu_pos.at[j].set(far)),
        "task": state.replace(task=task),
        "motion": state.replace(
            mu_speed=state.mu_speed.at[j].add(1.0),
            mu_dir=state.mu_dir.at[j].add(1.0),
            mu_mean_dir=state.mu_mean_dir.at[j].add(1.0),
        ),
        "last_assoc": state.replace(
            last_mu_action=last._replace(assoc=last.assoc.at[j].set(1 + last.assoc[j] % M))
        ),
        "last_rho": state.replace(last_mu_action=last._replace(rho=last.rho.at[j].set(0.0))),
        "last_eta": state.replace(last_mu_action=last._replace(eta=last.eta.at[j].set(0.9))),
    }


def _changed(a: observations.MUObservation, b: observations.MUObservation, k: int) -> set[str]:
    """The parts of MU k's observation that differ between a and b (any bit)."""
    return {f for f in a._fields if not np.array_equal(getattr(a, f)[k], getattr(b, f)[k])}


def test_declared_inputs_name_parts_and_perturbations() -> None:
    """`MU_PEER_INPUTS` names MUObservation parts, and only inputs this file changes; each
    part that reads other MUs, and the committed load, names the UAV broadcast that would
    carry it (`observations.BROADCASTS`)."""
    assert set(observations.MU_PEER_INPUTS) <= set(observations.MUObservation._fields)
    params = PRESETS["paper"]
    known = set(_perturbations(_state(params), 1, params))
    for part, inputs in (
        *observations.MU_PEER_INPUTS.items(),
        ("broadcast", observations.BROADCAST_UPLINK_INPUTS),
    ):
        assert inputs <= known, (part, inputs - known)
    assert set(observations.BROADCASTS) == {*observations.MU_PEER_INPUTS, "committed_load"}


@pytest.mark.parametrize("preset", list(PRESETS))
def test_mu_observation_reads_only_declared_peer_state(preset: str) -> None:
    """For every pair (MU j changed, MU k observing), k != j: MU k's parts that change are
    exactly those declared for the changed input, among the parts that are on; under
    `paper` (eq. (38) alone) that is none."""
    params = PRESETS[preset]
    state = _state(params)
    base = _MU_OBS(state, params)
    on = {f for f in base._fields if getattr(base, f).size > 0}
    K = params.num_mus
    for j in range(K):
        for name, moved in _perturbations(state, j, params).items():
            obs = _MU_OBS(moved, params)
            want = {p for p, inputs in _peer_inputs(params).items() if name in inputs} & on
            for k in range(K):
                if k != j:
                    assert _changed(base, obs, k) == want, (preset, name, j, k)
    if preset == "paper":
        assert on == {"index", "task", "position", "uav_position"}  # eq. (38) exactly
    else:
        assert on == set(base._fields)  # every optional part is on: the test covers them


def test_committed_load_reads_only_earlier_mus() -> None:
    """The association round (`assoc = "sequential"`): MU k's `committed_load` changes with
    the declared inputs (`COMMITTED_PEER_INPUTS`) of an MU j < k and with nothing of an MU
    j > k."""
    params = PRESETS["tuned"]
    K, M = params.num_mus, params.num_uavs
    feats = observations.task_features(_state(params).task, params)
    assoc = (1 + jnp.arange(K) % M).astype(jnp.int32)
    rho = jnp.full((K,), 0.5)
    load = jax.jit(
        lambda a, r, t: association.committed_load(a, r, association.edge_work(t, params), params)
    )
    base = np.asarray(load(assoc, rho, feats))
    for j in range(K):
        changes = {
            "assoc": (assoc.at[j].set(1 + assoc[j] % M), rho, feats),
            "rho": (assoc, rho.at[j].set(0.9), feats),
            "task": (assoc, rho, feats.at[j].multiply(0.9)),
        }
        assert set(changes) == association.COMMITTED_PEER_INPUTS
        for name, args in changes.items():
            new = np.asarray(load(*args))
            for k in range(K):
                if k != j:  # MU j's own row can move by rounding (cumsum - x)
                    moved = not np.array_equal(base[k], new[k])
                    assert moved == (k > j), (name, j, k)


@pytest.mark.parametrize("preset", presets.NAMES)
def test_uav_observation_reads_an_mu_only_through_its_slot_at_its_uav(preset: str) -> None:
    """Eq. (42): UAV m sees the MUs of K_m. Changing MU j's position or task changes only
    MU j's slot at the UAV j offloaded to last slot (the lagged observation), nothing of
    the other UAVs and nothing of the UAVs' own parts."""
    params = PRESETS[preset]
    state = _state(params)
    mu = state.last_mu_action
    base = _UAV_OBS(state, mu, params)
    serving = np.asarray(mu.assoc) - 1
    for j in range(params.num_mus):
        for name in ("mu_pos", "task"):
            obs = _UAV_OBS(_perturbations(state, j, params)[name], mu, params)
            for part in ("own", "mus"):
                for f, a, b in zip(
                    getattr(base, part)._fields, getattr(base, part), getattr(obs, part),
                    strict=True,
                ):  # fmt: skip
                    diff = np.asarray(a) != np.asarray(b)
                    if part == "mus":
                        assert not np.any(np.delete(diff, j, axis=1)), (name, j, f)
                        others = np.delete(diff[:, j], serving[j], axis=0)
                        assert not np.any(others), (name, j, f)
                    else:
                        assert not np.any(diff), (name, j, f)


def test_broadcast_uplink_rates_by_hand_and_below_the_sic_proxy() -> None:
    """`uplink.broadcast_rates` against numpy: N_km = the broadcast covariance of UAV m
    (noise, radar, every transmitting MU's expected covariance) less MU k's own, SINR =
    s^H N^{-1} s by `numpy.linalg.solve`, R = B log2(1 + SINR). With the same transmitters
    it is at most the SIC proxy `uplink.rate_table` (which also removes the streams decoded
    before k), and below it somewhere."""
    from uav_iscc.physics import uplink

    params = PRESETS["tuned"]
    state = _state(params)
    K, M = params.num_mus, params.num_uavs
    assoc = state.last_mu_action.assoc
    transmits = jnp.arange(K) != 2  # MU 2 computes locally
    assoc = jnp.where(transmits, assoc, 0)

    @jax.jit
    def compute(state):
        model = uplink.uplink_model(state.mu_pos, state.uav_pos, state.target_pos, params)
        stream = uplink.streams(model, assoc)
        heard = uplink.interference_covariance(model, stream, transmits)
        return (
            model,
            uplink.broadcast_rates(model, heard, stream, transmits, params),
            (uplink.rate_table(model, assoc, transmits, params)),
        )

    model, got, sic = jax.device_get(compute(state))
    cov, signal, base = (
        np.asarray(x, np.complex128) for x in (model.cov, model.signal, model.base)
    )
    serving = np.clip(np.asarray(assoc) - 1, 0, M - 1)
    want = np.zeros((K, M))
    for k in range(K):
        for m in range(M):
            N = base[m].copy()
            for i in range(K):
                if transmits[i] and i != k:
                    N += cov[i, serving[i], m]
            s = signal[k, m]
            sinr = np.real(np.conj(s) @ np.linalg.solve(N, s))
            want[k, m] = params.bandwidth_hz * np.log2(1 + sinr)
    np.testing.assert_allclose(got, want, rtol=2e-4)
    assert np.all(got <= sic * (1 + 1e-5)) and np.any(got < sic * (1 - 1e-3))
