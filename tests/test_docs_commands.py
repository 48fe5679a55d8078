"""Every `uav-iscc` command written in README.md, BENCHMARKS.md and docs/*.md is one the
CLI accepts: its subcommand and options parse, a `train` or `demo` command's overrides
build a valid configuration (`cli.build_config`, every config's own checks), an
`evaluate` command names known schemes and a `reproduce` command known figures. Nothing
is run, so the check costs no compile. Placeholders are the docs' convention: S for a
seed, RUN_* and `...` for run folders."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from uav_iscc import cli, evaluation
from uav_iscc.experiments import specs

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", ROOT / "BENCHMARKS.md", *sorted((ROOT / "docs").glob("*.md"))]


def _commands(text: str) -> list[str]:
    """The `uav-iscc ...` commands of a Markdown text: lines of fenced blocks (with their
    backslash continuations, less a trailing comment) and inline code spans that start
    with a subcommand."""
    found = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = re.sub(r"\s+#.*$", "", line.strip())
            if line.startswith("uav-iscc "):
                found.append(line)
    prose = re.sub(r"```[a-z]*\n.*?```", "", text, flags=re.S)
    span = r"`(uav-iscc (?:demo|train|evaluate|curves|reproduce)(?:\s[^`]*)?)`"
    found += [" ".join(m.split()) for m in re.findall(span, prose)]
    return found


def _placeholders(token: str) -> str:
    return "0" if token == "S" else token


CASES = [
    pytest.param(cmd, id=f"{path.name}:{i}")
    for path in DOCS
    for i, cmd in enumerate(_commands(path.read_text()))
]


def test_the_docs_hold_commands_of_every_subcommand():
    """The scan finds the docs' commands (it would pass vacuously on none)."""
    subs = {shlex.split(c.values[0])[1] for c in CASES}
    assert {"train", "evaluate", "reproduce", "curves"} <= subs and len(CASES) >= 25


@pytest.mark.parametrize("command", CASES)
def test_a_documented_command_is_accepted(command):
    argv = [_placeholders(t) for t in shlex.split(command)[1:]]
    if any(t in ("-h", "--help") for t in argv):
        return
    try:
        args, extra = cli.build_parser().parse_known_args(argv)
    except SystemExit as e:  # argparse's refusal
        pytest.fail(f"{command!r}: refused by the parser (exit {e.code})")
    if args.cmd in ("train", "demo"):
        if getattr(args, "resume", None) is None:
            cli.build_config(args.algo, args.scenario, args.preset, extra)
        return
    assert not extra, f"{command!r}: unrecognized arguments {extra}"
    if args.cmd == "evaluate" and args.policy:
        evaluation.policy_names(args.policy)
    if args.cmd == "reproduce":
        specs.select(args.figure)
