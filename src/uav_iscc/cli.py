"""The `uav-iscc` command line: demo, train, evaluate, reproduce.

The work lives in library functions (`training.train_run`, `evaluation.evaluate_table`,
`experiments.reproduce`); this module parses, checks every input before anything is
compiled, and reports a bad value, file or combination as `error: ...` on stderr with
exit status 2 (a traceback only with `--debug`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import sys
import tempfile
import time
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from uav_iscc import design, presets, scenarios, seeds


class UsageError(ValueError):
    """A bad command-line value, file or combination (reported as `error: ...`, exit 2)."""


OVERRIDE_SECTIONS = ("env", "design", "train")  # --env.X: EnvParams, --design.X: Design


def parse_overrides(extra: list[str]) -> dict[str, dict[str, str]]:
    """`--env.num_mus 30 --design.obs_load true --train.total_steps 100000` ->
    {'env': {'num_mus': '30'}, 'design': {'obs_load': 'true'}, 'train': {...}}."""
    out: dict[str, dict[str, str]] = {s: {} for s in OVERRIDE_SECTIONS}
    it = iter(extra)
    for tok in it:
        name, eq, value = tok.partition("=")
        if not eq:
            value = next(it, None)
            if value is None:
                raise UsageError(f"override {tok} needs a value")
        section, dot, field = name.removeprefix("--").partition(".")
        if not (name.startswith("--") and dot and section in out):
            raise UsageError(
                f"unknown argument {tok!r}; overrides look like --env.X V, --design.X V or "
                "--train.X V"
            )
        out[section][field] = value
    return out


def cast_overrides(cls: Any, overrides: dict[str, str]) -> dict[str, Any]:
    """Cast override strings to the dataclass fields' declared types."""
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    out: dict[str, Any] = {}
    for k, v in overrides.items():
        if k == "algo":
            raise UsageError(f"{cls.__name__}.algo is chosen with --algo, not --train.algo")
        if k not in names:
            moved = " (a Design field: --design.X)" if k in design.FIELDS else ""
            raise UsageError(
                f"unknown field {k!r} of {cls.__name__}{moved}; allowed: {', '.join(names)}"
            )
        out[k] = _parse_value(cls, k, hints[k], v)
    return out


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


def _in_range(name: str, value: int, low: int, high: int | None = None) -> int:
    """`value` if low <= value (<= high); UsageError naming the option and the range."""
    if value < low or (high is not None and value > high):
        upto = f" and <= {high}" if high is not None else ""
        raise UsageError(f"{name} = {value}; allowed: an integer >= {low}{upto}")
    return value


# Training seeds: below the evaluation episode sets' base seeds (`seeds`), so that no
# training run draws from the keys of the validation or test episodes.
SEED_MAX = seeds.TRAIN_SEED_LIMIT - 1
# Reproduction: one trial per seed and point (the plan is built in memory; 1,000 seeds of
# every figure at the quick budget are weeks of CPU), and one process per worker.
MAX_SEEDS = 1000
MAX_WORKERS = 1024


def _is_run(folder: Path) -> bool:
    """Whether `folder` is a run directory (it holds config.json)."""
    from uav_iscc import training

    return (folder / training.CONFIG).is_file()


def _is_reproduction(folder: Path) -> bool:
    """Whether `folder` is a reproduction's output (trials/ with a finished trial, or the
    failures.json of a report)."""
    trials = folder / "trials"
    return trials.is_dir() and ((folder / "failures.json").is_file() or any(trials.glob("*.json")))


def _writable(option: str, path: Path, folder: Path) -> None:
    """UsageError unless a folder can be made in `folder` (made and removed at once: the
    one sure test, as root too, where the permission bits do not stop a write)."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".uav-iscc-", dir=folder))
    except OSError as e:
        raise UsageError(
            f"{option} = {str(path)!r} cannot be written ({folder}: {e.strerror}); allowed: "
            "a folder this user can write"
        ) from None


def _path_text(option: str, path: str | Path) -> None:
    """UsageError for a path that no file system takes: empty, or with a NUL byte."""
    if not str(path) or "\0" in str(path):
        what = "is empty" if not str(path) else f"= {str(path)!r} holds a NUL byte"
        raise UsageError(f"{option} {what}; allowed: a path")


def out_folder(option: str, path: str | Path, kind: str = "output") -> Path:
    """`path` as the folder a command writes into (with `kind` "file": the file, in its
    folder), checked before anything is computed: not a file and under no file, and
    writable. For `kind` "run" (a training run) and "reproduction", no run nests in
    another: the folder is inside no run directory or reproduction; a run's is no
    reproduction and holds no run directories; a reproduction's is no run directory.
    UsageError naming the option otherwise."""
    _path_text(option, path)
    path = Path(path)
    where = Path(os.path.abspath(path))
    folder = where.parent if kind == "file" else where
    existing = next(q for q in (folder, *folder.parents) if q.exists())
    if not existing.is_dir():
        what = "is a file" if existing == where else f"is under the file {existing}"
        raise UsageError(f"{option} = {str(path)!r} {what}; allowed: a folder (new or existing)")
    _writable(option, path, existing)
    if kind in ("output", "file"):
        return path
    for q in where.resolve().parents:
        for test, name in ((_is_run, "the run directory"), (_is_reproduction, "the reproduction")):
            if test(q):
                raise UsageError(
                    f"{option} = {str(path)!r} is inside {name} {q}; allowed: a folder "
                    "outside every run directory and reproduction"
                )
    if not where.is_dir():
        return path
    if kind == "run" and _is_reproduction(where):
        raise UsageError(f"{option} = {str(path)!r} is a reproduction; allowed: a run folder")
    if kind == "run":
        nested = next((c for c in sorted(where.iterdir()) if c.is_dir() and _is_run(c)), None)
        if nested is not None:
            raise UsageError(
                f"{option} = {str(path)!r} holds the run directory {nested}; allowed: a "
                "folder that holds no runs"
            )
    if kind == "reproduction" and _is_run(where):
        raise UsageError(
            f"{option} = {str(path)!r} is a run directory; allowed: a reproduction folder"
        )
    return path


@contextlib.contextmanager
def _about(option: str, value: Any) -> Iterator[None]:
    """A bad value or file found in the block (ValueError, OSError) as a UsageError that
    starts with the option and its value."""
    try:
        yield
    except (ValueError, OSError) as e:
        shown = str(value) if isinstance(value, Path) else value
        raise UsageError(f"{option} = {shown!r}: {e}") from None


def run_folder(option: str, path: str | Path) -> Path:
    """An existing run directory (config.json inside) that this command may write into
    (a checkpoint, an evaluation); UsageError naming the option otherwise."""
    _path_text(option, path)
    path = Path(path)
    if not path.is_dir() or not _is_run(path):
        what = "is a file" if path.is_file() else "is not a run directory (no config.json)"
        raise UsageError(f"{option} = {str(path)!r} {what}; allowed: a run folder")
    _writable(option, path, path)
    return path


def build_config(algo: str, scenario: str, preset: str, extra: list[str]) -> tuple[Any, Any]:
    """(trainer config, env spec) of a run: the scenario, then the preset, then the
    --env.X / --design.X / --train.X overrides; everything validated."""
    from uav_iscc import algos
    from uav_iscc.params import EnvParams

    o = parse_overrides(extra)
    params = scenarios.get(
        scenario,
        **cast_overrides(EnvParams, o["env"]),
        **{**presets.design_overrides(preset), **cast_overrides(design.Design, o["design"])},
    )
    cls = algos.config_class(algo)
    cfg = algos.make_config(
        algo, **{**presets.train_overrides(preset, algo), **cast_overrides(cls, o["train"])}
    )
    algos.check_params(cfg, params)  # refuses a config these params cannot train
    return cfg, params


def _fits(params: Any, cfg: Any = None, episodes: int = 0, processes: int = 1) -> None:
    """The memory check of a configuration (`memory.check`), as a usage error."""
    from uav_iscc import memory

    try:
        memory.check(memory.estimate(params, cfg, episodes), processes)
    except ValueError as e:
        raise UsageError(str(e)) from None


def _train(args: argparse.Namespace, extra: list[str]) -> int:
    from uav_iscc import training

    _in_range("--checkpoint-every", args.checkpoint_every, 1)
    _in_range("--seed", args.seed, 0, SEED_MAX)
    if args.resume is not None:
        if extra:
            raise UsageError(
                f"--resume takes the configuration from {Path(args.resume) / 'config.json'}; "
                f"drop the overrides ({' '.join(extra)}) or edit that file"
            )
        if args.out is not None:
            raise UsageError(f"--resume continues {args.resume!r} in place; drop --out")
        run_dir = run_folder("--resume", args.resume)
        with _about("--resume", run_dir):
            cfg, params, seed, scenario = training.read_config(run_dir)
            training.check_checkpoint(run_dir)
            preset = training.read_preset(run_dir)
    else:
        cfg, params = build_config(args.algo, args.scenario, args.preset, extra)
        seed, scenario, preset = args.seed, args.scenario, args.preset
        stamp = time.strftime("%Y%m%d-%H%M%S")
        default = f"runs/{args.algo}-{scenario}-{preset}-s{seed}-{stamp}"
        run_dir = out_folder("--out", default if args.out is None else args.out, "run")
    _fits(params, cfg)
    print(
        f"training {cfg.algo} ({preset}) on {scenario} (M={params.num_uavs}, "
        f"K={params.num_mus}), seed {seed}: {cfg.num_updates} updates x "
        f"{cfg.num_envs * cfg.rollout_steps} env steps -> {run_dir}"
    )
    t0 = time.perf_counter()
    try:
        training.train_run(
            cfg, params, run_dir, seed, scenario,
            resume=args.resume is not None, checkpoint_every=args.checkpoint_every,
            progress=not args.quiet, preset=preset,
        )  # fmt: skip
    except training.TrainingInterruptedError as e:
        print(f"\n{e}", file=sys.stderr)
        return 130 if e.signum == 2 else 143
    print(f"done in {time.perf_counter() - t0:.1f} s: {run_dir}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from uav_iscc import evaluation, training

    _in_range("--episodes", args.episodes, 1, evaluation.MAX_EPISODES)
    _in_range("--oracle-every", args.oracle_every, 0)
    _in_range("--assoc-oracle-every", args.assoc_oracle_every, 0)
    if args.policy is not None and not args.policy and not args.run_dir:
        raise UsageError("--policy names no scheme and no RUN_DIR is given: nothing to evaluate")
    run_dirs = [run_folder("RUN_DIR", d) for d in args.run_dir]
    names = (
        args.policy
        if args.policy is not None
        else (["greedy", "random"] if run_dirs else ["greedy"])
    )
    with _about("--policy", names):
        evaluation.policy_names(names)
    configs = []
    for d in run_dirs:
        with _about("RUN_DIR", d):
            configs.append(training.read_config(d))
            training.check_checkpoint(d)
    given = None if run_dirs else scenarios.get(args.scenario)
    out = run_dirs[0] if len(run_dirs) == 1 else out_folder("--out", args.out)
    params = configs[0][1] if configs else given
    _fits(params, episodes=args.episodes)
    rows = evaluation.evaluate_table(
        run_dirs, names, given, args.episodes, args.split, out,
        oracle_every=args.oracle_every, assoc_oracle_every=args.assoc_oracle_every,
        stochastic=args.stochastic,
    )  # fmt: skip
    _print_table(rows, params, args.episodes, args.split)
    print(f"wrote {out / 'evaluation.csv'}")
    return 0


def _print_table(rows: dict, params: Any, episodes: int, split: str) -> None:
    """The evaluation table with the rules and episodes it ran under."""
    from uav_iscc import evaluation

    rules = ", ".join(f"{k}={getattr(params.design, k)}" for k in evaluation.RULE_FIELDS)
    print(f"{episodes} {split} episodes; every row under the same rules: {rules}")
    print(evaluation.format_table(rows, evaluation.TABLE_COLUMNS))


def _figure_file(option: str, path: str) -> Path:
    """A figure file to write: not a folder, named with a format matplotlib writes, in a
    folder that can be made and written (`out_folder`)."""
    from matplotlib.figure import Figure

    _path_text(option, path)
    kinds = sorted(Figure().canvas.get_supported_filetypes())
    p = Path(path)
    if p.is_dir() or p.suffix[1:].lower() not in kinds:
        what = "is a folder" if p.is_dir() else "has no image suffix"
        raise UsageError(
            f"{option} = {path!r} {what}; allowed: a file name ending in "
            f"{', '.join('.' + k for k in kinds)}"
        )
    return out_folder(option, p, "file")


def _title(option: str, text: str) -> str:
    """`text` if matplotlib can draw it (math between $ signs must parse)."""
    from matplotlib import cbook, mathtext

    if cbook.is_math_text(text):
        try:
            mathtext.MathTextParser("path").parse(text)
        except ValueError as e:
            why = " ".join(str(e).split())
            raise UsageError(
                f"{option} = {text!r} is not valid mathtext ({why}); allowed: text, with "
                "math between $ signs that parses, or \\$ for a dollar sign"
            ) from None
    return text


def _curves(args: argparse.Namespace) -> int:
    from uav_iscc import plots, runlog

    _in_range("--smooth", args.smooth, 1)
    _title("--title", args.title)
    out = _figure_file("--out", args.out)
    csvs = []
    for d in args.run_dir:
        _path_text("RUN_DIR", d)
        f = Path(d) / runlog.FILE
        if not f.is_file():
            raise UsageError(f"RUN_DIR = {d!r} has no {runlog.FILE} (not a run directory?)")
        with _about("RUN_DIR", Path(d)):
            rows = runlog.read(f)
        if not rows or "env_steps" not in rows[0]:
            raise UsageError(f"RUN_DIR = {d!r}: {f} has no rows (empty or damaged)")
        csvs.append(f)
    png = plots.learning_curves(csvs, out, args.title, smooth=args.smooth)
    print(f"wrote {png}")
    return 0


def _demo(args: argparse.Namespace, extra: list[str]) -> int:
    """The main job: a short training run of the tuned preset, its curves, and an
    evaluation on test episodes beside energy-min as planned for the run's CPU rule,
    greedy and random (--env.X / --design.X / --train.X apply too)."""
    from uav_iscc import algos, evaluation, plots, runlog, training
    from uav_iscc.algos.common import MAX_STEPS

    _in_range("--steps", args.steps, 1, MAX_STEPS)
    _in_range("--episodes", args.episodes, 1, evaluation.MAX_EPISODES)
    _in_range("--seed", args.seed, 0, SEED_MAX)
    if "total_steps" in parse_overrides(extra)["train"]:
        raise UsageError("demo: --train.total_steps is set by --steps; give --steps instead")
    # No tail anneal by default: a demo this short would anneal from its first update
    # (an --train.anneal_steps of the user's comes later and wins).
    fields = {f.name for f in dataclasses.fields(algos.config_class(args.algo))}
    anneal = ["--train.anneal_steps", "0"] if "anneal_steps" in fields else []
    cfg, params = build_config(
        args.algo, args.scenario, args.preset,
        [*anneal, *extra, "--train.total_steps", str(args.steps)],
    )  # fmt: skip
    run_dir = out_folder("--out", args.out, "run")
    _fits(params, cfg, args.episodes)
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
        run_dir / runlog.FILE,
        run_dir / "learning_curves.png",
        f"{cfg.algo} ({args.preset}) on {args.scenario}, seed {args.seed}",
    )
    print(f"wrote {png}")
    # Energy-min as planned for the run's CPU rule (docs/baselines.md, "energy-min-le").
    base = "energy-min-le" if params.design.cpu_shares == "least_energy" else "energy-min"
    rows = evaluation.evaluate_table(
        [run_dir], [base, "greedy", "random"], None, args.episodes, "test", run_dir,
        oracle_every=40,
    )  # fmt: skip
    _print_table(rows, params, args.episodes, "test")
    print(f"wrote {run_dir / 'evaluation.csv'} and {run_dir / 'eval_trajectory.png'}")
    return 0


def _ray_address(address: str, backend: str) -> str:
    """`address` if it is one Ray takes ("" for a local Ray, auto, host:port or
    ray://host:port, port 1..65535) and the backend is ray."""
    if not address:
        return address
    if backend != "ray":
        raise UsageError(f"--address = {address!r} is for --backend ray, not {backend}")
    host, _, port = address.removeprefix("ray://").rpartition(":")
    if address != "auto" and not (host and port.isdigit() and 1 <= int(port) <= 65535):
        raise UsageError(
            f"--address = {address!r}; allowed: auto, host:port or ray://host:port "
            "(port 1..65535), or nothing for a local Ray"
        )
    return address


def _reproduce(args: argparse.Namespace) -> int:
    from uav_iscc.experiments import reproduce, specs

    if args.seeds is not None:
        _in_range("--seeds", args.seeds, 1, MAX_SEEDS)
    _in_range("--workers", args.workers, 1, MAX_WORKERS)
    _in_range("--retries", args.retries, 0)
    _ray_address(args.address, args.backend)
    with _about("--figure", args.figure):
        figs = specs.select(args.figure)
    out_folder("--out", args.out, "reproduction")
    seeds = specs.BUDGETS[args.budget].seeds if args.seeds is None else args.seeds
    trials = specs.plan(figs, args.budget, seeds, args.preset)
    # The largest trial of each method (MUs x UAVs, then slots), on `workers` processes
    # per set of XLA flags (a local pool each); a remote cluster's memory is its own.
    largest: dict[str, Any] = {}
    for t in trials:
        p = t.env_params()
        size = (p.num_mus * p.num_uavs, p.episode_length)
        if t.method not in largest or size > largest[t.method][0]:
            largest[t.method] = (size, t, p)
    if not args.address:
        groups = len({t.xla_flags for t in trials}) if args.backend == "local" else 1
        episodes = max(t.eval_episodes for t in trials)
        for _, t, p in largest.values():
            _fits(p, t.train_config() if t.learned else None, episodes, args.workers * groups)
    failed = reproduce(
        args.figure, args.budget, args.seeds, args.backend, args.address, args.out,
        args.workers, args.retries, args.preset,
    )  # fmt: skip
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    from uav_iscc import evaluation
    from uav_iscc.algos import ALGOS, heuristics
    from uav_iscc.experiments import runner, specs

    algos_help = f"trainer: {', '.join(ALGOS)}"
    preset_help = f"training preset: {', '.join(presets.NAMES)} (docs/learning.md)"
    scenario_help = f"network: {', '.join(scenarios.names())} (docs/model.md)"
    seed_range = f"(an integer in 0..{SEED_MAX})"
    episodes_help = f"evaluation episodes (an integer in 1..{evaluation.MAX_EPISODES})"
    p = argparse.ArgumentParser(prog="uav-iscc", description=__doc__.split("\n")[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = p.add_subparsers(dest="cmd", required=True)

    d = sub.add_parser(
        "demo",
        help="the main job: a short training run, curves, evaluation (overrides as for train)",
    )
    d.add_argument("--algo", default="atb-mappo", choices=ALGOS, help=algos_help)
    d.add_argument("--preset", default="tuned", choices=presets.NAMES, help=preset_help)
    d.add_argument("--scenario", default="default", choices=scenarios.names(), help=scenario_help)
    d.add_argument(
        "--steps", type=int, default=16_000, help="env steps of training (>= 1, < 2**31)"
    )
    d.add_argument("--episodes", type=int, default=4, help=episodes_help)
    d.add_argument("--seed", type=int, default=0, help=f"training seed {seed_range}")
    d.add_argument("--out", default="runs/demo", help="run directory to create (a folder)")
    d.add_argument("--quiet", action="store_true", help="no progress bar")

    t = sub.add_parser(
        "train",
        help="train a MAPPO variant or MADDPG (overrides: --env.X V, --design.X V, --train.X V)",
    )
    t.add_argument("--algo", default="atb-mappo", choices=ALGOS, help=algos_help)
    t.add_argument(
        "--preset", default="paper", choices=presets.NAMES,
        help="training preset: paper (Tables II-III as written) or tuned (docs/learning.md); "
        "--env.X / --design.X / --train.X apply on top",
    )  # fmt: skip
    t.add_argument("--scenario", default="default", choices=scenarios.names(), help=scenario_help)
    t.add_argument("--seed", type=int, default=0, help=f"training seed {seed_range}")
    t.add_argument(
        "--out", default=None, help="run directory to create, a folder (default runs/<algo>-...)"
    )
    t.add_argument(
        "--resume", default=None, metavar="RUN_DIR", help="continue the run in this folder exactly"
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
    e.add_argument("--episodes", type=int, default=5, help=episodes_help)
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

    c = sub.add_parser("curves", help="learning curves of runs: their mean, 95 %% interval band")
    c.add_argument("run_dir", nargs="+", help="run folders (their metrics.csv)")
    c.add_argument(
        "--out", default="runs/curves.png", help="image file to write (.png, .pdf, .svg, ...)"
    )
    c.add_argument("--smooth", type=int, default=1, help="moving average over N updates (>= 1)")
    c.add_argument("--title", default="", help="figure title (text; default none)")

    r = sub.add_parser(
        "reproduce", help="run the declared experiments (Sec. IV, the studies) and report"
    )
    r.add_argument(
        "--figure", default="all",
        help=f"all (Sec. IV), or ids among: {', '.join([*specs.FIGURES, *specs.STUDIES])} "
        "(comma-separated)",
    )  # fmt: skip
    r.add_argument(
        "--seeds", type=int, default=None,
        help=f"seeds per point (an integer in 1..{MAX_SEEDS}; default: the budget's)",
    )  # fmt: skip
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
    r.add_argument(
        "--workers",
        type=int,
        default=2,
        help=f"local processes / Ray CPUs (an integer in 1..{MAX_WORKERS})",
    )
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
    except (ValueError, OSError) as e:  # JSONDecodeError is a ValueError
        if debug:
            raise
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
