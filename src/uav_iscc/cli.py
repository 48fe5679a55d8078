"""The `uav-iscc` command line: demo, train, evaluate."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from uav_iscc import scenarios

EVAL_COLUMNS = [
    "weighted_energy_per_slot",
    "mu_energy_per_slot_J",
    "uav_energy_per_slot_J",
    "latency_violation_pct",
    "radar_violation_pct",
    "collisions",
    "boundary_exits",
    "total_radar_rate_bps",
    "gap_to_oracle_pct",
]


def parse_overrides(extra: list[str]) -> tuple[dict[str, str], dict[str, str]]:
    """`--env.num_mus 30 --train.total_steps 1e5` -> ({'num_mus': '30'}, {'total_steps': ...})."""
    env_o: dict[str, str] = {}
    train_o: dict[str, str] = {}
    it = iter(extra)
    for tok in it:
        name, _, value = tok.partition("=")
        if not value:
            value = next(it, None)
            if value is None:
                raise SystemExit(f"override {tok} needs a value")
        if name.startswith("--env."):
            env_o[name[6:]] = value
        elif name.startswith("--train."):
            train_o[name[8:]] = value
        else:
            raise SystemExit(
                f"unknown argument {tok!r}; overrides look like --env.X V or --train.X V"
            )
    return env_o, train_o


def _cast(cls: Any, overrides: dict[str, str]) -> dict[str, Any]:
    """Cast override strings to the dataclass fields' types."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    out: dict[str, Any] = {}
    for k, v in overrides.items():
        if k not in fields:
            raise SystemExit(f"unknown field {k!r} of {cls.__name__}; allowed: {', '.join(fields)}")
        default = fields[k].default
        if isinstance(default, bool):
            out[k] = v.lower() in ("1", "true", "yes")
        elif isinstance(default, int):
            out[k] = int(float(v))
        elif isinstance(default, float):
            out[k] = float(v)
        elif isinstance(default, tuple):
            out[k] = tuple(int(x) for x in v.split(","))
        else:
            out[k] = v
    return out


def _demo(args: argparse.Namespace) -> int:
    """The main job: a short ATB-MAPPO training run, its curves, and an evaluation."""
    from uav_iscc import algos, plots, training

    params = scenarios.get(args.scenario)
    cfg = algos.make_config(args.algo, total_steps=args.steps)
    run_dir = Path(args.out)
    print(
        f"demo: {cfg.algo} on {args.scenario} (M={params.num_uavs}, K={params.num_mus}) for "
        f"{cfg.num_updates} updates x {cfg.num_envs * cfg.rollout_steps} env steps -> {run_dir}"
    )
    t0 = time.perf_counter()
    training.train_run(cfg, params, run_dir, args.seed, args.scenario, progress=not args.quiet)
    print(f"trained in {time.perf_counter() - t0:.1f} s (compile included)")
    png = plots.learning_curves(
        run_dir / "metrics.csv",
        run_dir / "learning_curves.png",
        f"{cfg.algo} on {args.scenario}, seed {args.seed}",
    )
    print(f"wrote {png}")
    eval_args = argparse.Namespace(
        run_dir=[str(run_dir)],
        policy=["greedy", "random"],
        scenario=args.scenario,
        episodes=args.episodes,
        seed=1000,
        out=str(run_dir),
        oracle_every=40,
    )
    return _evaluate(eval_args)


def _train(args: argparse.Namespace, extra: list[str]) -> int:
    from uav_iscc import algos, training

    if args.resume:
        if extra:
            raise SystemExit(
                f"--resume takes the configuration from {Path(args.resume) / 'config.json'}; "
                f"drop the overrides ({' '.join(extra)}) or edit that file"
            )
        cfg, params, seed, scenario = training.read_config(Path(args.resume))
        run_dir = Path(args.resume)
    else:
        env_o, train_o = parse_overrides(extra)
        params = scenarios.get(args.scenario, **_cast(type(scenarios.get(args.scenario)), env_o))
        cls = algos.config_class(args.algo)
        cfg = algos.make_config(args.algo, **_cast(cls, train_o))
        seed, scenario = args.seed, args.scenario
        run_dir = Path(
            args.out or f"runs/{args.algo}-{scenario}-s{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
        )
    print(
        f"training {cfg.algo} on {scenario} (M={params.num_uavs}, K={params.num_mus}), seed "
        f"{seed}: {cfg.num_updates} updates x {cfg.num_envs * cfg.rollout_steps} env steps "
        f"-> {run_dir}"
    )
    t0 = time.perf_counter()
    try:
        training.train_run(
            cfg,
            params,
            run_dir,
            seed,
            scenario,
            resume=bool(args.resume),
            checkpoint_every=args.checkpoint_every,
            progress=not args.quiet,
        )
    except KeyboardInterrupt:
        return 130
    print(f"done in {time.perf_counter() - t0:.1f} s: {run_dir}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    """One table: every trained run's deterministic policy (row `<algo>:<run dir name>`) and
    every named heuristic, on the same seeded episodes."""
    from uav_iscc import algos, evaluation, plots, training
    from uav_iscc.algos import heuristics, oracle

    rows: dict[str, dict[str, float]] = {}
    policies: dict[str, Any] = {}  # name -> (Policy, params) for the gap to the oracle
    run_dirs = [Path(d) for d in (args.run_dir or [])]
    params = None
    for run_dir in run_dirs:
        cfg, prm, _, scenario, runner = _load(training, run_dir)
        if params is None:
            params = prm
        elif prm != params:
            raise SystemExit(
                f"{run_dir} was trained on other environment params than {run_dirs[0]}; "
                "evaluate them separately"
            )
        # One compilation per trainer config, shared by every checkpoint of that config.
        name = f"{cfg.algo}:{run_dir.name}"
        rows[name], traj = evaluation.evaluate_learned(
            cfg, params, runner.params, args.episodes, args.seed
        )
        policies[name] = (algos.greedy_policy(cfg, params, runner.params), params)
        if getattr(args, "stochastic", False):  # the sampled policy beside the mean
            rows[f"{name}:sampled"], _ = evaluation.evaluate_learned(
                cfg, params, runner.params, args.episodes, args.seed, stochastic=True
            )
            policies[f"{name}:sampled"] = (
                algos.sampling_policy(cfg, params, runner.params),
                params,
            )
        plots.trajectory_plot(
            traj,
            params,
            run_dir / "eval_trajectory.png",
            f"{scenario}: {cfg.algo} (deterministic), seed {args.seed}",
        )
    if params is None:
        params = scenarios.get(args.scenario)
    out = run_dirs[0] if len(run_dirs) == 1 else Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = args.policy
    if names is None:
        names = ["greedy", "random"] if run_dirs else ["greedy"]
    if "all" in names:
        names = [*[n for n in names if n != "all"], *heuristics.POLICIES, "oracle"]
    for name in dict.fromkeys(names):
        if name == "oracle":  # host-side solver, slot by slot (docs/baselines.md)
            print(f"oracle: {args.episodes} episodes, about 0.1 s per slot ...", flush=True)
            rows[name], _ = oracle.evaluate(params, args.episodes, args.seed)
            rows[name]["gap_to_oracle_pct"] = 0.0
            continue
        # Accuracy maximisation runs its radar at full power (docs/baselines.md).
        prm = heuristics.policy_params(name, params)
        rows[name], _ = evaluation.evaluate(heuristics.get(name), prm, args.episodes, args.seed)
        policies[name] = (heuristics.get(name), prm)
    every = getattr(args, "oracle_every", 20)
    for name, (policy, prm) in policies.items():
        # Gap of each policy to the per-slot optimum of its own association and positions.
        gap = evaluation.oracle_gap(policy, prm, args.episodes, args.seed, every) if every else {}
        rows[name]["gap_to_oracle_pct"] = gap.get("gap_pct", float("nan"))
        rows[name]["gap_to_oracle_on_time_slots_pct"] = gap.get(
            "gap_pct_on_time_slots", float("nan")
        )
        rows[name]["oracle_objective_same_slots"] = gap.get("oracle_objective", float("nan"))
    if not rows:
        raise SystemExit("nothing to evaluate: give run directories and/or --policy names")
    print(f"{args.episodes} episodes, seed {args.seed}, M={params.num_uavs}, K={params.num_mus}")
    print(evaluation.format_table(rows, EVAL_COLUMNS))
    with open(out / "evaluation.csv", "w", newline="") as fh:
        cols = list(dict.fromkeys(c for r in rows.values() for c in r))
        w = csv.writer(fh)
        w.writerow(["policy", *cols])
        for name, r in rows.items():
            w.writerow([name, *[r.get(c, "") for c in cols]])
    (out / "evaluation.json").write_text(json.dumps(rows, indent=2))
    print(f"wrote {out / 'evaluation.csv'}")
    return 0


def _load(training: Any, run_dir: Path) -> tuple[Any, Any, int, str, Any]:
    if not (run_dir / "config.json").exists():
        raise SystemExit(f"{run_dir} is not a run directory (no config.json)")
    cfg, params, runner, seed, scenario = training.load_run(run_dir)
    return cfg, params, seed, scenario, runner


def build_parser() -> argparse.ArgumentParser:
    from uav_iscc.algos import ALGOS

    p = argparse.ArgumentParser(prog="uav-iscc", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="the main job: short training run, curves, evaluation")
    d.add_argument("--algo", default="atb-mappo", choices=ALGOS)
    d.add_argument("--scenario", default="default", choices=scenarios.names())
    d.add_argument("--steps", type=int, default=30_000, help="env steps of training")
    d.add_argument("--episodes", type=int, default=4, help="evaluation episodes")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="runs/demo")
    d.add_argument("--quiet", action="store_true")
    t = sub.add_parser(
        "train", help="train a MAPPO variant or MADDPG (overrides: --env.X V, --train.X V)"
    )
    t.add_argument("--algo", default="atb-mappo", choices=ALGOS)
    t.add_argument("--scenario", default="default", choices=scenarios.names())
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", default="")
    t.add_argument("--resume", default="", metavar="RUN_DIR")
    t.add_argument("--checkpoint-every", type=int, default=10)
    t.add_argument("--quiet", action="store_true")
    e = sub.add_parser("evaluate", help="evaluate trained runs and/or heuristic policies")
    e.add_argument("run_dir", nargs="*", default=[], help="run directories (checkpoints)")
    e.add_argument(
        "--policy",
        nargs="*",
        default=None,
        help="heuristic policy names, 'oracle', or 'all' for every one",
    )
    e.add_argument("--scenario", default="default", choices=scenarios.names())
    e.add_argument("--episodes", type=int, default=5)
    e.add_argument("--seed", type=int, default=1000)
    e.add_argument("--out", default="runs/evaluation", help="output dir (unless one run dir)")
    e.add_argument(
        "--stochastic",
        action="store_true",
        help="also evaluate each checkpoint's sampled policy (row <algo>:<run>:sampled)",
    )
    e.add_argument(
        "--oracle-every",
        type=int,
        default=20,
        help="solve the oracle at every N-th slot for each policy's gap column (0: off)",
    )
    _reproduce_parser(sub)
    return p


def _reproduce_parser(sub: Any) -> None:
    from uav_iscc.experiments import runner, specs

    r = sub.add_parser("reproduce", help="run the declared experiments of Sec. IV and report")
    r.add_argument("--figure", default="all", help=f"all, or ids among: {', '.join(specs.FIGURES)}")
    r.add_argument("--seeds", type=int, default=None, help="seeds per point (budget default)")
    r.add_argument("--budget", default="quick", choices=list(specs.BUDGETS))
    r.add_argument("--backend", default="local", choices=runner.BACKENDS)
    r.add_argument("--address", default="", help="Ray cluster address (default: local Ray)")
    r.add_argument("--workers", type=int, default=2, help="local processes / local Ray CPUs")
    r.add_argument("--retries", type=int, default=1, help="retries of a failed trial")
    r.add_argument("--out", default="runs/reproduce")


def _reproduce(args: argparse.Namespace) -> int:
    from uav_iscc.experiments import reproduce

    failed = reproduce(
        args.figure, args.budget, args.seeds, args.backend, args.address, args.out,
        args.workers, args.retries,
    )  # fmt: skip
    return 1 if failed else 0


def enable_compile_cache() -> None:
    """Persist XLA compilations across runs (UAV_ISCC_JAX_CACHE, default ~/.cache/uav-iscc/jax)."""
    import os

    import jax

    path = os.environ.get("UAV_ISCC_JAX_CACHE", str(Path.home() / ".cache" / "uav-iscc" / "jax"))
    if path and jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def main(argv: list[str] | None = None) -> int:
    args, extra = build_parser().parse_known_args(argv)
    enable_compile_cache()
    if args.cmd == "train":
        return _train(args, extra)
    if extra:
        raise SystemExit(f"unrecognized arguments: {' '.join(extra)}")
    return {"demo": _demo, "evaluate": _evaluate, "reproduce": _reproduce}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
