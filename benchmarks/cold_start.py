"""Cold start: seconds from process start to the first finished training update.

    python benchmarks/cold_start.py [--algos atb-mappo maddpg] [--preset paper] [--repeats 3]

Each measurement is a fresh Python process that does what `uav-iscc train` does (import,
config, `training.jitted_trainer`, init, updates) and reports, from its own start:
`import` (uav_iscc and JAX imported), `init` (the runner state exists: init compiled and
run), `first_update` (the first update finished: its compile included) and the wall
time of the second update (no compile). "cold" uses an empty persistent compilation
cache (a fresh directory per repeat), "warm" reuses the cache a cold run filled. The
median over `--repeats` is printed as a Markdown row.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

T0 = time.perf_counter()


def child(algo: str, preset: str, scenario: str) -> dict:
    import jax

    from uav_iscc import algos, presets, runtime, scenarios, training

    runtime.enable_compile_cache()
    t_import = time.perf_counter() - T0
    params = scenarios.get(scenario, **presets.design_overrides(preset))
    cfg = algos.make_config(algo, **presets.train_overrides(preset, algo))
    init, update = training.jitted_trainer(cfg)
    runner = jax.block_until_ready(init(jax.random.PRNGKey(0), params))
    t_init = time.perf_counter() - T0
    runner, _ = jax.block_until_ready(update(runner, params))
    t_first = time.perf_counter() - T0
    t = time.perf_counter()
    jax.block_until_ready(update(runner, params))
    return {
        "import": t_import,
        "init": t_init,
        "first_update": t_first,
        "second_update_s": time.perf_counter() - t,
    }


def run_child(algo: str, preset: str, scenario: str, cache: str) -> dict:
    env = {**os.environ, "UAV_ISCC_JAX_CACHE": cache}
    cmd = [sys.executable, __file__, "--child", json.dumps([algo, preset, scenario])]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--algos", nargs="+", default=["atb-mappo", "maddpg"])
    ap.add_argument("--preset", default="paper", choices=["paper", "tuned"])
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--child", default="")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(*json.loads(args.child))))
        return
    print(f"cores: {os.cpu_count()}; preset {args.preset}; scenario {args.scenario}")
    print("| algo | cache | import (s) | init done (s) | first update done (s) | next update (s) |")
    print("|---|---|---:|---:|---:|---:|")
    for algo in args.algos:
        cold, warm = [], []
        for _ in range(args.repeats):
            with tempfile.TemporaryDirectory() as cache:
                cold.append(run_child(algo, args.preset, args.scenario, cache))
                warm.append(run_child(algo, args.preset, args.scenario, cache))
        for name, rs in (("cold", cold), ("warm", warm)):
            med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
            print(
                f"| {algo} | {name} | {med['import']:.1f} | {med['init']:.1f} | "
                f"{med['first_update']:.1f} | {med['second_update_s']:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
