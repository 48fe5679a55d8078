"""Bad input through the CLI: one error path (`error: ...` on stderr, exit status 2, no
traceback unless --debug), every value checked before anything is compiled or written.

Each case is a defect found by trying the CLI as a new user would (docs/reliability.md).
Nothing here trains: every command must fail before its first compilation.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uav_iscc import cli
from uav_iscc.algos import mappo
from uav_iscc.design import Design
from uav_iscc.params import EnvParams

TINY = ["--scenario", "tiny", "--quiet"]


def _fails(argv: list[str], capsys, *parts: str) -> str:
    """cli.main(argv) exits 2 with `error: ...` naming every part, and no traceback."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: "), err
    assert "Traceback" not in err
    for part in parts:
        assert part in err, (part, err)
    return err


@pytest.mark.parametrize(
    ("extra", "parts"),
    [
        (["--env.num_mus", "2.7"], ("num_mus", "2.7", "an integer")),  # was: K = 2, silently
        (["--env.num_mus", "-3"], ("num_mus", "-3", ">= 1")),
        (["--env.deadline_max_s", "nan"], ("deadline_max_s", "nan", "finite")),  # was: exit 0
        (["--env.omega", "inf"], ("omega", "inf", "finite")),
        (["--env.radar_energy", "flase"], ("radar_energy", "flase", "true, false")),  # was False
        (["--train.epochs", "2.5"], ("epochs", "2.5", "an integer")),
        (["--train.clip", "nan"], ("clip", "nan")),
        (["--train.hidden", "64,x"], ("hidden", "comma-separated")),
        (["--design.reward", "best"], ("reward", "best", "'paper' or 'tuned'")),
        (["--env.reward", "tuned"], ("reward", "Design field", "--design.X")),  # moved
        (["--checkpoint-every", "0"], ("--checkpoint-every", ">= 1")),  # was: ZeroDivisionError
        (["--env.nope", "1"], ("nope", "allowed")),
        (["--env.num_mus", "1000000000"], ("num_mus", "<= 4096")),  # was: grew until OOM
        (["--train.num_envs", "1000000000"], ("num_envs", "<= 32768")),
        (["--env.omega", "1e39"], ("omega", "float32")),  # was: inf on the device
        (["--train.heads", "3"], ("heads = 3", "divide features = 64")),  # was: AssertionError
        (["--train.algo", "maddpg"], ("algo", "--algo")),  # was: TypeError
        (["--env.num_mus=", "--env.omega", "0.1"], ("num_mus", "''", "an integer")),
        (["--seed", "4294967296"], ("--seed", "<= 999999")),  # was: seed 0 again
        (["--seed", "2000000"], ("--seed", "<= 999999")),  # the test episodes' base seed
    ],
)
def test_train_rejects_bad_values_before_anything_runs(extra, parts, capsys, tmp_path):
    out = tmp_path / "run"
    _fails(["train", *TINY, "--out", str(out), *extra], capsys, *parts)
    assert not out.exists()  # nothing written, nothing compiled


def test_booleans_accept_only_true_false_one_zero():
    cast = cli.cast_overrides
    assert cast(EnvParams, {"radar_energy": "False"}) == {"radar_energy": False}
    assert cast(Design, {"obs_load": "1"}) == {"obs_load": True}
    for bad in ("yes", "flase", "", "2"):
        with pytest.raises(cli.UsageError, match="true, false, 1 or 0"):
            cast(EnvParams, {"radar_energy": bad})
    assert cast(mappo.MAPPOConfig, {"hidden": "32,16", "epochs": "3"}) == {
        "hidden": (32, 16),
        "epochs": 3,
    }


@pytest.mark.parametrize(
    ("argv", "parts"),
    [
        (["reproduce", "--figure", "99"], ("unknown figure '99'", "allowed")),
        (["reproduce", "--seeds", "0"], ("--seeds", ">= 1")),  # was: the default seeds
        (["reproduce", "--workers", "0"], ("--workers", ">= 1")),
        (["reproduce", "--preset", "best"], ("invalid choice",)),
        (["evaluate", "--oracle-every", "-1"], ("--oracle-every", ">= 0")),  # was: IndexError
        (["evaluate", "--episodes", "0"], ("--episodes", ">= 1")),
        (["evaluate", "--policy", "nope"], ("unknown policy 'nope'", "energy-min")),
        (["demo", "--steps", "0"], ("--steps", ">= 1")),
        (["demo", "--train.total_steps", "9"], ("--train.total_steps", "--steps")),  # was: dropped
        (["evaluate", "--policy"], ("--policy", "nothing to evaluate")),  # was: TypeError
        (["reproduce", "--address", "h:1"], ("--address", "--backend ray")),  # was: ignored
        (["curves", "x", "--title", "$\\frac$"], ("--title", "mathtext")),
    ],
)
def test_other_commands_reject_bad_values(argv, parts, capsys, tmp_path):
    if parts[0] == "invalid choice":  # argparse's own usage error: exit status 2 too
        with pytest.raises(SystemExit) as e:
            cli.main(argv)
        assert e.value.code == 2 and "invalid choice" in capsys.readouterr().err
        return
    out = str(tmp_path / ("o.png" if argv[0] == "curves" else "o"))
    _fails([*argv, "--out", out] if argv[0] != "demo" else argv, capsys, *parts)


def test_evaluate_names_a_bad_run_directory(capsys, tmp_path):
    _fails(["evaluate", str(tmp_path)], capsys, str(tmp_path), "not a run directory")
    (tmp_path / "config.json").write_text("{not json")
    _fails(["evaluate", str(tmp_path)], capsys, "config.json", "not valid JSON")


def test_resume_names_a_missing_checkpoint(capsys, tmp_path):
    _fails(["train", "--resume", str(tmp_path), "--quiet"], capsys, "not a run directory")


@pytest.mark.parametrize(
    ("out", "parts"),
    [
        ("afile", ("--out", "is a file")),  # was: FileExistsError from mkdir
        ("afile/run", ("--out", "under the file")),
        ("/proc/uav-iscc-test/run", ("--out", "cannot be written")),
        ("old/run", ("--out", "inside the run directory")),
        ("", ("--out", "empty")),
    ],
)
def test_train_refuses_an_out_folder_it_cannot_or_must_not_write(out, parts, capsys, tmp_path):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "config.json").write_text("{}")
    before = sorted(tmp_path.rglob("*"))
    where = out if out.startswith("/") or not out else str(tmp_path / out)
    _fails(["train", *TINY, "--out", where], capsys, *parts)
    assert sorted(tmp_path.rglob("*")) == before


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(ValueError, match="num_mus"):
        cli.main(["--debug", "train", *TINY, "--out", str(tmp_path / "r"), "--env.num_mus", "0"])


def test_a_real_process_exits_2_without_a_traceback(tmp_path):
    """The installed entry point, as a user runs it."""
    exe = Path(sys.executable).with_name("uav-iscc")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "uav_iscc.cli"]
    res = subprocess.run(
        [*cmd, "train", *TINY, "--out", str(tmp_path / "r"), "--env.num_mus", "2.7"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert res.returncode == 2
    assert res.stderr.startswith("error: ") and "Traceback" not in res.stderr
    assert "num_mus" in res.stderr


def test_params_reject_numpy_nan_and_accept_numpy_scalars():
    """Validation used to be skipped for numpy scalars, and NaN passed the *_max checks."""
    assert EnvParams(num_mus=np.int64(7), omega=np.float32(0.002)).num_mus == 7
    for kw in (
        {"task_bits_max": np.float32("nan")},
        {"deadline_max_s": float("nan")},
        {"cycles_per_bit_max": float("inf")},
        {"num_mus": np.float64(2.0)},
        {"radar_full_power": 1},
    ):
        with pytest.raises(ValueError, match=next(iter(kw))):
            EnvParams(**kw)


def test_every_option_says_what_it_takes():
    """Every option of every command has a help line; one with a fixed set of values
    names each of them, and one that takes a number says its range or that it is an
    integer (issue: "every CLI option has a help line that says its unit or its allowed
    values")."""
    import argparse
    import re

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    checked = 0
    for name, command in sub.choices.items():
        for action in command._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            where = f"{name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, where
            for value in action.choices or ():
                assert str(value) in action.help, (where, value)
            if action.type in (int, float):
                assert re.search(r">=|integer|N\b|seconds|steps|episodes", action.help), where
            checked += 1
    assert checked > 30  # every command's options were seen


def test_every_help_page_prints(capsys):
    """`uav-iscc --help` and each command's `--help` print and exit 0: argparse expands
    %-formats in help strings, so a bare "95 % interval" broke the top-level page."""
    import argparse

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for argv in [["--help"], *([name, "--help"] for name in sub.choices)]:
        with pytest.raises(SystemExit) as exit_:
            parser.parse_args(argv)
        assert exit_.value.code == 0, argv
        assert "usage:" in capsys.readouterr().out, argv
