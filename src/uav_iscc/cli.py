"""The `uav-iscc` command line."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from uav_iscc import scenarios


def _demo(args: argparse.Namespace) -> int:
    import jax

    from uav_iscc import evaluation, plots
    from uav_iscc.algos import heuristics

    params = scenarios.get(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    run = jax.jit(evaluation.run_episode, static_argnums=2)
    infos, traj = run(jax.random.key(args.seed), params, heuristics.get(args.policy))
    summary = evaluation.summarize(infos, params)
    elapsed = time.perf_counter() - t0
    print(
        f"scenario {args.scenario} (M={params.num_uavs}, K={params.num_mus}), "
        f"policy {args.policy}, seed {args.seed}, {params.episode_length} slots, {elapsed:.1f} s"
    )
    width = max(map(len, summary))
    for k, v in summary.items():
        print(f"  {k:<{width}}  {v:.4g}" if isinstance(v, float) else f"  {k:<{width}}  {v}")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    png = plots.trajectory_plot(
        traj,
        params,
        out / "trajectory.png",
        f"{args.scenario}: {args.policy} policy, seed {args.seed}",
    )
    print(f"wrote {out / 'summary.json'} and {png}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uav-iscc", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="one episode under a heuristic policy: summary and plot")
    d.add_argument("--scenario", default="default", choices=scenarios.names())
    d.add_argument("--policy", default="greedy")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--out", default="runs/demo")
    d.set_defaults(func=_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
