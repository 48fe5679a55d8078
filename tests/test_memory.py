"""The memory estimate of a run (`memory.estimate`) and the refusals built on it.

A hand count of one small configuration, the presets accepted, a configuration too large
for the memory refused by the CLI before anything is compiled, and the size bounds
(`params.INT_BOUNDS`, `algos.common.INT_BOUNDS`, `evaluation.MAX_EPISODES`) where the
estimate passes `memory.CEILING` (docs/reliability.md, "Sizes"). Nothing here compiles:
the estimate traces shapes only (`jax.eval_shape`).
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from unittest import mock

import jax
import pytest

from uav_iscc import cli, evaluation, memory, presets, scenarios, training
from uav_iscc.algos import ALGOS, common, mappo, mappo_config, registry
from uav_iscc.design import EnvSpec
from uav_iscc.params import INT_BOUNDS

GiB = 2**30


def test_estimate_matches_a_hand_count_of_a_small_config():
    """Pure-MAPPO with the paper's MLP actors and critics, M = K = 1, one env, two slots,
    one hidden layer of 2: every byte counted by hand from the code's shapes."""
    M = K = N = 1
    T = 2
    cfg = mappo.MAPPOConfig(
        algo="pure-mappo", num_envs=N, rollout_steps=T, total_steps=T, epochs=1,
        num_minibatches=1, hidden=(2,),
    )  # fmt: skip
    params = EnvSpec(num_uavs=M, num_mus=K)
    f = 4  # bytes of a float32 or an int32
    # One env's state: t; positions and velocities [M, 2] x 3 and [K, 2]; the MUs' speed,
    # direction and mean direction; the task (5 numbers per MU); J_m per UAV; the last
    # MU action (assoc, rho, eta).
    env = f * (1 + 3 * 2 * M + 2 * K + 3 * K + 5 * K + M + 3 * K)
    # Flat observations: MU [k, task 5, w_k 2, q_m 2 per UAV], UAV [m, q, v, p, q_-m per
    # other UAV, 10 per MU slot].
    d_mu, d_uav = 8 + 2 * M, 7 + 2 * (M - 1) + 10 * K

    def dense(n_in: int, n_out: int, bias: bool = True) -> int:
        return n_in * n_out + (n_out if bias else 0)

    # Gaussian actors: a hidden layer, a head (association logits and the continuous
    # means), one log-std per continuous action. Critics: W_g s + W_o o_i, then the head;
    # s, the joint state, is every agent's observation.
    g = K * d_mu + M * d_uav
    n = (
        dense(d_mu, 2) + dense(2, (M + 1) + 2) + 2  # MU actor: M + 1 choices, rho and eta
        + dense(d_uav, 2) + dense(2, 2 + K) + (2 + K)  # UAV actor: motion and K shares
        + dense(g, 2) + dense(d_mu, 2, bias=False) + dense(2, 1)  # MU critic
        + dense(g, 2) + dense(d_uav, 2, bias=False) + dense(2, 1)  # UAV critic
    )  # fmt: skip
    weights = f * n + 2 * f * n + 4 * f  # weights, Adam's two moments, four step counts
    # Two value normalisers (3 numbers each), episode stats ([N] twice and 3), the traced
    # hyperparameters, the key (2 x uint32) and the update count.
    other = f * (2 * 3 + (2 * N + 3) + len(mappo_config.HYPER) + 2 + 1)
    # A slot of one env in the trajectory: the MU observations, the UAV observations
    # twice (before and after the MUs act), the MU raw action (assoc, rho, eta), the UAV
    # raw action (motion and K shares), log-prob, value, bootstrap value and reward per
    # agent, done; and per slot the 16 logged means (common.LOGGED_INFO).
    slot = f * (K * d_mu + 2 * M * d_uav + 3 * K + M * (2 + K) + 4 * (K + M) + 1)
    per_slot = f * len(common.LOGGED_INFO)
    batch = N * T // cfg.num_minibatches
    assert memory.estimate(params, cfg).training == {
        "env states": 3 * N * env,  # three runner states: an update's in and out, a checkpoint
        "weights and Adam moments": 3 * weights,
        "other state": 3 * other,
        "rollout buffers": 2 * T * (N * slot + per_slot),  # the trajectory and its shuffle
        # per sample: both agent types' hidden widths, in the actor and in the critic,
        # forward and gradient
        "gradient-step activations": 2 * f * batch * (K + M) * (2 + 2),
    }
    assert (env, n, slot) == (84, 256, 236)


def test_evaluation_record_grows_with_the_episodes():
    p = scenarios.get("tiny")
    one, three = (memory.estimate(p, episodes=n).evaluation["evaluation record"] for n in (1, 3))
    assert three == 3 * one > 0
    assert memory.estimate(p).total == 0


@pytest.mark.parametrize("preset", presets.NAMES)
@pytest.mark.parametrize("algo", ALGOS)
def test_presets_on_the_default_scenario_fit_a_laptop(algo, preset):
    """Every trainer, either preset, on the default network, evaluated on the CLI's 5
    episodes: accepted with 8 GiB available (4 GiB allowed)."""
    cfg, params = cli.build_config(algo, "default", preset, [])
    est = memory.estimate(params, cfg, episodes=5)
    with mock.patch.object(memory, "available_bytes", lambda: 8 * GiB):
        memory.check(est)
    assert 0 < est.total < 4 * GiB


@pytest.mark.parametrize("algo", ALGOS)
def test_the_smallest_sizes_trace_for_every_trainer(algo):
    """One UAV, one MU (the tuned preset too): init, rollout and update trace, and the
    estimate is counted (a UAV actor's mask was 2 + K wide only for K >= 2)."""
    small = ["--env.num_uavs", "1", "--env.num_mus", "1", "--train.num_envs", "1"]
    small += ["--train.rollout_steps", "4", "--train.hidden", "4"]
    for preset in presets.NAMES:
        cfg, params = cli.build_config(algo, "tiny", preset, small)
        runner = training.runner_template(cfg, params)
        jax.eval_shape(registry.make_trainer(cfg, params).update, runner)
        assert memory.estimate(params, cfg, episodes=1).total > 0


def _cli(argv: list[str], root: Path, available: int) -> tuple[int, str]:
    """cli.main(argv) in `root` with `available` bytes free; the work must not start."""
    err = io.StringIO()

    def reached(*_a, **_k):
        raise AssertionError("a configuration too large for the memory was started")

    with (
        contextlib.chdir(root),
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
        mock.patch.object(memory, "available_bytes", lambda: available),
        mock.patch.object(training, "train_run", reached),
        mock.patch.object(evaluation, "evaluate_table", reached),
        mock.patch("uav_iscc.experiments.reproduce", reached),
    ):
        rc = cli.main(argv)
    return rc, err.getvalue()


@pytest.mark.parametrize(
    ("argv", "drivers"),
    [
        (["train", "--scenario", "tiny", "--quiet"], "--train.num_envs"),
        (["train", "--algo", "maddpg", "--scenario", "tiny", "--quiet"], "--train.buffer_size"),
        (["demo", "--scenario", "tiny", "--quiet", "--steps", "40"], "--train.num_envs"),
        (["evaluate", "--scenario", "tiny", "--episodes", "1000"], "--episodes"),
        (["reproduce", "--budget", "smoke", "--figure", "9", "--workers", "4"], "processes"),
    ],
)
def test_a_run_too_large_for_the_memory_is_refused_before_it_starts(argv, drivers, tmp_path):
    rc, err = _cli([*argv, "--out", str(tmp_path / "out")], tmp_path, available=2**20)
    assert rc == 2 and err.startswith("error: ") and "Traceback" not in err, err
    assert len(err.splitlines()) == 1 and "GiB" in err and drivers in err, err
    assert not (tmp_path / "out").exists()


# The size bounds and where the estimate (every other field at its default: ATB-MAPPO on
# the default network, 5 evaluation episodes; MADDPG for its buffer and batch) passes
# 1 TiB: each bound is the largest power of two at which it does not.
BOUNDS = [
    ("env", "num_mus", INT_BOUNDS["num_mus"][1], "atb-mappo"),
    ("env", "num_uavs", INT_BOUNDS["num_uavs"][1], "atb-mappo"),
    ("env", "episode_length", INT_BOUNDS["episode_length"][1], "atb-mappo"),
    ("train", "num_envs", common.INT_BOUNDS["num_envs"], "atb-mappo"),
    ("train", "rollout_steps", common.INT_BOUNDS["rollout_steps"], "atb-mappo"),
    ("train", "features", common.INT_BOUNDS["features"], "atb-mappo"),
    ("train", "heads", common.INT_BOUNDS["heads"], "atb-mappo"),
    ("train", "embed", common.INT_BOUNDS["embed"], "atb-mappo"),
    ("train", "hidden", common.INT_BOUNDS["hidden"], "atb-mappo"),
    ("train", "buffer_size", common.INT_BOUNDS["buffer_size"], "maddpg"),
    ("train", "batch_size", common.INT_BOUNDS["batch_size"], "maddpg"),
    ("eval", "episodes", evaluation.MAX_EPISODES, "atb-mappo"),
]


def _estimate_at(where: str, name: str, value: int, algo: str) -> int:
    env = {name: value} if where == "env" else {}
    train = {name: value} if where == "train" else {}
    if name == "hidden":
        train = {"hidden": (value, value)}  # every layer at that width
    if name == "heads":
        train["features"] = value  # the heads must divide the features
    if name == "embed":
        train["arch"] = "structured"  # the structured actors' width
    cfg = registry.make_config(algo, **train)
    episodes = value if where == "eval" else 5
    return memory.estimate(scenarios.get("default", **env), cfg, episodes).total


@pytest.mark.slow
@pytest.mark.parametrize(("where", "name", "bound", "algo"), BOUNDS, ids=[b[1] for b in BOUNDS])
def test_each_size_bound_is_where_the_estimate_passes_a_tebibyte(where, name, bound, algo):
    assert bound & (bound - 1) == 0  # a power of two
    assert _estimate_at(where, name, bound, algo) <= memory.CEILING
    # Twice the bound, past the validation that refuses it.
    lifted = {n: (lo, 2 * hi) for n, (lo, hi) in INT_BOUNDS.items()}
    with (
        mock.patch.dict(INT_BOUNDS, lifted),
        mock.patch.dict(common.INT_BOUNDS, {k: 2 * v for k, v in common.INT_BOUNDS.items()}),
    ):
        assert _estimate_at(where, name, 2 * bound, algo) > memory.CEILING
