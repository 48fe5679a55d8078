"""The whole command line, fuzzed: every option of every command and every kind of bad
value, refused the same way before anything is computed (docs/reliability.md).

For each option of `uav-iscc demo | train | evaluate | curves | reproduce` (the parser's
own list) and each `--env.X` / `--train.X` field, bad values of each kind: the wrong type;
below or above the allowed range (negative, zero, absurdly large); NaN, +-inf and floats
beyond a float32; empty; paths that are a file, lie under a file, are missing, cannot be
written (under /proc: the tests may run as root, whom permission bits do not stop) or lie
inside a run directory or a reproduction. Each must give exit status 2, exactly one
`error:` line on stderr naming the option, no traceback, no change to the folder the
command runs in (listed before and after), within `BOUND_S`.

The allowed ranges come from the validation code, not from a copy: the tables of
`params.validate`, the `check_*` calls a trainer config makes (recorded while a default
config is built) and the CLI's own `_in_range` calls (recorded while a valid command line
runs). The work itself (training, evaluation, plotting, a reproduction) and the memory
estimate are replaced by a sentinel that fails the test when reached, so nothing here
compiles or trains: every bad value is refused before any of it.

`test_every_option_refuses_every_kind` tries one value of every kind for every option;
the hypothesis tests draw many more (profiles "ci" and "nightly", tests/conftest.py).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any
from unittest import mock

import pytest
from hypothesis import given
from hypothesis import strategies as st

import uav_iscc.experiments
from uav_iscc import cli, design, evaluation, memory, params, plots, training
from uav_iscc.algos import common, heuristics, maddpg, mappo, mappo_config
from uav_iscc.design import Design
from uav_iscc.params import EnvParams

BOUND_S = 5.0  # every refusal comes within this many seconds


class ReachedError(Exception):
    """The command got past its checks to the work: a bad value was accepted."""


def _reached(*_args: Any, **_kw: Any) -> None:
    raise ReachedError


WORK = (
    (training, "train_run"),
    (evaluation, "evaluate_table"),
    (plots, "learning_curves"),
    (uav_iscc.experiments, "reproduce"),
    (memory, "estimate"),
)


@contextlib.contextmanager
def _sentinels():
    with contextlib.ExitStack() as stack:
        for module, name in WORK:
            stack.enter_context(mock.patch.object(module, name, _reached))
        yield


# ------------------------------------------------------------------------- the world

# A valid config.json of a tiny run (no checkpoint beside it).
_CONFIG = json.dumps(
    {
        "scenario": "tiny",
        "seed": 0,
        "preset": "paper",
        "train": dataclasses.asdict(mappo.MAPPOConfig()),
        "env": design.to_dicts(design.spec(num_uavs=2, num_mus=4, episode_length=20))[0],
    }
)


def _world(root: Path) -> None:
    """What the paths point at: a file, run directories (a damaged one, one without a
    checkpoint), a reproduction, and runs with good and with empty metrics.csv."""
    (root / "afile").write_text("not a folder")
    for name, text in (("run", "{}"), ("nockpt", _CONFIG), ("notjson", "{x")):
        (root / name).mkdir()
        (root / name / "config.json").write_text(text)
    (root / "rep" / "trials").mkdir(parents=True)
    (root / "rep" / "trials" / "t.json").write_text("{}")
    (root / "curves").mkdir()
    (root / "curves" / "metrics.csv").write_text("update,env_steps,charts/reward_mu\n1,40,0.5\n")
    (root / "emptycsv").mkdir()
    (root / "emptycsv" / "metrics.csv").write_text("")


def _listing(root: Path) -> list[tuple[str, bool, int]]:
    return sorted(
        (str(p.relative_to(root)), p.is_dir(), 0 if p.is_dir() else p.stat().st_size)
        for p in root.rglob("*")
    )


# Valid command lines, one per command (and MADDPG's trainer): each reaches the work.
BASE: dict[str, list[str]] = {
    "demo": ["demo", "--scenario", "tiny", "--quiet", "--steps", "40", "--out", "new"],
    "train": ["train", "--scenario", "tiny", "--quiet", "--out", "new"],
    "train-resume": ["train", "--quiet"],  # with --resume RUN_DIR
    "train-maddpg": ["train", "--algo", "maddpg", "--scenario", "tiny", "--quiet", "--out", "new"],
    "evaluate": ["evaluate", "--scenario", "tiny", "--episodes", "2", "--out", "new"],
    "curves": ["curves", "curves", "--out", "new.png"],
    "reproduce": [
        "reproduce", "--budget", "smoke", "--figure", "9", "--seeds", "1", "--out", "new",
    ],
}  # fmt: skip


def _run(argv: list[str], root: Path) -> tuple[int | str, str, float]:
    """(exit status or "reached", stderr, seconds) of `cli.main(argv)` run in `root`."""
    err = io.StringIO()
    t0 = time.perf_counter()
    with (
        contextlib.chdir(root),
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        try:
            rc: int | str = cli.main(argv)
        except SystemExit as e:  # argparse's own usage errors
            rc = e.code if isinstance(e.code, int) else 1
        except ReachedError:
            rc = "reached"
    return rc, err.getvalue(), time.perf_counter() - t0


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """One world for the module's tests: each call leaves it as it was (`_refused`
    checks its listing), so every call sees the same files."""
    root = tmp_path_factory.mktemp("world")
    _world(root)
    return root


def _refused(root: Path, argv: list[str], names: tuple[str, ...]) -> None:
    """`argv`, run in `root`, exits 2 with one `error:` line naming one of `names`, no
    traceback, nothing written, within BOUND_S."""
    before = _listing(root)
    with _sentinels():
        rc, err, seconds = _run(argv, root)
    where = f"{argv}: {err!r}"
    assert rc == 2, where
    assert "Traceback" not in err, where
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1, where
    assert any(n in lines[0] for n in names), (names, where)
    assert _listing(root) == before, where
    assert seconds < BOUND_S, (seconds, where)


def test_every_base_command_line_is_valid_and_reaches_the_work(world):
    with _sentinels():
        for name, argv in BASE.items():
            rc, err, _ = _run(argv, world)
            assert rc == "reached", (name, err)


# ------------------------------------------------------------------ allowed ranges


def _in_range_calls() -> dict[tuple[str, str], tuple[int, int | None]]:
    """(command, option) -> (low, high) of every `cli._in_range` check that the valid
    command line of each command makes."""
    seen: dict[tuple[str, str], tuple[int, int | None]] = {}
    real = cli._in_range
    with tempfile.TemporaryDirectory() as tmp, _sentinels():
        root = Path(tmp)
        _world(root)
        for argv in BASE.values():

            def record(name, value, low, high=None, cmd=argv[0]):
                seen[(cmd, name)] = (low, high)
                return real(name, value, low, high)

            with mock.patch.object(cli, "_in_range", record):
                _run(argv, root)
    return seen


INT_RANGES = _in_range_calls()

# Integer options without an upper bound, and why any large value is right.
NO_UPPER_BOUND = {
    "--checkpoint-every": "past the number of updates it checkpoints at the end only",
    "--oracle-every": "past the episode length it solves each episode's first slot only",
    "--assoc-oracle-every": "past the episode length it solves each episode's first slot only",
    "--smooth": "a window longer than the run draws the curve unsmoothed",
    "--retries": "retries happen only after a failure, each one more try",
}


def test_every_integer_option_is_checked_and_bounded_or_says_why_not():
    ints = {(cmd, a.option_strings[-1]) for cmd, a in OPTIONS if a.type is int}
    assert ints == set(INT_RANGES), ints ^ set(INT_RANGES)
    unbounded = {opt for (_, opt), (_, high) in INT_RANGES.items() if high is None}
    assert unbounded == set(NO_UPPER_BOUND)


@dataclasses.dataclass(frozen=True)
class Field:
    """What the validation code allows a config field: `kind` int, float, bool, choice
    or hidden (a tuple of ints); `intervals` (low, high, low_open) a number must lie in."""

    cls: str  # "EnvParams", "Design", "MAPPOConfig" or "MADDPGConfig"
    name: str
    kind: str
    intervals: tuple[tuple[float, float, bool], ...] = ()
    choices: tuple[str, ...] = ()


def _env_fields(cls: type, name: str, checks: Any) -> list[Field]:
    """The fields of EnvParams or Design with the ranges of their `validate`'s tables
    (`checks`: the module holding them, params or design)."""
    out = []
    lower = {hi: lo for lo, hi in getattr(checks, "_RANGES", ())}  # *_max >= *_min
    for f in dataclasses.fields(cls):
        kind, n = type(f.default), f.name
        if kind is bool:
            out.append(Field(name, n, "bool"))
        elif kind is str:
            out.append(Field(name, n, "choice", choices=checks.CHOICES[n]))
        elif kind is int:
            lo, hi = checks.INT_BOUNDS[n]
            out.append(Field(name, n, "int", ((lo, hi, False),)))
        else:
            iv = [(-math.inf, math.inf, False)]
            if n in getattr(checks, "_POSITIVE", ()):
                iv.append((0.0, math.inf, True))
            if n in checks._NONNEG:
                iv.append((0.0, math.inf, False))
            if n in checks._UNIT:
                iv.append((0.0, 1.0, False))
            if n in getattr(checks, "_INTERVALS", {}):
                iv.append((*checks._INTERVALS[n][:2], False))
            if n in lower:
                iv.append((getattr(cls(), lower[n]), math.inf, False))
            out.append(Field(name, n, "float", tuple(iv)))
    return out


# Trainer config fields checked inline rather than by a `check_*` helper.
INLINE_CHECKS = {"teacher": ("", *heuristics.POLICIES)}  # "" or a heuristic


def _config_fields(module: Any, cls: type) -> list[Field]:
    """A trainer config's fields with the ranges its `__post_init__` passes to the
    `check_*` helpers (recorded while a default config is built)."""
    seen: dict[str, Field] = {}
    name = cls.__name__

    def rec_int(cfg, n, low):
        seen[n] = Field(name, n, "int", ((low, common.INT_BOUNDS[n], False),))

    def rec_real(cfg, n, low, high=math.inf, open_low=False):
        seen[n] = Field(name, n, "float", ((low, high, open_low),))

    def rec_choice(cfg, n, allowed):
        seen[n] = Field(name, n, "choice", choices=tuple(allowed))

    recorders = dict(
        check_int=rec_int,
        check_real=rec_real,
        check_choice=rec_choice,
        check_bool=lambda cfg, n: seen.setdefault(n, Field(name, n, "bool")),
        check_hidden=lambda cfg: seen.setdefault("hidden", Field(name, "hidden", "hidden")),
    )
    # The config module's own checks, and the shared ones of `common` (`check_kickstart`).
    with mock.patch.multiple(module, **recorders), mock.patch.multiple(common, **recorders):
        cls()
    names = {f.name for f in dataclasses.fields(cls)}
    for n, allowed in INLINE_CHECKS.items():
        if n in names:
            seen.setdefault(n, Field(name, n, "choice", choices=allowed))
    missing = names - set(seen)
    assert not missing, f"{name} fields without a check the fuzz can read: {missing}"
    return list(seen.values())


FIELDS = [
    *_env_fields(EnvParams, "EnvParams", params),
    *_env_fields(Design, "Design", design),
    *_config_fields(mappo_config, mappo.MAPPOConfig),
    *_config_fields(maddpg, maddpg.MADDPGConfig),
]


def test_every_field_refuses_a_value_of_the_wrong_type_in_the_library_too():
    """What the CLI's casting cannot send: a string for a number, bool or tuple, a number
    for a string (MAPPOConfig's value_norm and adv_norm used to take anything)."""
    for cls in (EnvParams, Design, mappo.MAPPOConfig, maddpg.MADDPGConfig):
        for f in dataclasses.fields(cls):
            wrong = 1.5 if isinstance(f.default, str) else "x"
            with pytest.raises(ValueError, match=f"{cls.__name__}.{f.name} = "):
                cls(**{f.name: wrong})


HIDDEN_MAX, HIDDEN_LAYERS = common.INT_BOUNDS["hidden"], common.INT_BOUNDS["hidden_layers"]


# --------------------------------------------------------------- bad values by kind

NOT_NUMBERS = ("", "x", "1,2", "true", "0x10", "--")
NON_FINITE = ("nan", "inf", "-inf", "1e39", "-1e39", "1e400")
NOT_INTS = ("2.5", "1e3", "nan", "inf", "", "x", "0x10")
NOT_BOOLS = ("yes", "no", "", "2", "-1", "truee", "nan")
BAD_HIDDEN = ("", ",", "64,", "0", "-1", "64,0", "x", "2.5", "64;128")
BAD_HIDDEN += (str(HIDDEN_MAX + 1), ",".join(["1"] * (HIDDEN_LAYERS + 1)))


def _ints_outside(low: int, high: int | None) -> list[int]:
    out = [low - 1, low - 10**12]
    if high is not None:
        out += [high + 1, max(high * 10**9, 10**18), 10**30]
    return out


def _floats_outside(intervals: tuple[tuple[float, float, bool], ...]) -> list[float]:
    out = []
    for low, high, low_open in intervals:
        if math.isfinite(low):
            out += [low if low_open else low - max(1.0, abs(low)) * 1e-3, low - 1e6]
            if low_open and low == 0:
                out.append(1e-50)  # positive, but a float32 holds 0
        if math.isfinite(high):
            out += [high + max(1.0, abs(high)) * 1e-3, high + 1e6]
    return out


def field_values(f: Field) -> list[str]:
    """One bad value of each kind for a config field."""
    if f.kind == "int":
        lo, hi, _ = f.intervals[0]
        return [str(v) for v in _ints_outside(int(lo), int(hi))] + list(NOT_INTS)
    if f.kind == "float":
        return [repr(v) for v in _floats_outside(f.intervals)] + [*NON_FINITE, *NOT_NUMBERS]
    if f.kind == "bool":
        return list(NOT_BOOLS)
    if f.kind == "choice":
        return [
            "nope",
            *(c.upper() + " " for c in f.choices if c),
            *([""] if "" not in f.choices else []),
        ]
    return list(BAD_HIDDEN)


def _parses(conv: Any, text: str) -> bool:
    try:
        conv(text)
    except ValueError:
        return False
    return True


TEXT = st.text(max_size=12)


def field_strategy(f: Field) -> st.SearchStrategy[str]:
    """Random bad values for a config field."""
    if f.kind == "int":
        lo, hi, _ = f.intervals[0]
        outside = st.one_of(st.integers(max_value=int(lo) - 1), st.integers(min_value=int(hi) + 1))
        return st.one_of(outside.map(str), TEXT.filter(lambda t: not _parses(int, t)))
    if f.kind == "float":
        parts = [st.sampled_from(NON_FINITE), TEXT.filter(lambda t: not _parses(float, t))]
        parts.append(st.floats(min_value=3.5e38, allow_infinity=False).map(repr))
        for low, high, low_open in f.intervals:
            if math.isfinite(low):
                below = st.floats(max_value=low, exclude_max=not low_open, allow_nan=False)
                parts.append(below.filter(math.isfinite).map(repr))
            if math.isfinite(high):
                above = st.floats(min_value=high, exclude_min=True, allow_nan=False)
                parts.append(above.filter(math.isfinite).map(repr))
        return st.one_of(*parts)
    if f.kind == "bool":
        return TEXT.filter(lambda t: t.lower() not in cli._BOOLS)
    if f.kind == "choice":
        return TEXT.filter(lambda t: t not in f.choices)
    widths = st.lists(st.integers(-5, 2 * HIDDEN_MAX), min_size=1, max_size=HIDDEN_LAYERS + 4)
    bad = widths.filter(lambda w: len(w) > HIDDEN_LAYERS or any(x < 1 or x > HIDDEN_MAX for x in w))
    as_ints = lambda t: [int(x) for x in t.split(",")]  # noqa: E731
    return st.one_of(
        bad.map(lambda w: ",".join(map(str, w))), TEXT.filter(lambda t: not _parses(as_ints, t))
    )


def _field_argv(f: Field, value: str) -> list[str]:
    base = "train-maddpg" if f.cls == "MADDPGConfig" else "train"
    prefix = {"EnvParams": "--env.", "Design": "--design."}.get(f.cls, "--train.")
    return [*BASE[base], f"{prefix}{f.name}={value}"]


@pytest.mark.parametrize("f", FIELDS, ids=[f"{f.cls}.{f.name}" for f in FIELDS])
def test_every_field_refuses_every_kind(f, world):
    for value in field_values(f):
        _refused(world, _field_argv(f, value), (f.name,))


@given(st.data())
def test_fuzzed_fields_are_refused(world, data):
    f = data.draw(st.sampled_from(FIELDS), label="field")
    _refused(world, _field_argv(f, data.draw(field_strategy(f), label="value")), (f.name,))


# ---------------------------------------------------------------- command options


def _options() -> list[tuple[str, Any]]:
    """(command, action) of every option and positional of every command, and --debug."""
    import argparse

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    out = [("train", a) for a in parser._actions if a.option_strings == ["--debug"]]
    for cmd, p in sub.choices.items():
        out += [(cmd, a) for a in p._actions if not isinstance(a, argparse._HelpAction)]
    return out


OPTIONS = _options()

# Bad paths (relative to the world) of each kind, by what the option names.
UNWRITABLE = "/proc/uav-iscc-fuzz"  # no folder can be made there, as root neither
OUT_PATHS = {
    "a file": "afile",
    "under a file": "afile/x",
    "cannot be written": UNWRITABLE + "/x",
    "empty": "",
    "a NUL byte": "a\0b",
}
RUN_OUT_PATHS = {
    **OUT_PATHS,
    "inside a run directory": "run/sub",
    "inside a reproduction": "rep/sub",
    "a reproduction": "rep",
    "holds run directories": ".",
}
REPRODUCTION_OUT_PATHS = {
    **OUT_PATHS,
    "inside a run directory": "run/sub",
    "a run directory": "run",
    "inside another reproduction": "rep/trials/x",
}
RUN_DIRS = {
    "missing": "nope",
    "a file": "afile",
    "not a run directory": "rep",
    "damaged config.json": "run",
    "config.json not JSON": "notjson",
    "no checkpoint": "nockpt",
    "empty": "",
    "a NUL byte": "a\0b",
}
FIGURE_FILES = {  # an existing file is overwritten: no bad value
    "under a file": "afile/x.png",
    "cannot be written": UNWRITABLE + "/x.png",
    "empty": "",
    "a NUL byte": "a\0b.png",
    "a folder": "curves",
    "no image suffix": "new",
    "unknown suffix": "new.xyz",
}
CURVES_RUNS = {
    "missing": "nope",
    "a file": "afile",
    "no metrics.csv": "run",
    "empty metrics.csv": "emptycsv",
    "empty": "",
}
BAD_MATH = (r"$\frac$", r"$\sqrt{$", r"$x^^$", r"$x_$", "${$", r"a $\left($ b")
TEXT_OPTIONS: dict[tuple[str, str], dict[str, Any]] = {
    ("train", "--out"): RUN_OUT_PATHS,
    ("demo", "--out"): RUN_OUT_PATHS,
    ("train", "--resume"): RUN_DIRS,
    ("evaluate", "--out"): OUT_PATHS,
    ("evaluate", "run_dir"): RUN_DIRS,
    ("reproduce", "--out"): REPRODUCTION_OUT_PATHS,
    ("curves", "--out"): FIGURE_FILES,
    ("curves", "run_dir"): CURVES_RUNS,
    ("curves", "--title"): {"bad mathtext": BAD_MATH},
    ("reproduce", "--figure"): {"unknown": ("99", "", "3,", ",", "all,3", "ALL")},
    ("reproduce", "--address"): {"with the local backend": ("auto", "host:1")},
    ("evaluate", "--policy"): {"unknown": ("nope", "", "Greedy"), "none at all": (None,)},
}


def _name(cmd: str, a: Any) -> str:
    return a.option_strings[-1] if a.option_strings else a.dest


def _option_argv(cmd: str, a: Any, value: str | None) -> tuple[list[str], tuple[str, ...]]:
    """(argv, names one of which the error must say) for `value` of option `a`."""
    if a.option_strings == ["--debug"]:  # the top-level flag
        return [f"--debug={value}", *BASE["train"]], ("--debug",)
    base = list(BASE["train-resume" if a.dest == "resume" else cmd])
    if not a.option_strings:  # a positional run folder, in place of the base's
        if cmd == "curves":
            base.remove("curves")
        path = f"./{value}" if value and not value.startswith("/") else value
        return [*base, path], ("RUN_DIR", *([value] if value else []))
    opt = a.option_strings[-1]
    if a.nargs == "*":  # --policy NAME ...
        return [*base, opt, *([] if value is None else [value])], (opt,)
    return [*base, f"{opt}={value}"], (opt,)


def option_values(cmd: str, a: Any) -> list[str | None]:
    """One bad value of each kind for an option."""
    opt = _name(cmd, a)
    if a.nargs == 0:  # a flag
        return ["1", "x", ""]
    if a.choices:
        return ["", "nope", *(str(c).upper() for c in a.choices), f"{next(iter(a.choices))} "]
    if a.type is int:
        low, high = INT_RANGES[(cmd, opt)]
        return [str(v) for v in _ints_outside(low, high)] + list(NOT_INTS)
    kinds = TEXT_OPTIONS.get((cmd, opt))
    assert kinds, f"no bad values for {cmd} {opt}: add them to TEXT_OPTIONS"
    return [v for vals in kinds.values() for v in (vals if isinstance(vals, tuple) else (vals,))]


@pytest.mark.parametrize(("cmd", "a"), OPTIONS, ids=[f"{c} {_name(c, a)}" for c, a in OPTIONS])
def test_every_option_refuses_every_kind(cmd, a, world):
    for value in option_values(cmd, a):
        _refused(world, *_option_argv(cmd, a, value))


def test_address_is_checked_for_the_ray_backend(world):
    for address in ("nohost", "host:", ":80", "host:0", "host:65536", "host:x", "ray://h"):
        argv = [*BASE["reproduce"], "--backend=ray", f"--address={address}"]
        _refused(world, argv, ("--address",))


def test_resume_refuses_out_and_overrides(world):
    _refused(world, [*BASE["train-resume"], "--resume=nockpt", "--out=x"], ("--out",))
    _refused(world, [*BASE["train-resume"], "--resume=nockpt", "--env.num_mus=3"], ("--resume",))


def _path_strategy(kinds: dict[str, Any], parents: tuple[str, ...]) -> st.SearchStrategy[str]:
    """A bad path of a listed kind, or a new name under a parent that makes it bad."""
    listed = [v for v in kinds.values() if isinstance(v, str)]
    names = st.text("abcxyz_-.0123456789", min_size=1, max_size=8).filter(
        lambda t: t not in (".", "..")
    )
    under = st.builds(lambda p, n: f"{p}/{n}", st.sampled_from(parents), names)
    return st.one_of(st.sampled_from(listed), under)


def option_strategy(cmd: str, a: Any) -> st.SearchStrategy[str | None]:
    """Random bad values for an option."""
    opt = _name(cmd, a)
    if a.nargs == 0:
        return TEXT
    if a.choices:
        return TEXT.filter(lambda t: t not in a.choices)
    if a.type is int:
        low, high = INT_RANGES[(cmd, opt)]
        outside = st.integers(max_value=low - 1)
        if high is not None:
            outside = st.one_of(outside, st.integers(min_value=high + 1))
        return st.one_of(outside.map(str), TEXT.filter(lambda t: not _parses(int, t)))
    paths = {
        "--out": {"train": (RUN_OUT_PATHS, ("afile", UNWRITABLE, "run", "rep")),
                  "demo": (RUN_OUT_PATHS, ("afile", UNWRITABLE, "run", "rep")),
                  "evaluate": (OUT_PATHS, ("afile", UNWRITABLE)),
                  "reproduce": (REPRODUCTION_OUT_PATHS, ("afile", UNWRITABLE, "run", "rep")),
                  "curves": (FIGURE_FILES, ("afile", UNWRITABLE))},
        "--resume": {"train": (RUN_DIRS, ("afile", "nope", "rep", UNWRITABLE))},
        "run_dir": {"evaluate": (RUN_DIRS, ("afile", "nope", "rep")),
                    "curves": (CURVES_RUNS, ("afile", "nope", "rep"))},
    }  # fmt: skip
    if opt in paths:
        kinds, parents = paths[opt][cmd]
        return _path_strategy(kinds, parents)
    plain = st.text(max_size=8).filter(lambda t: "$" not in t and "\\" not in t)
    return {
        "--title": st.builds(lambda x, m, y: x + m + y, plain, st.sampled_from(BAD_MATH), plain),
        "--figure": TEXT.map(lambda t: t + "?"),  # no figure id holds a "?"
        "--address": st.text(min_size=1, max_size=12),  # the local backend takes none
        "--policy": TEXT.filter(
            lambda t: (
                t not in heuristics.POLICIES
                and not t.startswith("-")
                and t not in ("all", "oracle")
            )
        ),
    }[opt]


@given(st.data())
def test_fuzzed_options_are_refused(world, data):
    cmd, a = data.draw(st.sampled_from(OPTIONS), label="option")
    value = data.draw(option_strategy(cmd, a), label="value")
    _refused(world, *_option_argv(cmd, a, value))
