"""Training benchmarks: throughput, wall time of the paper's budget, and learning quality.

    python benchmarks/train_benchmark.py speed   [--scenarios default s4-fixed] [--algo maddpg]
    python benchmarks/train_benchmark.py budget  [--algo atb-mappo]
    python benchmarks/train_benchmark.py quality [--seeds 3] [--algos ...] [--out DIR]
    python benchmarks/train_benchmark.py flops   [--scenarios default] [--updates 4]

speed:   env steps/s with PPO updates included (median over updates after the first), for
         each --num-envs and the --preset's trainer and environment;
         for --algo maddpg, with its gradient steps included (warmup_steps = 0, so every
         timed update does its rollout_steps / train_every gradient steps).
budget:  wall time of Table III's budget (300 episodes x 200 slots) on `default`,
         compile included, through the jitted `make_train` (one call).
quality: each algorithm trained on `default` for --total-steps over S seeds (vmapped in one
         call); reports the final training objective and violation rates, then evaluates
         the deterministic policy of each seed on the same seeded episodes beside the
         greedy and random heuristics. Curves go to OUT/curves.csv.
flops:   where a paper update's time goes: the jitted update and its rollout alone
         (median of --updates calls after the first), the update's FLOPs (XLA's cost
         analysis counts a loop body once, so it is scaled by epochs x minibatches, the
         epoch loop's bodies), and this CPU's float32 rate on a large matmul and on a
         network-shaped one (30,000 rows through 64 -> 128 -> 64, forward and backward).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import jax
import numpy as np

from uav_iscc import algos, evaluation, scenarios
from uav_iscc.algos import heuristics, mappo, mappo_config


def speed(args: argparse.Namespace) -> None:
    from uav_iscc import presets

    for sc, n_envs in ((sc, n) for sc in args.scenarios for n in args.num_envs):
        p = scenarios.get(sc, **presets.design_overrides(args.preset))
        extra = {"warmup_steps": 0} if args.algo == "maddpg" else {}
        over = {**presets.train_overrides(args.preset, args.algo), **extra}
        over.update(num_envs=n_envs, total_steps=10**9)
        cfg = algos.make_config(args.algo, **over)
        tr = algos.make_trainer(cfg, p)
        runner = jax.jit(tr.init)(jax.random.PRNGKey(0))
        upd = jax.jit(tr.update)
        t0 = time.perf_counter()
        runner, m = upd(runner)
        jax.block_until_ready(m)
        first = time.perf_counter() - t0
        ts = []
        for _ in range(args.updates):
            t0 = time.perf_counter()
            runner, m = upd(runner)
            jax.block_until_ready(m)
            ts.append(time.perf_counter() - t0)
        steps = cfg.num_envs * cfg.rollout_steps
        print(
            json.dumps(
                {
                    "scenario": sc,
                    "preset": args.preset,
                    "algo": args.algo,
                    "num_envs": cfg.num_envs,
                    "steps_per_update": steps,
                    "gradient_steps_per_update": getattr(cfg, "gradient_steps", None),
                    "compile_plus_first_s": first,
                    "median_update_s": float(np.median(ts)),
                    "train_steps_per_s": steps / float(np.median(ts)),
                }
            ),
            flush=True,
        )


def budget(args: argparse.Namespace) -> None:
    p = scenarios.get("default")
    cfg = algos.make_config(args.algo, num_envs=args.num_envs[0])
    t0 = time.perf_counter()
    train = jax.jit(algos.make_train(cfg, p))
    _, metrics = train(jax.random.PRNGKey(0))
    jax.block_until_ready(metrics)
    wall = time.perf_counter() - t0
    print(
        json.dumps(
            {
                "algo": args.algo,
                "num_envs": cfg.num_envs,
                "updates": cfg.num_updates,
                "env_steps": cfg.num_updates * cfg.num_envs * cfg.rollout_steps,
                "wall_s_including_compile": wall,
                "final_reward_mu": float(metrics["charts/reward_mu"][-1]),
                "final_reward_uav": float(metrics["charts/reward_uav"][-1]),
            }
        ),
        flush=True,
    )


def quality(args: argparse.Namespace) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    p = scenarios.get("default")
    rows, curves = {}, []
    for algo in args.algos:
        cfg = algos.make_config(algo, num_envs=args.num_envs[0], total_steps=args.total_steps)
        t0 = time.perf_counter()
        train = jax.jit(jax.vmap(algos.make_train(cfg, p)))
        runners, metrics = train(jax.random.split(jax.random.PRNGKey(args.seed), args.seeds))
        jax.block_until_ready(metrics)
        wall = time.perf_counter() - t0
        m = {k: np.asarray(v) for k, v in metrics.items()}  # [S, U]
        for s in range(args.seeds):
            for u in range(cfg.num_updates):
                curves.append(
                    {
                        "algo": algo,
                        "seed": s,
                        "update": u + 1,
                        "env_steps": (u + 1) * cfg.num_envs * cfg.rollout_steps,
                        **{k: float(v[s, u]) for k, v in m.items()},
                    }
                )
        evals = []
        for s in range(args.seeds):
            w = jax.tree_util.tree_map(lambda x, s=s: x[s], runners.weights)
            evals.append(evaluation.evaluate_learned(cfg, p, w, args.eval_episodes, "test")[0])
        keys = evals[0].keys()
        rows[algo] = {
            "train_wall_s": wall,
            **{f"{k}_mean": float(np.mean([e[k] for e in evals])) for k in keys},
            **{f"{k}_std": float(np.std([e[k] for e in evals])) for k in keys},
            "train_final_objective_mean": float(m["env/objective"][:, -1].mean()),
            "train_final_reward_mu_mean": float(m["charts/reward_mu"][:, -1].mean()),
            "train_final_reward_uav_mean": float(m["charts/reward_uav"][:, -1].mean()),
        }
        print(algo, json.dumps(rows[algo]), flush=True)
    for name in ("greedy", "random"):
        e = evaluation.evaluate(heuristics.get(name), p, args.eval_episodes, "test")[0]
        rows[name] = {f"{k}_mean": v for k, v in e.items()}
        print(name, json.dumps(rows[name]), flush=True)
    (out / "quality.json").write_text(json.dumps(rows, indent=2))
    import csv

    with open(out / "curves.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(curves[0]))
        w.writeheader()
        w.writerows(curves)
    print(f"wrote {out}/quality.json and curves.csv; cores={os.cpu_count()}")


def flops(args: argparse.Namespace) -> None:
    import jax.numpy as jnp

    from uav_iscc import presets

    k = jax.random.PRNGKey(0)
    a = jax.random.normal(k, (2048, 2048))
    t = evaluation.median_wall_s(jax.jit(lambda x, y: x @ y), a, a, reps=5)
    print(f"matmul 2048^2 float32: {2 * 2048**3 / t / 1e9:.1f} GFLOP/s")
    x, w1, w2 = (
        jax.random.normal(kk, s)
        for kk, s in zip(jax.random.split(k, 3), ((30_000, 64), (64, 128), (128, 64)), strict=True)
    )
    grad = jax.jit(jax.grad(lambda u, v, x: jnp.sum((jax.nn.relu(x @ u) @ v) ** 2), argnums=(0, 1)))
    t = evaluation.median_wall_s(grad, w1, w2, x, reps=5)
    mlp = evaluation.xla_flops(grad.lower(w1, w2, x).compile())  # no loop: XLA's count is the whole
    print(f"MLP 30000 x 64->128->64, fwd+bwd: {mlp / t / 1e9:.1f} GFLOP/s")
    for sc in args.scenarios:
        p = scenarios.get(sc, **presets.design_overrides(args.preset))
        cfg = mappo.MAPPOConfig(**presets.train_overrides(args.preset, args.algo), algo=args.algo)
        tr = mappo.make_trainer(cfg, p)
        runner = jax.jit(tr.init)(jax.random.PRNGKey(args.seed))
        update = jax.jit(tr.update)
        bodies = cfg.epochs * cfg.num_minibatches
        gflop = evaluation.xla_flops(update.lower(runner).compile()) * bodies / 1e9
        t_up = evaluation.median_wall_s(update, runner, reps=args.updates)
        t_ro = evaluation.median_wall_s(jax.jit(tr.rollout), runner, reps=args.updates)
        print(
            f"{sc} ({args.preset}, {args.algo}): update {t_up:.3f} s, rollout {t_ro:.3f} s, "
            f"about {gflop:.0f} GFLOP per update ({bodies} epoch-loop bodies), "
            f"{gflop / (t_up - t_ro):.1f} GFLOP/s in the epochs"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("mode", choices=["speed", "budget", "quality", "flops"])
    ap.add_argument("--algo", default="atb-mappo", choices=algos.ALGOS)
    ap.add_argument("--algos", nargs="+", default=list(mappo_config.ALGOS), choices=algos.ALGOS)
    ap.add_argument("--scenarios", nargs="+", default=["default", "s4-fixed"])
    ap.add_argument("--num-envs", type=int, nargs="+", default=[10])
    ap.add_argument("--preset", default="paper", choices=["paper", "tuned"])
    ap.add_argument("--updates", type=int, default=5)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--total-steps", type=int, default=60_000)
    ap.add_argument("--eval-episodes", type=int, default=4)
    ap.add_argument("--out", default="runs/bench_quality")
    args = ap.parse_args()
    modes = {"speed": speed, "budget": budget, "quality": quality, "flops": flops}
    modes[args.mode](args)


if __name__ == "__main__":
    main()
