"""Oracle (optimisation reference): time per slot and the heuristics' gap to it.

    .venv/bin/python benchmarks/oracle_benchmark.py [--episodes 2] [--every 10] [--seed 1000]

For each scheme, `evaluation.oracle_gap` on `default` (the scheme's own association,
positions and fading in every `every`-th slot), and the oracle's solve time per slot on
`default` and `tiny` (median over the visited slots; it includes the two jitted
`slot.slot_metrics` calls of `solve_slot`).
"""

from __future__ import annotations

import argparse
import json
import os
import time

from uav_iscc import evaluation, scenarios
from uav_iscc.algos import heuristics


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=2)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--split", default="validation", choices=("validation", "test"))
    ap.add_argument("--schemes", default="energy-min,greedy,nearest-offload")
    args = ap.parse_args()
    print(f"cores: {os.cpu_count()}")
    rows = {}
    for scen in ("default", "tiny"):
        for name in args.schemes.split(","):
            if scen == "tiny" and name != "energy-min":
                continue
            params = heuristics.policy_params(name, scenarios.get(scen))
            t0 = time.perf_counter()
            every = args.every if scen == "default" else 1
            record = evaluation.episodes(heuristics.get(name), params, args.episodes, args.split)
            g = evaluation.oracle_gap(record, params, every=every)
            g["wall_s"] = time.perf_counter() - t0
            rows[f"{scen}/{name}"] = g
            print(scen, name, json.dumps(g), flush=True)


if __name__ == "__main__":
    main()
