"""Two seeds on two cores: a process pool (one seed per process) against one vmapped call.

    python benchmarks/seed_parallelism.py [--algo atb-mappo] [--scenario default] [--updates 10]
                                          [--budget quick|paper] [--flags defaults|budget]

    python benchmarks/seed_parallelism.py --qr [--copies 16]

Each mode trains `--updates` updates of the `--budget`'s MAPPO trainer for seeds 0 and 1,
compile included, with an empty compilation cache, and prints the wall time: `quick`
(4 envs x 50 slots, 2 epochs, one minibatch) or `paper` (Table III: 10 envs x 200 slots,
5 epochs, 2 minibatches). `--flags budget` compiles with the XLA flags the reproduction
uses for that budget (`specs.Budget.xla_flags`: LLVM -O0 for quick), `defaults` with XLA's.
Each mode runs in subprocesses with a timeout.

`--qr` is the minimal reproduction of the hang that a vmapped `make_train` had before
`common.seedwise_init`: `--copies` independent batched (batch 2) QR factorisations in one
jitted function. On XLA:CPU (jax 0.10.2, 2 cores) 8 copies finish and 16 never return:
each batched LAPACK call waits on intra-op pool threads the others hold.
`--xla_cpu_multi_thread_eigen=false` does not help. Network init (orthogonal initialisers)
was where a vmapped training met it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time


def _config(algo: str, updates: int, budget: str):
    """The budget's trainer for `algo`, cut to `updates` updates."""
    import dataclasses

    from uav_iscc import algos
    from uav_iscc.experiments import specs

    cfg = algos.make_config(algo, **specs.BUDGETS[budget].train_overrides(algo))
    return dataclasses.replace(cfg, total_steps=cfg.num_envs * cfg.rollout_steps * updates)


def train_seeds(
    algo: str, scenario: str, updates: int, seeds: list[int], vmap: bool, budget: str = "quick"
) -> float:
    import jax

    from uav_iscc import algos, scenarios

    params = scenarios.get(scenario)
    train = algos.make_train(_config(algo, updates, budget), params)
    keys = jax.numpy.stack([jax.random.PRNGKey(s) for s in seeds])
    t0 = time.perf_counter()
    run = jax.jit(jax.vmap(train)) if vmap else (lambda ks: [jax.jit(train)(k) for k in ks])
    jax.block_until_ready(run(keys))
    return time.perf_counter() - t0


def qr_deadlock(copies: int) -> None:
    import jax
    import jax.numpy as jnp

    keys = jax.random.split(jax.random.PRNGKey(0), copies)

    def f(k):
        return sum(jnp.linalg.qr(jax.random.normal(kk + k, (2, 64, 64)))[0].sum() for kk in keys)

    print(float(jax.jit(f)(keys[0])), flush=True)


def _child_cmd(args: argparse.Namespace, seeds: list[int], vmap: bool) -> list[str]:
    """This script's command line training `seeds` in a subprocess (`train_seeds`)."""
    job = [args.algo, args.scenario, args.updates, seeds, vmap, args.budget]
    return [sys.executable, __file__, "--child", json.dumps(job)]


def _child(args: argparse.Namespace, seeds: list[int], vmap: bool, env: dict) -> float:
    res = subprocess.run(
        _child_cmd(args, seeds, vmap), env=env, capture_output=True, text=True,
        timeout=args.timeout,
    )  # fmt: skip
    return float(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--algo", default="atb-mappo")
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--updates", type=int, default=10)
    ap.add_argument("--budget", default="quick", choices=["quick", "paper"])
    ap.add_argument("--flags", default="defaults", choices=["defaults", "budget"])
    ap.add_argument("--timeout", type=int, default=600)
    ap.add_argument("--child", default="")
    ap.add_argument("--qr", action="store_true", help="run the batched-QR reproduction")
    ap.add_argument("--copies", type=int, default=16)
    args = ap.parse_args()
    if args.qr:
        here = os.path.dirname(__file__)
        code = f"import sys; sys.path.insert(0, {here!r}); import seed_parallelism as s; "
        cmd = [sys.executable, "-c", code + f"s.qr_deadlock({args.copies})"]
        try:
            subprocess.run(cmd, timeout=args.timeout, check=True)
            print(f"{args.copies} batched QRs: finished")
        except subprocess.TimeoutExpired:
            print(f"{args.copies} batched QRs: no result after {args.timeout} s (deadlock)")
        return
    if args.child:
        print(train_seeds(*json.loads(args.child)))
        return
    from uav_iscc import runtime
    from uav_iscc.experiments import specs

    flags = specs.BUDGETS[args.budget].xla_flags if args.flags == "budget" else ()
    one_thread = runtime.xla_flags_with((*runtime.WORKER_FLAGS, *flags))  # a reproduction worker
    results = {}
    for mode in ("pool", "vmap"):
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_COMPILATION_CACHE_DIR": cache}
            # The pool: two processes at once, one XLA thread each; vmap: XLA's threads.
            env["XLA_FLAGS"] = one_thread if mode == "pool" else runtime.xla_flags_with(flags)
            t0 = time.perf_counter()
            try:
                if mode == "pool":
                    procs = [
                        subprocess.Popen(
                            _child_cmd(args, [s], False), env=env, stdout=subprocess.PIPE,
                            text=True,
                        )
                        for s in (0, 1)
                    ]  # fmt: skip
                    for p in procs:
                        p.wait(timeout=args.timeout)
                else:
                    _child(args, [0, 1], True, env)
                results[mode] = time.perf_counter() - t0
            except subprocess.TimeoutExpired:
                results[mode] = float("inf")
        print(f"{mode}: {results[mode]:.1f} s for seeds 0 and 1", flush=True)
    print(
        json.dumps(
            {**results, "budget": args.budget, "flags": list(flags), "cores": os.cpu_count()}
        )
    )


if __name__ == "__main__":
    main()
