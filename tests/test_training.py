"""Run directories, checkpoints, exact resume and the CLI (training.py, cli.py).

All runs here use one trainer shape (beta-mappo on "tiny", 2 envs x 20 slots, 2 epochs), so
the update compiles once and later runs hit the persistent compilation cache.
"""

import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest
from flax import serialization

from uav_iscc import algos, cli, design, scenarios, training
from uav_iscc.algos import mappo

PARAMS = scenarios.get("tiny")
SEED = 3
N_FULL = 4  # updates of the reference run; the interrupted one stops at N_FULL // 2
CFG = mappo.MAPPOConfig(
    algo="beta-mappo",
    num_envs=2,
    rollout_steps=20,
    total_steps=2 * 20 * N_FULL,
    epochs=2,
    num_minibatches=1,
)
CFG_HALF = dataclasses.replace(CFG, total_steps=CFG.total_steps // 2)
CLI_TRAIN = [
    "train",
    "--algo",
    "beta-mappo",
    "--scenario",
    "tiny",
    "--seed",
    str(SEED),
    "--quiet",
    "--train.num_envs",
    "2",
    "--train.rollout_steps",
    "20",
    "--train.epochs",
    "2",
    "--train.num_minibatches=1",  # the --x=v form
]


def _rows(run_dir: Path) -> list[dict[str, str]]:
    with open(run_dir / "metrics.csv") as fh:
        return list(csv.DictReader(fh))


def _leaves_equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True))


def _no_tmp_files(run_dir: Path) -> None:
    left = [p.name for p in run_dir.rglob("*") if p.name.endswith(".tmp")]
    assert not left, left


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of N_FULL updates."""
    d = tmp_path_factory.mktemp("reference")
    runner = training.train_run(CFG, PARAMS, d, SEED, "tiny", progress=False)
    return d, runner


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    """`uav-iscc train` for N_FULL // 2 updates (the same trainer as the reference)."""
    d = tmp_path_factory.mktemp("cli") / "run"
    total = str(CFG_HALF.total_steps)
    assert cli.main([*CLI_TRAIN, "--train.total_steps", total, "--out", str(d)]) == 0
    return d


# ----------------------------------------------------------------------------- run dirs


def test_reference_run_dir(reference):
    d, runner = reference
    assert int(runner.update) == N_FULL
    assert sorted(p.name for p in d.iterdir()) == [
        "checkpoint.msgpack",
        "config.json",
        "metrics.csv",
        "tb",
    ]
    _no_tmp_files(d)
    assert any(p.name.startswith("events.out.tfevents") for p in (d / "tb").iterdir())
    rows = _rows(d)
    assert [int(r["update"]) for r in rows] == list(range(1, N_FULL + 1))
    assert [int(r["env_steps"]) for r in rows] == [40 * u for u in range(1, N_FULL + 1)]
    for key in ("losses/value_mu", "charts/reward_mu", "env/objective", "charts/SPS"):
        assert all(np.isfinite(float(r[key])) for r in rows), key
    # read_config round-trips the trainer and environment configuration.
    cfg, params, seed, scenario = training.read_config(d)
    assert (cfg, params, seed, scenario) == (CFG, PARAMS, SEED, "tiny")


def test_checkpoint_is_msgpack_not_pickle(reference):
    """A header line (digest, length, update, shapes), then plain msgpack (no pickle)."""
    d, runner = reference
    data = (d / training.CHECKPOINT).read_bytes()
    assert data.startswith(training.MAGIC)
    end = data.index(b"\n", len(training.MAGIC))
    header = json.loads(data[len(training.MAGIC) : end])
    payload = data[end + 1 :]
    assert not payload.startswith(b"\x80")  # a pickle stream starts with PROTO (0x80)
    assert header["bytes"] == len(payload) and header["update"] == N_FULL
    state = serialization.msgpack_restore(payload)  # plain msgpack decoding
    assert isinstance(state, dict) and {"weights", "opt_state", "key", "update"} <= set(state)
    assert int(state["update"]) == N_FULL
    # load_checkpoint restores the exact runner.
    template = training.runner_template(CFG, PARAMS)
    assert _leaves_equal(training.load_checkpoint(d, template), runner)


def test_atomic_write_keeps_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "f.bin"
    training.atomic_write(target, b"old")
    assert target.read_bytes() == b"old"

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        training.atomic_write(target, b"new content")
    assert target.read_bytes() == b"old"
    monkeypatch.undo()
    training.atomic_write(target, b"new")
    assert target.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["f.bin"]


def test_stored_update_program_is_reused(reference, tmp_path, monkeypatch):
    """The update runs through a `jax.export` of its program stored beside the compilation
    cache (the reference run stored it): a fresh `_StoredUpdate`, as in a new process,
    loads it without exporting again and computes this process's bits (the signal tests
    check it across real processes). A damaged stored file is not trusted: exported anew.
    (Bit-identical to the plain jitted update too, measured for every trainer on `tiny`,
    BENCHMARKS.md "Cold start"; not compiled here, which would cost a second compile.)"""
    _, ref = reference
    _, update = training.jitted_trainer(CFG)
    exports = []

    def counted(*args):
        exports.append(args)
        return None, []

    fresh = training._StoredUpdate(update._update, CFG.compile_key())
    monkeypatch.setattr(fresh, "_export", counted)
    a = b = ref
    for _ in range(2):
        a, ma = fresh(a, PARAMS)
        b, mb = update(b, PARAMS)
    assert not exports and _leaves_equal((a, ma), (b, mb))
    leaves, tree = jax.tree_util.tree_flatten((ref, PARAMS))
    avals = training._avals(leaves)
    stored = fresh.path(tree, avals)
    monkeypatch.setattr(training, "stored_programs_dir", lambda: tmp_path)
    damaged = fresh.path(tree, avals)
    damaged.with_suffix(".json").write_bytes(stored.with_suffix(".json").read_bytes())
    damaged.with_suffix(".bin").write_bytes(stored.with_suffix(".bin").read_bytes()[:1000])
    assert fresh._program(ref, leaves, tree, avals) is None and len(exports) == 1


# ----------------------------------------------------------------------------- resume


def test_resume_is_bit_exact(reference, tmp_path):
    ref_dir, ref = reference
    d = tmp_path / "run"
    half = training.train_run(CFG_HALF, PARAMS, d, SEED, "tiny", progress=False)
    assert int(half.update) == N_FULL // 2
    # Simulate a crash after logging an update that never reached a checkpoint.
    with open(d / "metrics.csv", "a", newline="") as fh:
        n_cols = len(_rows(d)[0])
        csv.writer(fh).writerow([N_FULL // 2 + 1, *["999"] * (n_cols - 1)])
    resumed = training.train_run(CFG, PARAMS, d, SEED, "tiny", resume=True, progress=False)
    assert int(resumed.update) == N_FULL
    assert _leaves_equal(resumed.weights, ref.weights)
    assert _leaves_equal(resumed, ref)  # optimiser, value norms, env state and key too
    rows, ref_rows = _rows(d), _rows(ref_dir)
    assert [int(r["update"]) for r in rows] == list(range(1, N_FULL + 1))  # one row each
    for r, q in zip(rows, ref_rows, strict=True):
        assert {k: v for k, v in r.items() if k != "charts/SPS"} == {
            k: v for k, v in q.items() if k != "charts/SPS"
        }
    _no_tmp_files(d)


def test_cli_resume_after_extending_total_steps(cli_run, reference, tmp_path):
    """`uav-iscc train --resume RUN_DIR` continues from the checkpoint to the config's
    total_steps: raise it in config.json and resume to match the uninterrupted run."""
    _, ref = reference
    d = tmp_path / "run"
    shutil.copytree(cli_run, d)
    doc = json.loads((d / "config.json").read_text())
    doc["train"]["total_steps"] = CFG.total_steps
    (d / "config.json").write_text(json.dumps(doc))
    assert cli.main(["train", "--resume", str(d), "--quiet"]) == 0
    assert [int(r["update"]) for r in _rows(d)] == list(range(1, N_FULL + 1))
    restored = training.load_checkpoint(d, training.runner_template(CFG, PARAMS))
    assert _leaves_equal(restored.weights, ref.weights)
    # Resuming a finished run is a no-op: no new rows, same checkpoint.
    before = (d / training.CHECKPOINT).read_bytes()
    assert cli.main(["train", "--resume", str(d), "--quiet"]) == 0
    assert len(_rows(d)) == N_FULL
    assert (d / training.CHECKPOINT).read_bytes() == before


# ----------------------------------------------------------------------------- CLI


def test_cli_train_writes_run_dir(cli_run):
    doc = json.loads((cli_run / "config.json").read_text())
    assert doc["scenario"] == "tiny" and doc["seed"] == SEED and doc["preset"] == "paper"
    assert doc["train"]["algo"] == "beta-mappo" and doc["train"]["num_minibatches"] == 1
    assert doc["train"]["total_steps"] == CFG_HALF.total_steps
    assert {"uav_iscc", "jax", "flax", "optax", "numpy", "python"} <= set(doc["versions"])
    assert isinstance(doc["git_sha"], str) and doc["git_sha"]
    assert (doc["env"], doc["design"]) == design.to_dicts(PARAMS)
    assert training.read_config(cli_run)[1] == PARAMS
    assert len(_rows(cli_run)) == N_FULL // 2
    _no_tmp_files(cli_run)


def test_cli_evaluate_run(cli_run, tmp_path, capsys):
    d = tmp_path / "run"
    shutil.copytree(cli_run, d)
    # 8 episodes like test_mappo's random baseline: that compiled rollout is reused.
    refs = ["oracle", "assoc-oracle", "--oracle-every", "10", "--assoc-oracle-every", "10"]
    argv = ["evaluate", str(d), "--episodes", "8", "--policy", "greedy", "random", *refs]
    assert cli.main(argv) == 0
    with open(d / "evaluation.csv") as fh:
        rows = {r["policy"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"beta-mappo:run", "greedy", "random", "oracle", "assoc-oracle"}
    # The references, on the same visited slots of energy-min's episodes: each value in its
    # interval, and choosing the association too is no worse than keeping energy-min's.
    ref = {n: [float(rows[n][f"weighted_energy_per_slot{s}"]) for s in ("", "_lo", "_hi")]
           for n in ("oracle", "assoc-oracle")}  # fmt: skip
    for v, lo, hi in ref.values():
        assert lo <= v <= hi and v > 0
    assert ref["assoc-oracle"][0] <= ref["oracle"][0] * (1 + 1e-6)
    for r in (rows[n] for n in ("beta-mappo:run", "greedy", "random")):
        mean, lo, hi = (float(r[f"weighted_energy_per_slot{s}"]) for s in ("", "_lo", "_hi"))
        assert np.isfinite(mean) and lo <= mean <= hi  # its 95 % interval over episodes
        # every policy's gap to the per-slot oracle on its own association and positions
        assert np.isfinite(float(r["gap_to_oracle_pct"]))
        assert float(r["gap_to_oracle_pct_reference_objective"]) > 0
    assert np.isfinite(float(rows["beta-mappo:run"]["gap_to_assoc_oracle_pct"]))
    doc = json.loads((d / "evaluation.json").read_text())
    assert doc["rows"].keys() == rows.keys()
    assert doc["protocol"]["split"] == "test" and doc["protocol"]["episodes"] == 8
    assert len(doc["rows"]["greedy"]["episode_scores"][0]["weighted_energy_per_slot"]) == 8
    marl = json.loads((d / "marl_eval.json").read_text())["uav-iscc"]
    run = marl["tiny"]["beta-mappo"]["run_0"]
    assert len(run["absolute_metrics"]["weighted_energy_per_slot"]) == 8
    assert run["step_0"]["step_count"] > 0
    png = (d / "eval_trajectory.png").read_bytes()
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and len(png) > 1000
    assert "beta-mappo" in capsys.readouterr().out


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--train.nope", "1"], "nope"),
        (["--env.nope", "1"], "nope"),
        (["--train.epochs"], "needs a value"),
        (["--bogus", "1"], "bogus"),
    ],
)
def test_cli_invalid_override_names_the_field(extra, message, tmp_path, capsys):
    assert cli.main([*CLI_TRAIN, "--out", str(tmp_path / "x"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()  # rejected before anything is written


def test_cli_invalid_value_names_the_field(tmp_path, capsys):
    out = str(tmp_path / "x")
    assert cli.main([*CLI_TRAIN, "--train.num_minibatches", "3", "--out", out]) == 2
    assert "num_minibatches" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# ----------------------------------------------------------------------------- faults


def _copy(run_dir: Path, tmp_path: Path) -> Path:
    d = tmp_path / "copy"
    shutil.copytree(run_dir, d)
    return d


@pytest.mark.parametrize("fault", ["truncated", "flipped", "not-a-checkpoint"])
def test_damaged_checkpoint_is_refused_naming_the_file(reference, tmp_path, capsys, fault):
    d = _copy(reference[0], tmp_path)
    path = d / training.CHECKPOINT
    data = path.read_bytes()
    if fault == "truncated":  # a crash mid-copy, or a full disk
        path.write_bytes(data[: len(data) // 2])
    elif fault == "flipped":  # one corrupted byte in the payload
        i = len(data) - 100
        path.write_bytes(data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1 :])
    else:
        path.write_bytes(b"\x80\x04pickle?")
    with pytest.raises(ValueError, match=r"checkpoint\.msgpack"):
        training.load_run(d)
    for argv in (["evaluate", str(d)], ["train", "--resume", str(d), "--quiet"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert "checkpoint.msgpack" in err and "Traceback" not in err


def test_checkpoint_of_another_config_is_refused(reference, tmp_path):
    """config.json edited to another shape (K = 5 MUs): the checkpoint's arrays no longer fit."""
    d = _copy(reference[0], tmp_path)
    doc = json.loads((d / "config.json").read_text())
    doc["env"]["num_mus"] = 5
    (d / "config.json").write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="does not match its config"):
        training.load_run(d)


def test_run_dir_without_checkpoint(reference, tmp_path, capsys):
    d = _copy(reference[0], tmp_path)
    (d / training.CHECKPOINT).unlink()
    assert cli.main(["evaluate", str(d)]) == 2
    assert "has no checkpoint" in capsys.readouterr().err


def _cli_env() -> dict[str, str]:
    return {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONUNBUFFERED": "1"}


def test_first_signal_is_deferred_second_raises():
    """The handler only records the first signal (the loop stops after the running update);
    a second one, for a user who will not wait, raises at once."""
    s = training._Signals()
    s._handler(signal.SIGINT, None)
    assert s.signum == signal.SIGINT
    with pytest.raises(training.TrainingInterruptedError) as e:
        s._handler(signal.SIGTERM, None)
    assert e.value.signum == signal.SIGTERM


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_writes_a_checkpoint_and_resume_is_bit_exact(reference, tmp_path, sig):
    """A real signal to a real `uav-iscc train` process mid-run: it writes a checkpoint of
    its last finished update and exits (130 / 143); `--resume` then ends bit-identical to
    the uninterrupted reference run (same seed, same config, N_FULL updates)."""
    d = tmp_path / "run"
    updates = 400  # long enough to be caught mid-run; the reference is its first N_FULL
    argv = [*CLI_TRAIN, "--train.total_steps", str(40 * updates), "--out", str(d)]
    argv += ["--checkpoint-every", "1000"]  # only the signal writes a checkpoint
    proc = subprocess.Popen(
        [sys.executable, "-m", "uav_iscc.cli", *argv],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_cli_env(),
    )  # fmt: skip
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if (d / "metrics.csv").exists() and len(_rows(d)) >= N_FULL + 2:
            break
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == (130 if sig == signal.SIGINT else 143), err.decode()[-2000:]
    assert b"checkpoint at update" in err
    stopped = training.check_checkpoint(d)
    # The signal only sets a flag that is read between updates: the checkpoint is the last
    # update that was logged, none is half done.
    assert N_FULL + 1 <= stopped < updates
    assert [int(r["update"]) for r in _rows(d)][-1] == stopped
    # Resume to N_FULL... past the reference: compare with a fresh run of `stopped + 1`.
    doc = json.loads((d / "config.json").read_text())
    doc["train"]["total_steps"] = 40 * (stopped + 1)
    (d / "config.json").write_text(json.dumps(doc))
    assert cli.main(["train", "--resume", str(d), "--quiet"]) == 0
    assert [int(r["update"]) for r in _rows(d)] == list(range(1, stopped + 2))
    straight = training.train_run(
        dataclasses.replace(CFG, total_steps=40 * (stopped + 1)), PARAMS, tmp_path / "straight",
        SEED, "tiny", progress=False,
    )  # fmt: skip
    resumed = training.load_run(d)[2]
    assert _leaves_equal(resumed, straight)
    # ... and the first N_FULL updates were the reference's.
    assert _rows(d)[N_FULL - 1]["env/objective"] == _rows(reference[0])[-1]["env/objective"]
    _no_tmp_files(d)


# ----------------------------------------------------------------------------- paths


def test_pure_mappo_and_two_minibatches_train_through_make_train(tmp_path):
    """Pure-MAPPO (Gaussian actor) with num_minibatches = 2 through `make_train`, the one
    jittable call: finite metrics every update, weights moved, the log-std learned. It is
    the training `train_run` runs resumably: both end at the same weights (to float32
    rounding: two programs, tests/conftest.py)."""
    cfg = mappo.MAPPOConfig(
        algo="pure-mappo", num_envs=2, rollout_steps=20, total_steps=120, epochs=2,
        num_minibatches=2,
    )  # fmt: skip
    final, m = jax.jit(algos.make_train(cfg, PARAMS))(jax.random.PRNGKey(0))
    assert int(final.update) == cfg.num_updates == 3
    for k, v in m.items():
        assert v.shape == (3,) and np.all(np.isfinite(np.asarray(v)) | (k.endswith("return_mu"))), k
    # The log-std starts at cfg.gaussian_log_std everywhere (test_mappo.py checks the init).
    log_std = np.asarray(final.weights["actor_mu"]["params"]["log_std"])
    assert not np.allclose(log_std, cfg.gaussian_log_std)
    run = training.train_run(cfg, PARAMS, tmp_path / "run", 0, "tiny", progress=False)
    assert int(run.update) == int(final.update)
    pairs = zip(*(jax.tree_util.tree_leaves(r.weights) for r in (final, run)), strict=True)
    for a, b in pairs:
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_demo_command_end_to_end(tmp_path, capsys):
    """`uav-iscc demo` (the README's main job) on the tests' trainer shape: trains, plots
    the curves, evaluates beside energy-min, greedy and random."""
    d = tmp_path / "demo"
    argv = ["demo", "--algo", "beta-mappo", "--preset", "paper", "--scenario", "tiny"]
    # 8 episodes as in test_cli_evaluate_run: its greedy, random and learned rollouts are
    # the same programs, so only energy-min's is compiled here.
    argv += ["--steps", "40", "--episodes", "8", "--out", str(d), "--quiet"]
    argv += CLI_TRAIN[CLI_TRAIN.index("--train.num_envs") :]
    assert cli.main(argv) == 0
    with open(d / "evaluation.csv") as fh:
        rows = {r["policy"]: r for r in csv.DictReader(fh)}
    assert set(rows) == {"beta-mappo:demo", "energy-min", "greedy", "random"}
    for name in ("learning_curves.png", "eval_trajectory.png"):
        assert (d / name).read_bytes().startswith(b"\x89PNG")
    assert "energy-min" in capsys.readouterr().out
