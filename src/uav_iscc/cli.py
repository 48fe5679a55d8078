"""The `uav-iscc` command line: demo, train, evaluate, reproduce.

The work lives in library functions (`training.train_run`, `evaluation.evaluate_table`,
`experiments.reproduce`); this module parses, checks every input before anything is
compiled, and reports a bad value, file or combination as `error: ...` on stderr with
exit status 2 (a traceback only with `--debug`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import typing
from pathlib import Path
from typing import Any

from uav_iscc import presets, scenarios, seeds


class UsageError(ValueError):
    """A bad command-line value, file or combination (reported as `error: ...`, exit 2)."""


def parse_overrides(extra: list[str]) -> tuple[dict[str, str], dict[str, str]]:
    """`--env.num_mus 30 --train.total_steps 100000` -> ({'num_mus': '30'}, {...})."""
    env_o: dict[str, str] = {}
    train_o: dict[str, str] = {}
    it = iter(extra)
    for tok in it:
        name, _, value = tok.partition("=")
        if not value:
            value = next(it, None)
            if value is None:
                raise UsageError(f"override {tok} needs a value")
        if name.startswith("--env."):
            env_o[name[6:]] = value
        elif name.startswith("--train."):
            train_o[name[8:]] = value
        else:
            raise UsageError(
                f"unknown argument {tok!r}; overrides look like --env.X V or --train.X V"
            )
    return env_o, train_o


_BOOLS = {"true": True, "1": True, "false": False, "0": False}


def _parse_value(cls: Any, name: str, kind: Any, text: str) -> Any:
    """`text` as the field's type, exactly: ints by `int()`, booleans only true/false/1/0,
    tuples as comma-separated ints."""
    where = f"{cls.__name__}.{name} = {text!r}"
    if kind is bool:
        if text.lower() not in _BOOLS:
            raise UsageError(f"{where} is invalid; allowed: true, false, 1 or 0")
        return _BOOLS[text.lower()]
    try:
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        if typing.get_origin(kind) is tuple:
            return tuple(int(x) for x in text.split(","))
    except ValueError:
        allowed = {int: "an integer", float: "a number"}.get(kind, "comma-separated integers")
        raise UsageError(f"{where} is invalid; allowed: {allowed}") from None
    return text


def cast_overrides(cls: Any, overrides: dict[str, str]) -> dict[str, Any]:
    """Cast override strings to the dataclass fields' declared types."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    out: dict[str, Any] = {}
    for k, v in overrides.items():
        if k not in names:
            raise UsageError(f"unknown field {k!r} of {cls.__name__}; allowed: {', '.join(names)}")
        out[k] = _parse_value(cls, k, hints[k], v)
    return out


def _at_least(name: str, value: int, low: int) -> int:
    if value < low:
        raise UsageError(f"{name} = {value}; allowed: an integer >= {low}")
    return value


def build_config(algo: str, scenario: str, preset: str, extra: list[str]) -> tuple[Any, Any]:
    """(trainer config, env params) of a run: the scenario, then the preset, then the
    --env.X / --train.X overrides; everything validated."""
    from uav_iscc import algos
    from uav_iscc.params import EnvParams

    env_o, train_o = parse_overrides(extra)
    params = scenarios.get(
        scenario, **{**presets.env_overrides(preset), **cast_overrides(EnvParams, env_o)}
    )
    cls = algos.config_class(algo)
    cfg = algos.make_config(
        algo, **{**presets.train_overrides(preset, algo), **cast_overrides(cls, train_o)}
    )
    return cfg, params


def _train(args: argparse.Namespace, extra: list[str]) -> int:
    from uav_iscc import training

    _at_least("--checkpoint-every", args.checkpoint_every, 1)
    if args.resume:
        if extra:
            raise UsageError(
                f"--resume takes the configuration from {Path(args.resume) / 'config.json'}; "
                f"drop the overrides ({' '.join(extra)}) or edit that file"
            )
        run_dir = Path(args.resume)
        cfg, params, seed, scenario = training.read_config(run_dir)
        training.check_checkpoint(run_dir)
        preset = training.read_preset(run_dir)
    else:
        cfg, params = build_config(args.algo, args.scenario, args.preset, extra)
        seed, scenario, preset = seeds.check_train_seed(args.seed), args.scenario, args.preset
        stamp = time.strftime("%Y%m%d-%H%M%S")
        run_dir = Path(args.out or f"runs/{args.algo}-{scenario}-{preset}-s{seed}-{stamp}")
    print(
        f"training {cfg.algo} ({preset}) on {scenario} (M={params.num_uavs}, "
        f"K={params.num_mus}), seed {seed}: {cfg.num_updates} updates x "
        f"{cfg.num_envs * cfg.rollout_steps} env steps -> {run_dir}"
    )
    t0 = time.perf_counter()
    try:
        training.train_run(
            cfg, params, run_dir, seed, scenario,
            resume=bool(args.resume), checkpoint_every=args.checkpoint_every,
            progress=not args.quiet, preset=preset,
        )  # fmt: skip
    except training.TrainingInterruptedError as e:
        print(f"\n{e}", file=sys.stderr)
        return 130 if e.signum == 2 else 143
    print(f"done in {time.perf_counter() - t0:.1f} s: {run_dir}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from uav_iscc import evaluation

    run_dirs = [Path(d) for d in args.run_dir]
    names = (
        args.policy
        if args.policy is not None
        else (["greedy", "random"] if run_dirs else ["greedy"])
    )
    _at_least("--episodes", args.episodes, 1)
    _at_least("--oracle-every", args.oracle_every, 0)
    _at_least("--assoc-oracle-every", args.assoc_oracle_every, 0)
    params = None if run_dirs else scenarios.get(args.scenario)
    out = run_dirs[0] if len(run_dirs) == 1 else Path(args.out)
    rows = evaluation.evaluate_table(
        run_dirs, names, params, args.episodes, args.split, out,
        oracle_every=args.oracle_every, assoc_oracle_every=args.assoc_oracle_every,
        stochastic=args.stochastic,
    )  # fmt: skip
    _print_table(rows, out, args.episodes, args.split)
    return 0


def _print_table(rows: dict, out: Path, episodes: int, split: str) -> None:
    """The evaluation table with the rules and episodes it ran under."""
    from uav_iscc import evaluation

    doc = json.loads((out / "evaluation.json").read_text())
    params = doc["protocol"]["environment"]
    rules = ", ".join(f"{k}={params[k]}" for k in evaluation.RULE_FIELDS)
    print(f"{episodes} {split} episodes; every row under the same rules: {rules}")
    print(evaluation.format_table(rows, evaluation.TABLE_COLUMNS))
    print(f"wrote {out / 'evaluation.csv'}")


def _curves(args: argparse.Namespace) -> int:
    from uav_iscc import plots

    _at_least("--smooth", args.smooth, 1)
    csvs = [Path(d) / "metrics.csv" for d in args.run_dir]
    for f in csvs:
        if not f.is_file():
            raise FileNotFoundError(f"{f.parent}: no metrics.csv (not a run directory?)")
    png = plots.learning_curves(csvs, Path(args.out), args.title, smooth=args.smooth)
    print(f"wrote {png}")
    return 0


def _demo(args: argparse.Namespace, extra: list[str]) -> int:
    """The main job: a short training run of the tuned preset, its curves, and an
    evaluation beside energy-min, greedy and random (--env.X / --train.X apply too)."""
    from uav_iscc import evaluation, plots, training

    _at_least("--steps", args.steps, 1)
    _at_least("--episodes", args.episodes, 1)
    # No tail anneal by default: a demo this short would anneal from its first update
    # (an --train.anneal_steps of the user's comes later and wins).
    from uav_iscc import algos

    fields = {f.name for f in dataclasses.fields(algos.config_class(args.algo))}
    anneal = ["--train.anneal_steps", "0"] if "anneal_steps" in fields else []
    cfg, params = build_config(
        args.algo, args.scenario, args.preset,
        [*anneal, *extra, "--train.total_steps", str(args.steps)],
    )  # fmt: skip
    run_dir = Path(args.out)
    print(
        f"demo: {cfg.algo} ({args.preset}) on {args.scenario} (M={params.num_uavs}, "
        f"K={params.num_mus}) for {cfg.num_updates} updates x "
        f"{cfg.num_envs * cfg.rollout_steps} env steps -> {run_dir}"
    )
    t0 = time.perf_counter()
    training.train_run(
        cfg, params, run_dir, args.seed, args.scenario, progress=not args.quiet,
        preset=args.preset,
    )  # fmt: skip
    print(f"trained in {time.perf_counter() - t0:.1f} s (compile included)")
    png = plots.learning_curves(
        run_dir / "metrics.csv",
        run_dir / "learning_curves.png",
        f"{cfg.algo} ({args.preset}) on {args.scenario}, seed {args.seed}",
    )
    print(f"wrote {png}")
    rows = evaluation.evaluate_table(
        [run_dir], ["energy-min", "greedy", "random"], None, args.episodes, "test", run_dir,
        oracle_every=40,
    )  # fmt: skip
    _print_table(rows, run_dir, args.episodes, "test")
    print(f"wrote {run_dir / 'evaluation.csv'} and {run_dir / 'eval_trajectory.png'}")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from uav_iscc.experiments import reproduce, specs

    if args.seeds is not None:
        _at_least("--seeds", args.seeds, 1)
    _at_least("--workers", args.workers, 1)
    _at_least("--retries", args.retries, 0)
    specs.select(args.figure)  # ValueError naming the figures before anything runs
    failed = reproduce(
        args.figure, args.budget, args.seeds, args.backend, args.address, args.out,
        args.workers, args.retries, args.preset,
    )  # fmt: skip
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    from uav_iscc.algos import ALGOS, heuristics
    from uav_iscc.experiments import runner, specs

    algos_help = f"trainer: {', '.join(ALGOS)}"
    preset_help = f"training preset: {', '.join(presets.NAMES)} (docs/learning.md)"
    scenario_help = f"network: {', '.join(scenarios.names())} (docs/model.md)"
    p = argparse.ArgumentParser(prog="uav-iscc", description=__doc__.split("\n")[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="cmd", required=True)

    d = sub.add_parser(
        "demo", help="the main job: short training run, curves, evaluation (--env.X, --train.X)"
    )
    d.add_argument("--algo", default="atb-mappo", choices=ALGOS, help=algos_help)
    d.add_argument("--preset", default="tuned", choices=presets.NAMES, help=preset_help)
    d.add_argument("--scenario", default="default", choices=scenarios.names(), help=scenario_help)
    d.add_argument("--steps", type=int, default=16_000, help="env steps of training (>= 1)")
    d.add_argument("--episodes", type=int, default=4, help="evaluation episodes (>= 1)")
    d.add_argument("--seed", type=int, default=0, help="training seed (integer)")
    d.add_argument("--out", default="runs/demo", help="run directory to create (a folder)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")

    t = sub.add_parser(
        "train", help="train a MAPPO variant or MADDPG (overrides: --env.X V, --train.X V)"
    )
    t.add_argument("--algo", default="atb-mappo", choices=ALGOS, help=algos_help)
    t.add_argument(
        "--preset", default="paper", choices=presets.NAMES,
        help="training preset: paper (Tables II-III as written) or tuned (docs/learning.md); "
        "--env.X / --train.X apply on top",
    )  # fmt: skip
    t.add_argument("--scenario", default="default", choices=scenarios.names(), help=scenario_help)
    t.add_argument("--seed", type=int, default=0, help="training seed (integer)")
    t.add_argument(
        "--out", default="", help="run directory to create, a folder (default runs/<algo>-...)"
    )
    t.add_argument(
        "--resume", default="", metavar="RUN_DIR", help="continue the run in this folder exactly"
    )
    t.add_argument(
        "--checkpoint-every", type=int, default=10, help="updates between checkpoints (>= 1)"
    )
    t.add_argument("--quiet", action="store_true", help="no progress bar")

    e = sub.add_parser("evaluate", help="evaluate trained runs and/or heuristic policies")
    e.add_argument(
        "run_dir",
        nargs="*",
        default=[],
        help="run folders, each with config.json and checkpoint.msgpack",
    )
    e.add_argument(
        "--policy", nargs="*", default=None,
        help=f"schemes among {', '.join(heuristics.POLICIES)}, oracle, or all for every one "
        "(docs/baselines.md)",
    )  # fmt: skip
    e.add_argument(
        "--scenario", default="default", choices=scenarios.names(),
        help=f"network of the schemes when no run folder is given: {', '.join(scenarios.names())}",
    )  # fmt: skip
    e.add_argument("--episodes", type=int, default=5, help="evaluation episodes (>= 1)")
    e.add_argument(
        "--split", default="test", choices=list(seeds.EPISODE_SETS),
        help="episode set: test (results) or validation (design choices); docs/reproduction.md",
    )  # fmt: skip
    e.add_argument(
        "--out", default="runs/evaluation", help="output folder (with one run folder: that folder)"
    )
    e.add_argument(
        "--stochastic", action="store_true",
        help="also evaluate each checkpoint's sampled policy (row <algo>:<run>:sampled)",
    )  # fmt: skip
    e.add_argument(
        "--oracle-every", type=int, default=20,
        help="solve the oracle at every N-th slot for each policy's gap column (>= 0; 0: off)",
    )  # fmt: skip
    e.add_argument(
        "--assoc-oracle-every", type=int, default=50,
        help="solve the association oracle at every N-th slot: the assoc-oracle row and the "
        "learned rows' gap to it (>= 0; 0: off)",
    )  # fmt: skip

    c = sub.add_parser("curves", help="learning curves of runs: their mean, 95 % interval band")
    c.add_argument("run_dir", nargs="+", help="run folders (their metrics.csv)")
    c.add_argument("--out", default="runs/curves.png", help="PNG file to write")
    c.add_argument("--smooth", type=int, default=1, help="moving average over N updates (>= 1)")
    c.add_argument("--title", default="", help="figure title (text; default none)")

    r = sub.add_parser("reproduce", help="run the declared experiments of Sec. IV and report")
    r.add_argument("--figure", default="all", help=f"all, or ids among: {', '.join(specs.FIGURES)}")
    r.add_argument("--seeds", type=int, default=None, help="seeds per point (>= 1; budget default)")
    r.add_argument(
        "--budget",
        default="quick",
        choices=list(specs.BUDGETS),
        help=f"training length: {', '.join(specs.BUDGETS)}",
    )
    r.add_argument("--preset", default="paper", choices=presets.NAMES, help=preset_help)
    r.add_argument(
        "--backend",
        default="local",
        choices=runner.BACKENDS,
        help=f"where trials run: {', '.join(runner.BACKENDS)}",
    )
    r.add_argument(
        "--address", default="", help="Ray cluster address, host:port (default: a local Ray)"
    )
    r.add_argument("--workers", type=int, default=2, help="local processes / Ray CPUs (>= 1)")
    r.add_argument("--retries", type=int, default=1, help="retries of a failed trial (>= 0)")
    r.add_argument("--out", default="runs/reproduce", help="output folder (trials, report.md)")
    return p


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    debug = "--debug" in argv
    try:
        args, extra = build_parser().parse_known_args(argv)
        from uav_iscc import runtime

        runtime.enable_compile_cache()
        if args.cmd == "train":
            return _train(args, extra)
        if args.cmd == "demo":
            return _demo(args, extra)
        if extra:
            raise UsageError(f"unrecognized arguments: {' '.join(extra)}")
        return {"evaluate": _evaluate, "reproduce": _reproduce, "curves": _curves}[args.cmd](args)
    except (ValueError, FileNotFoundError, NotADirectoryError, json.JSONDecodeError) as e:
        if debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
