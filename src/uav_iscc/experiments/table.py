"""The tidy results table (one row per trial) and its aggregation over seeds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from uav_iscc import stats

# Identity columns first, in this order; metrics follow alphabetically.
ID_COLUMNS = [
    "trial_id",
    "config_hash",
    "method",
    "learned",
    "scenario",
    "seed",
    "budget",
    "env_overrides",
    "train_overrides",
    "num_uavs",
    "num_mus",
    "r_rad_min_bps",
    "omega",
]
PROVENANCE = ["git_sha", "versions"]
# Columns that vary between identical runs (timings) or say how a trial ran.
NONDETERMINISTIC = {"train_s", "eval_s", "wall_s", "cpu_s", "decision_ms", "resumed"}


def results_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per trial; the learning curves are left out (see `curves_frame`)."""
    flat = [{k: v for k, v in r.items() if k != "curve"} for r in rows]
    df = pd.DataFrame(flat)
    if df.empty:
        return df
    metrics = sorted(c for c in df.columns if c not in ID_COLUMNS + PROVENANCE)
    cols = [c for c in ID_COLUMNS if c in df.columns] + metrics + PROVENANCE
    return df[[c for c in cols if c in df.columns]].sort_values("trial_id", ignore_index=True)


def curves_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Long format: trial_id, method, scenario, seed, env_steps, metric, value."""
    recs = []
    for r in rows:
        curve = r.get("curve") or {}
        steps = curve.get("env_steps", [])
        for metric, values in curve.items():
            if metric == "env_steps":
                continue
            for s, v in zip(steps, values, strict=False):
                recs.append(
                    {
                        "trial_id": r["trial_id"],
                        "method": r["method"],
                        "scenario": r["scenario"],
                        "env_overrides": r["env_overrides"],
                        "seed": r["seed"],
                        "env_steps": s,
                        "metric": metric,
                        "value": v,
                    }
                )
    return pd.DataFrame(recs)


def write(rows: list[dict[str, Any]], out: Path) -> tuple[Path, Path]:
    """`out/results.csv` and `out/curves.csv`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    res, cur = out / "results.csv", out / "curves.csv"
    results_frame(rows).to_csv(res, index=False)
    curves_frame(rows).to_csv(cur, index=False)
    return res, cur


def sweep(df: pd.DataFrame, x: str, metric: str) -> pd.DataFrame:
    """`stats.summary` of `metric` per (method, x)."""
    return stats.summary(df, ["method", x], metric)


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    """The deterministic part of the table: drop timings, provenance and the backend."""
    drop = [c for c in df.columns if c in NONDETERMINISTIC or c in PROVENANCE]
    return df.drop(columns=drop).sort_values("trial_id", ignore_index=True)


def tail_mean(values: np.ndarray, frac: float = 0.2) -> float:
    n = max(1, round(len(values) * frac))
    return float(np.mean(values[-n:]))


def head_mean(values: np.ndarray, frac: float = 0.2) -> float:
    n = max(1, round(len(values) * frac))
    return float(np.mean(values[:n]))
