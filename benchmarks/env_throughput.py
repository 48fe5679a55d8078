"""Environment throughput: env steps/s against batch size, compile time and peak memory.

    python benchmarks/env_throughput.py [--scenarios default s4-fixed] [--batches 1 ... 4096]
        [--preset tuned] [--env late_credit=caused ...]

Each (scenario, batch) runs in a fresh subprocess so its compile time and peak RSS are
its own. A measurement is `steps` auto-reset slots under `lax.scan` over a batch of
environments with fixed random actions (policy cost excluded), repeated `--repeats`
times; the median is reported. The "floor" is the cost of drawing only the step's
Gaussian fading at this machine's measured normals/s.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

from uav_iscc import mdp, presets


def _field(arg: str) -> tuple[str, object]:
    """FIELD=VALUE -> (field, value), the value as JSON where it parses (numbers, true)."""
    key, _, value = arg.partition("=")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def normals_per_step(K: int, M: int, WR: int, WT: int) -> int:
    """Gaussian draws of one slot: serving-pair matrices, other pairs' vectors, mobility."""
    return 2 * K * WR * WT + 2 * K * (M - 1) * WR + 2 * K


def measure_one(
    scenario: str, batch: int, steps: int, repeats: int, overrides: dict | None = None
) -> dict:
    import jax
    import numpy as np

    from uav_iscc import env, scenarios

    p = scenarios.get(scenario, **(overrides or {}))
    _, state = env.batch_reset(jax.random.key(0), p, batch)
    acts = jax.vmap(mdp.random_actions, in_axes=(0, None))(
        jax.random.split(jax.random.key(1), batch), p
    )

    def rollout(key, state):
        def body(st, k):
            _, st, rew, _, _ = env.batch_step(k, st, acts, p)
            return st, rew.mu.sum() + rew.uav.sum()

        return jax.lax.scan(body, state, jax.random.split(key, steps))

    f = jax.jit(rollout)
    t0 = time.perf_counter()
    jax.block_until_ready(f(jax.random.key(2), state))
    compile_s = time.perf_counter() - t0
    times = []
    for r in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(jax.random.key(3 + r), state))
        times.append(time.perf_counter() - t0)
    run_s = float(np.median(times))
    return {
        "scenario": scenario,
        "batch": batch,
        "steps_per_s": batch * steps / run_s,
        "compile_s": compile_s - run_s,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "normals_per_step": normals_per_step(p.num_mus, p.num_uavs, p.uav_antennas, p.mu_antennas),
    }


def normals_rate(repeats: int = 7) -> float:
    """This machine's jax.random.normal throughput (float32, threefry), normals/s."""
    import jax
    import numpy as np

    n = 1 << 22
    f = jax.jit(lambda k: jax.random.normal(k, (n,)).sum())
    jax.block_until_ready(f(jax.random.key(0)))
    ts = []
    for r in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(f(jax.random.key(r)))
        ts.append(time.perf_counter() - t0)
    return n / float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenarios", nargs="+", default=["default", "s4-fixed"])
    ap.add_argument("--batches", nargs="+", type=int, default=[1, 16, 64, 256, 1024, 4096])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default="")
    ap.add_argument("--preset", default="paper", help="the preset's env fields (presets.py)")
    ap.add_argument("--env", nargs="*", default=[], metavar="FIELD=VALUE", help="more overrides")
    ap.add_argument("--one", nargs=2, metavar=("SCENARIO", "BATCH"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    overrides = {**presets.design_overrides(args.preset), **dict(_field(a) for a in args.env)}
    if args.one:
        res = measure_one(args.one[0], int(args.one[1]), args.steps, args.repeats, overrides)
        print(json.dumps(res))
        return
    rate = normals_rate()
    rows = []
    for sc in args.scenarios:
        for b in args.batches:
            out = subprocess.run(
                [
                    sys.executable,
                    __file__,
                    "--one",
                    sc,
                    str(b),
                    "--steps",
                    str(args.steps),
                    "--repeats",
                    str(args.repeats),
                    "--preset",
                    args.preset,
                    "--env",
                    *args.env,
                ],
                capture_output=True,
                text=True,
                check=True,
            )
            row = json.loads(out.stdout.strip().splitlines()[-1])
            row["floor_steps_per_s"] = rate / row["normals_per_step"]
            row["ratio_to_floor"] = row["steps_per_s"] / row["floor_steps_per_s"]
            rows.append(row)
            print(
                f"{sc:10s} batch {b:5d}: {row['steps_per_s']:9.0f} steps/s  "
                f"compile {row['compile_s']:5.1f} s  peak {row['peak_rss_mb']:6.0f} MB  "
                f"floor {row['floor_steps_per_s']:7.0f}  ratio {row['ratio_to_floor']:.2f}",
                flush=True,
            )
    meta = {
        "overrides": overrides,
        "cores": os.cpu_count(),
        "machine": platform.machine(),
        "python": platform.python_version(),
        "normals_per_s": rate,
        "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
    }
    print(json.dumps(meta))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
