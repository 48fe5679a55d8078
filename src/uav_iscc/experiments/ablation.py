"""The ablation of docs/learning.md: from the `paper` preset to `tuned`, one change at a time.

    python -m uav_iscc.experiments.ablation --seeds 3 --steps 160000 --out runs/ablation
    python -m uav_iscc.experiments.ablation --rows ranking --seeds 3 --out runs/ranking

Each row is the previous one plus one group of the `tuned` preset's fields
(`presets.TUNED_ENV`, `presets.TUNED_MAPPO`). Every row trains `--seeds` seeds of
ATB-MAPPO on `default` for the same number of env steps and evaluates each seed's
deterministic policy on the validation episodes (`seeds`: the set for design choices).
`--rows ranking` trains ATB-, Beta-, Pure-MAPPO and MADDPG under `tuned` instead, each
at its own preset's budget (MAPPO's 48,000 env steps, MADDPG's default 60,000; `--steps`
sets the ablation rows' budget only). A run
that is already finished is reused (its checkpoint), so an interrupted ablation resumes.
Writes `ablation.csv` (one row per run), `ablation.md` (mean +- std per row) and
`curves.png` into `--out`.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from uav_iscc import presets, scenarios
from uav_iscc.algos.kickstart import KICKSTART

EVAL_SPLIT = "validation"  # the ablation is a design tool: it never looks at the test set
EVAL_EPISODES = 10

# Trainer fields of `tuned` that have a row of their own below.
_OWN_ROWS = (
    "arch", "uav_motion", "assoc", "deterministic", "compress", "compress_head", "constraints",
    *KICKSTART,
)  # fmt: skip
# (name, EnvParams overrides, trainer overrides): cumulative, in this order.
STEPS: tuple[tuple[str, dict[str, Any], dict[str, Any]], ...] = (
    ("paper", {}, {}),
    ("+ tuned reward", {"reward": "tuned"}, {}),
    ("+ least-energy CPU shares", {"cpu_shares": "least_energy"}, {}),
    ("+ relative geometry and load", {"obs_relative": True, "obs_load": True}, {}),
    ("+ structured actors", {}, {"arch": "structured"}),
    ("+ velocity command", {}, {"uav_motion": "velocity"}),
    ("+ sequential association", {}, {"assoc": "sequential"}),
    (
        "+ trainer settings",
        {},
        {k: v for k, v in presets.TUNED_MAPPO.items() if k not in _OWN_ROWS},
    ),
    ("+ mode as the deterministic action", {}, {"deterministic": "mode"}),
    (
        "+ kickstart from energy-min",
        {},
        {k: presets.TUNED_MAPPO[k] for k in KICKSTART if k in presets.TUNED_MAPPO}
        | {"bc_steps": 0},
    ),
    ("+ no compression action", {}, {"compress": False}),
    ("+ the other late MUs in the MU reward", {"late_peer_weight": 1.0}, {}),
    ("+ expected upload time in the MU observations", {"obs_uplink": True}, {}),
    ("+ c_T = 2 J per late task", {"penalty_latency_j": 2.0}, {}),
    ("+ the median as the deterministic action", {}, {"deterministic": "median"}),
    ("+ compression on energy-min's levels", {}, {"compress": True, "compress_head": "levels"}),
    ("+ the uplink part from the UAVs' broadcasts", {"obs_uplink_source": "broadcast"}, {}),
    ("+ constraints by multipliers", {}, {"constraints": "lagrangian"}),
    (
        "+ the kickstart weight falling to 0 over training (= tuned)",
        {},
        {"bc_steps": presets.TUNED_MAPPO["bc_steps"]},
    ),
)
RANKING = ("atb-mappo", "beta-mappo", "pure-mappo", "maddpg")
METRICS = (
    "weighted_energy_per_slot",
    "latency_violation_pct",
    "radar_violation_pct",
    "mu_reward_per_slot",
    "uav_reward_per_slot",
)


def variants(rows: str) -> list[tuple[str, str, dict[str, Any], dict[str, Any]]]:
    """(name, algo, env overrides, train overrides) of every row."""
    if rows == "ranking":
        out = []
        for algo in RANKING:
            out.append((algo, algo, presets.env_overrides("tuned"),
                        presets.train_overrides("tuned", algo)))  # fmt: skip
        return out
    env: dict[str, Any] = {}
    train: dict[str, Any] = {}
    out = []
    for name, e, t in STEPS:
        env, train = {**env, **e}, {**train, **t}
        out.append((name, "atb-mappo", dict(env), dict(train)))
    return out


EVAL_CACHE = "ablation-eval.json"
# Trainer fields that change only the evaluation: training never reads them, so the trained
# weights are the same bit for bit (docs/learning.md: rows 7 and 8; the preset's seed 0
# under the mode and under the median). A run directory trained under another value of
# them is reused and evaluated under the row's.
EVAL_ONLY = ("deterministic",)


def _training_config(cfg: Any) -> Any:
    """`cfg` with its evaluation-only fields at their defaults."""
    fields = {f.name: f.default for f in dataclasses.fields(cfg) if f.name in EVAL_ONLY}
    return dataclasses.replace(cfg, **fields)


def _evaluation(cfg: Any, params: Any, run_dir: Path, update: int) -> dict[str, float]:
    """The held-out metrics of a finished run whose checkpoint is at `update`, cached in
    `run_dir/EVAL_CACHE` (keyed by the episode set, the episode count, the update and
    the deterministic point), so that a resumed or re-collected ablation neither loads nor
    evaluates a run twice."""
    from uav_iscc import evaluation, training

    point = getattr(cfg, "deterministic", None)
    key = {"split": EVAL_SPLIT, "episodes": EVAL_EPISODES, "update": update, "deterministic": point}
    path = run_dir / EVAL_CACHE
    if path.is_file():
        doc = json.loads(path.read_text())
        if doc.get("key") == key:
            return doc["metrics"]
    _, _, runner, _, _ = training.load_run(run_dir)
    summary, _ = evaluation.evaluate_learned(cfg, params, runner.weights, EVAL_EPISODES, EVAL_SPLIT)
    metrics = {k: float(summary[k]) for k in METRICS}
    training.atomic_write(path, json.dumps({"key": key, "metrics": metrics}).encode())
    return metrics


def _check_reused(run_dir: Path, cfg: Any, params: Any, seed: int) -> None:
    """A run directory found in place must be the row's training configuration and seed,
    not a stale one (the evaluation-only fields, `EVAL_ONLY`, may differ)."""
    from uav_iscc import training

    got_cfg, got_params, got_seed, _ = training.read_config(run_dir)
    same = _training_config(got_cfg) == _training_config(cfg)
    if not same or got_params != params or got_seed != seed:
        raise ValueError(
            f"{run_dir} holds a run of another configuration or seed than its row; move it away "
            "or use another --out"
        )


def run(
    rows: str,
    seeds: int,
    steps: int,
    out: Path,
    scenario: str = "default",
    only: tuple[int, ...] | None = None,
) -> list[dict]:
    """Train (or reuse) and evaluate every (row, seed); returns the result rows.

    `only`: the row indices to train and evaluate (default all); the files of `--out`
    (CSV, table, curves) are written only for a full run, which then reuses every
    finished run and cached evaluation.
    """
    from uav_iscc import algos, training

    table = variants(rows)
    if only is not None:
        bad = [i for i in only if not 0 <= i < len(table)]
        if bad:
            raise ValueError(f"--only {bad}: allowed row indices are 0..{len(table) - 1}")
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for i, (name, algo, env_o, train_o) in enumerate(table):
        if only is not None and i not in only:
            continue
        params = scenarios.get(scenario, **env_o)
        if rows == "ranking":  # the preset's budget, or the algorithm's default
            cfg = algos.make_config(algo, **train_o)
        else:
            train_o = {k: v for k, v in train_o.items() if k != "total_steps"}
            cfg = algos.make_config(algo, **train_o, total_steps=steps)
        for seed in range(seeds):
            run_dir = out / f"row{i}-{algo}-s{seed}"
            exists = (run_dir / training.CHECKPOINT).exists()
            if exists:
                _check_reused(run_dir, cfg, params, seed)
            update = training.check_checkpoint(run_dir) if exists else 0
            if update < cfg.num_updates:
                update = int(training.train_run(
                    cfg, params, run_dir, seed, scenario, resume=exists, progress=False,
                    preset=f"ablation:{name}",
                ).update)  # fmt: skip
            row = {"row": i, "name": name, "algo": algo, "seed": seed}
            row["env_steps"] = cfg.total_steps
            row.update(_evaluation(cfg, params, run_dir, update))
            row["run_dir"] = str(run_dir)
            results.append(row)
            print(json.dumps(row), flush=True)
    if only is None:
        with open(out / "ablation.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(results[0]))
            w.writeheader()
            w.writerows(results)
        (out / "ablation.md").write_text(markdown(results))
        curves(results, out / "curves.png")
    return results


def markdown(results: list[dict]) -> str:
    """mean +- std over seeds per row."""
    head = "| row | " + " | ".join(METRICS) + " |\n|---|" + "---:|" * len(METRICS) + "\n"
    lines = []
    for name in dict.fromkeys(r["name"] for r in results):
        rs = [r for r in results if r["name"] == name]
        cells = []
        for k in METRICS:
            v = np.array([r[k] for r in rs], float)
            cells.append(f"{v.mean():.3f} ± {v.std():.3f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def curves(results: list[dict], path: Path) -> None:
    """Training objective, late tasks and radar misses against env steps: the mean over
    seeds with its 95 % interval (`plots.runs_band`)."""
    import matplotlib.pyplot as plt

    from uav_iscc import plots, runlog  # plots selects the Agg backend

    fig, axes = plt.subplots(1, 3, figsize=(17, 4.2))
    keys = ("env/objective", "env/latency_violation", "env/radar_violation")
    names = list(dict.fromkeys(r["name"] for r in results))
    colors = plt.get_cmap("turbo")(np.linspace(0.05, 0.95, len(names)))
    for i, name in enumerate(names):
        runs = [Path(r["run_dir"]) for r in results if r["name"] == name]
        data = [runlog.read(d / runlog.FILE) for d in runs]
        style = ("-", "--", ":")[i % 3]  # neighbouring rows differ in colour and dash
        for ax, k in zip(axes, keys, strict=True):
            x, mean, lo, hi = plots.runs_band(data, k)
            ax.plot(x, mean, style, color=colors[i], label=f"{i}. {name}")
            ax.fill_between(x, lo, hi, color=colors[i], alpha=0.1)
    for ax, k in zip(axes, keys, strict=True):
        ax.set(xlabel="env steps", title=k)
    axes[0].set_yscale("log")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="center right", fontsize=7)
    fig.tight_layout(rect=(0, 0, 0.8, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", default="ablation", choices=["ablation", "ranking"])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=160_000)
    ap.add_argument("--out", default="runs/ablation")
    ap.add_argument(
        "--only", type=int, nargs="+", default=None,
        help="train and evaluate only these row indices (e.g. to split the rows over "
        "processes); a later run without --only collects everything",
    )  # fmt: skip
    args = ap.parse_args()
    from uav_iscc import runtime

    runtime.enable_compile_cache()
    run(args.rows, args.seeds, args.steps, Path(args.out), only=args.only)


if __name__ == "__main__":
    main()
