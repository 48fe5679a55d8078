"""The PettingZoo parallel wrapper: API conformance, spaces, seeding, validation, rewards."""

from __future__ import annotations

import warnings

import jax
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from uav_iscc import env as fenv
from uav_iscc import observations, scenarios
from uav_iscc.wrappers import UavIsccParallelEnv

T = 5
PARAMS = scenarios.get("tiny").replace(episode_length=T)  # M = 2, K = 4; one shape for all
M, K = PARAMS.num_uavs, PARAMS.num_mus


def make(seed: int = 0) -> UavIsccParallelEnv:
    return UavIsccParallelEnv(params=PARAMS, seed=seed)


def sample_actions(env: UavIsccParallelEnv, seed: int) -> dict:
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(seed + i)
    return {a: env.action_space(a).sample() for a in env.agents}


def valid_actions() -> dict:
    acts = {
        f"mu_{k}": {"assoc": k % (M + 1), "rho": np.array([0.5]), "eta": np.array([0.3])}
        for k in range(K)
    }
    acts.update(
        {f"uav_{m}": {"accel": np.array([1.0, -1.0]), "cpu": np.full(K, 0.5)} for m in range(M)}
    )
    return acts


def to_functional(actions: dict) -> fenv.Actions:
    """Independent translation of an action dict into the functional `Actions`."""
    mu = [actions[f"mu_{k}"] for k in range(K)]
    uav = [actions[f"uav_{m}"] for m in range(M)]
    return fenv.Actions(
        fenv.MUAction(
            np.array([int(a["assoc"]) for a in mu], np.int32),
            np.array([float(np.ravel(a["rho"])[0]) for a in mu], np.float32),
            np.array([float(np.ravel(a["eta"])[0]) for a in mu], np.float32),
        ),
        fenv.UAVAction(
            np.stack([np.asarray(a["accel"], np.float32) for a in uav]),
            np.stack([np.asarray(a["cpu"], np.float32) for a in uav]),
        ),
    )


def test_spaces_and_agents() -> None:
    env = make()
    assert env.metadata["name"] == "uav_iscc_v0"
    assert env.possible_agents == [f"mu_{k}" for k in range(K)] + [f"uav_{m}" for m in range(M)]
    mu_sp, uav_sp = env.observation_space("mu_0"), env.observation_space("uav_0")
    mu_size, uav_size = observations.obs_sizes(PARAMS)
    assert mu_sp.shape == (mu_size,) and mu_sp.dtype == np.float32
    assert uav_sp.shape == (uav_size,) and uav_sp.dtype == np.float32
    for sp in (mu_sp, uav_sp, env.state_space):
        assert np.all(np.isfinite(sp.low)) and np.all(np.isfinite(sp.high))
    assert env.action_space("mu_1")["assoc"].n == M + 1
    assert env.action_space("uav_1")["cpu"].shape == (K,)
    assert float(env.action_space("uav_1")["accel"].high[0]) == PARAMS.a_max_mps2
    big = UavIsccParallelEnv(scenario="default", seed=0)  # no reset: nothing compiles
    assert len(big.possible_agents) == 25 + 5
    with pytest.raises(ValueError, match="not both"):
        UavIsccParallelEnv(params=PARAMS, scenario="tiny")


def test_parallel_api() -> None:
    env = make()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=2 * T)
    assert not [w for w in caught if "pettingzoo" in w.filename], [str(w.message) for w in caught]


def test_episode_runs_to_truncation() -> None:
    env = make(seed=1)
    obs, infos = env.reset()
    assert set(obs) == set(env.possible_agents) and set(infos) == set(env.possible_agents)
    steps = 0
    while env.agents:
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), (a, o)
        assert env.state_space.contains(env.state())
        obs, rew, term, trunc, infos = env.step(sample_actions(env, seed=100 * steps))
        steps += 1
        assert all(isinstance(r, float) and np.isfinite(r) for r in rew.values())
        assert not any(term.values())
        assert all(trunc.values()) == (steps == T) and any(trunc.values()) == (steps == T)
        for k in ("e_mu", "latency"):
            assert isinstance(infos["mu_0"][k], float)
        assert isinstance(infos["mu_0"]["latency_violation"], bool)
        assert isinstance(infos["uav_0"]["radar_violation"], bool)
        assert isinstance(infos["uav_0"]["r_rad"], float)
    assert steps == T and env.agents == []
    for a, o in obs.items():  # final observations too
        assert env.observation_space(a).contains(o), (a, o)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_seeded_reset_reproducible() -> None:
    def rollout(env: UavIsccParallelEnv) -> list:
        out = [env.reset(seed=7)[0]]
        for t in range(T):
            obs, rew, *_ = env.step(sample_actions(env, seed=10 * t))
            out += [obs, rew]
        return out

    env = make(seed=0)
    first = rollout(env)
    env.reset(seed=3)  # disturb the key stream
    env.step(valid_actions())
    for again in (rollout(env), rollout(make(seed=99))):
        for a, b in zip(first, again, strict=True):
            assert a.keys() == b.keys()
            for k in a:
                np.testing.assert_array_equal(a[k], b[k])
    other = make().reset(seed=8)[0]
    assert not np.array_equal(other["mu_0"], first[0]["mu_0"])


@pytest.mark.parametrize(
    ("agent", "field", "value", "match"),
    [
        ("mu_1", "rho", np.array([np.nan]), r"mu_1.*'rho'.*nan.*\[0, 1\]"),
        ("mu_2", "rho", np.array([1.5]), r"mu_2.*'rho'.*1\.5.*\[0, 1\]"),
        ("mu_0", "eta", -0.1, r"mu_0.*'eta'.*-0\.1"),
        ("mu_3", "assoc", M + 1, rf"mu_3.*'assoc'.*{M + 1}.*0\.\.{M}"),
        ("mu_3", "assoc", float("nan"), r"mu_3.*'assoc'.*nan"),
        ("uav_1", "accel", np.array([np.nan, 0.0]), r"uav_1.*'accel\[0\]'.*nan"),
        ("uav_0", "accel", np.array([0.0, 6.0]), r"uav_0.*'accel\[1\]'.*6\.0.*\[-5, 5\]"),
        ("uav_0", "cpu", np.full(K, 2.0), r"uav_0.*'cpu\[0\]'.*2\.0.*\[0, 1\]"),
        ("uav_0", "cpu", np.ones(K + 1), r"uav_0.*'cpu'.*shape"),
    ],
)
def test_invalid_action_raises(agent: str, field: str, value: object, match: str) -> None:
    env = make()
    env.reset(seed=0)
    acts = valid_actions()
    acts[agent] = {**acts[agent], field: value}
    with pytest.raises(ValueError, match=match):
        env.step(acts)
    env.step(valid_actions())  # the env is still usable after a rejected action


def test_missing_or_unknown_agent_raises() -> None:
    env = make()
    env.reset(seed=0)
    acts = valid_actions()
    del acts["uav_1"]
    with pytest.raises(ValueError, match="uav_1"):
        env.step(acts)
    acts = valid_actions()
    del acts["mu_2"]["eta"]
    with pytest.raises(ValueError, match=r"mu_2.*eta"):
        env.step(acts)
    with pytest.raises(ValueError, match="mu_9"):
        env.step({**valid_actions(), "mu_9": valid_actions()["mu_0"]})


def test_rewards_match_functional_env() -> None:
    """Replay the wrapper's documented key scheme on the functional env by hand."""
    seed = 11
    env = make()
    obs, _ = env.reset(seed=seed)
    key = jax.random.PRNGKey(seed)
    key, sub = jax.random.split(key)
    f_obs, state = jax.jit(fenv.reset)(sub, PARAMS)
    step_env = jax.jit(fenv.step_env)
    mu_sp, uav_sp = env.observation_space("mu_0"), env.observation_space("uav_0")
    for t in range(T):
        f_mu, f_uav = (
            np.asarray(observations.flat(f_obs.mu)),
            np.asarray(observations.flat(f_obs.uav)),
        )
        # the raw functional observation lies in the box up to float32 rounding
        for raw, sp in ((f_mu, mu_sp), (f_uav, uav_sp)):
            assert np.all(raw >= sp.low - 1e-5) and np.all(raw <= sp.high + 1e-5)
        for k in range(K):
            np.testing.assert_allclose(obs[f"mu_{k}"], f_mu[k], atol=1e-6)
        for m in range(M):
            np.testing.assert_allclose(obs[f"uav_{m}"], f_uav[m], atol=1e-6)
        acts = sample_actions(env, seed=1000 + t)
        obs, rew, _, trunc, infos = env.step(acts)
        key, sub = jax.random.split(key)
        f_obs, state, f_rew, done, info = step_env(sub, state, to_functional(acts), PARAMS)
        np.testing.assert_allclose([rew[f"mu_{k}"] for k in range(K)], f_rew.mu, rtol=1e-6)
        np.testing.assert_allclose([rew[f"uav_{m}"] for m in range(M)], f_rew.uav, rtol=1e-6)
        np.testing.assert_allclose([infos[f"mu_{k}"]["e_mu"] for k in range(K)], info["e_mu"])
        assert bool(done) == trunc["mu_0"] == (t == T - 1)


def test_uav_sees_previous_mu_action() -> None:
    env = make()
    env.reset(seed=0)
    acts = valid_actions()
    acts["mu_1"] = {"assoc": 2, "rho": np.array([0.25]), "eta": np.array([0.75])}  # to uav_1
    obs, *_ = env.step(acts)
    base = 7 + 2 * (M - 1)
    slot = obs["uav_1"][base + 10 * 1 : base + 10 * 2]
    assert slot[0] == 1.0  # paired
    np.testing.assert_allclose(slot[-2:], [0.25, 0.75])
    assert obs["uav_0"][base + 10] == 0.0  # not paired with uav_0
