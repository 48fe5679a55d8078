"""Two seeds on two cores: a process pool (one seed per process) against one vmapped call.

    python benchmarks/seed_parallelism.py [--algo atb-mappo] [--scenario default] [--updates 10]

    python benchmarks/seed_parallelism.py --qr [--copies 16]

Each mode trains `--updates` updates of the `quick` budget's MAPPO shape (4 envs x 50 slots,
2 epochs) for seeds 0 and 1, compile included, with an empty compilation cache, and prints
the wall time. Each mode runs in subprocesses with a timeout.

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


def _config(algo: str, updates: int):
    from uav_iscc import algos

    return algos.make_config(
        algo,
        num_envs=4,
        rollout_steps=50,
        epochs=2,
        num_minibatches=1,
        total_steps=4 * 50 * updates,
    )


def train_seeds(algo: str, scenario: str, updates: int, seeds: list[int], vmap: bool) -> float:
    import jax

    from uav_iscc import algos, scenarios

    params = scenarios.get(scenario)
    train = algos.make_train(_config(algo, updates), params)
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


def _child(args: argparse.Namespace, seeds: list[int], vmap: bool, env: dict) -> float:
    cmd = [sys.executable, __file__, "--child", json.dumps([args.algo, args.scenario,
           args.updates, seeds, vmap])]  # fmt: skip
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=args.timeout)
    return float(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--algo", default="atb-mappo")
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--updates", type=int, default=10)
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
        algo, scenario, updates, seeds, vmap = json.loads(args.child)
        print(train_seeds(algo, scenario, updates, seeds, vmap))
        return
    from uav_iscc import runtime

    one_thread = " ".join(runtime.WORKER_FLAGS)  # as a reproduction worker
    results = {}
    for mode in ("pool", "vmap"):
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "JAX_PLATFORMS": "cpu", "JAX_COMPILATION_CACHE_DIR": cache}
            t0 = time.perf_counter()
            try:
                if mode == "pool":  # two processes at once, one XLA thread each
                    env["XLA_FLAGS"] = one_thread
                    cmd = [sys.executable, __file__, "--algo", args.algo, "--scenario",
                           args.scenario, "--updates", str(args.updates)]  # fmt: skip
                    procs = [
                        subprocess.Popen(
                            [*cmd, "--child", json.dumps([args.algo, args.scenario,
                                                          args.updates, [s], False])],
                            env=env, stdout=subprocess.PIPE, text=True,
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
    print(json.dumps(results))


if __name__ == "__main__":
    main()
