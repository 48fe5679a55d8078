"""Interval estimates and comparisons of evaluation scores (the protocol of Agarwal et al.
2021 and Gorsane et al. 2022), and the marl-eval JSON layout.

Scores are per-run values (a run: one training seed, or the one run of a deterministic
heuristic), in strata (tasks: scenarios) that are resampled independently.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy import stats as scipy_stats

if TYPE_CHECKING:
    import pandas as pd

CONFIDENCE: float = 0.95
RESAMPLES: int = 2000
BOOTSTRAP_SEED: int = 0  # the resampling is seeded: the same scores give the same interval


def _mean_of_strata(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean([np.mean(s, axis=axis) for s in samples], axis=0)


def _percentile_interval(samples: tuple, statistic: Any, paired: bool) -> tuple[float, float]:
    """The 95 % percentile bootstrap interval of `statistic` (`scipy.stats.bootstrap`,
    seeded): samples resampled on their own, or together where `paired`."""
    res = scipy_stats.bootstrap(
        samples,
        statistic,
        paired=paired,
        confidence_level=CONFIDENCE,
        n_resamples=RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(BOOTSTRAP_SEED),
    )
    lo, hi = res.confidence_interval
    return float(lo), float(hi)


def interval(*strata: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """(mean, low, high) of the scores of one or more strata (each a 1-D sequence): the
    mean over strata of each stratum's mean, and its 95 % stratified bootstrap interval
    (percentile; each stratum resampled on its own, `scipy.stats.bootstrap`, seeded).
    With fewer than two scores in every stratum the interval is the point itself."""
    if not strata:
        raise ValueError("interval: no scores")
    arr = [np.asarray(s, np.float64).ravel() for s in strata]
    if any(a.size == 0 for a in arr):
        raise ValueError("interval: a stratum has no scores")
    mean = float(_mean_of_strata(*arr))
    if all(a.size < 2 for a in arr) or not np.isfinite(mean):
        return mean, mean, mean
    samples = tuple(a if a.size > 1 else np.repeat(a, 2) for a in arr)
    return (mean, *_percentile_interval(samples, _mean_of_strata, paired=False))


def summary(df: pd.DataFrame, by: list[str], metric: str) -> pd.DataFrame:
    """Mean, sample std (0 for one seed), count and the 95 % interval (`interval`: lo, hi)
    of `metric` over seeds, per group of the columns `by` (e.g. method, or method and a
    sweep's x): the one statistic of every table, figure and check."""
    import pandas as pd

    g = df.groupby(by)[metric]
    out = g.agg(["mean", "std", "count"]).fillna({"std": 0.0})
    ci = g.apply(lambda v: pd.Series(interval(v.to_numpy())[1:], index=["lo", "hi"]))
    return out.join(ci.unstack()).reset_index()


def curve_stats(curves: pd.DataFrame, metric: str, by: str = "method") -> pd.DataFrame:
    """`summary` of a training curve over runs, per (`by`, env_steps), from the long format
    (columns `by`, env_steps, metric, value: `table.curves_frame`, `plots.runs_band`)."""
    c = curves[curves["metric"] == metric]
    return summary(c, [by, "env_steps"], "value")


def probability_of_improvement(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray, lower_is_better: bool = True
) -> float:
    """P(X beats Y) of Agarwal et al. (2021) in one task: the probability that a run drawn
    from x scores better than a run drawn from y, ties counting half,
    (1 / (n m)) sum_i sum_j [x_i < y_j] + [x_i = y_j] / 2 (for lower-is-better scores)."""
    x = np.asarray(x, np.float64)[:, None]
    y = np.asarray(y, np.float64)[None, :]
    better = (x < y) if lower_is_better else (x > y)
    return float(np.mean(better + 0.5 * (x == y)))


def marl_eval(
    results: dict[str, dict[str, list[dict[str, Any]]]], env_name: str = "uav-iscc"
) -> dict[str, Any]:
    """The raw-data layout that marl-eval reads (Gorsane et al. 2022):
    {env: {task: {algorithm: {"run_i": {"step_0": {"step_count": n, metric: [per
    episode]}, "absolute_metrics": {metric: [per episode]}}}}}}.

    `results[task][algorithm]` is a list of runs, each {"step_count": int, "metrics":
    {metric: [one value per evaluation episode]}}: the final policy of each run, so that
    its step and absolute metrics are the same evaluation.
    """
    out: dict[str, Any] = {}
    for task, algos in results.items():
        for algo, runs in algos.items():
            entry = out.setdefault(task, {}).setdefault(algo, {})
            for i, run in enumerate(runs):
                metrics = {k: [float(v) for v in vals] for k, vals in run["metrics"].items()}
                entry[f"run_{i}"] = {
                    "step_0": {"step_count": int(run["step_count"]), **metrics},
                    "absolute_metrics": metrics,
                }
    return {env_name: out}


def gap_interval(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray
) -> tuple[float, float, float]:
    """(gap, low, high) of the relative gap 100 (mean x - mean y) / mean y in % of paired
    scores x, y (e.g. a policy's and a reference's per-episode objective on the same
    episodes), with its 95 % paired percentile bootstrap interval (seeded)."""
    x, y = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
    if x.shape != y.shape or x.size == 0:
        raise ValueError(f"gap_interval: paired scores of one length; got {x.size} and {y.size}")

    def gap(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        mb = np.mean(b, axis=axis)
        return 100.0 * (np.mean(a, axis=axis) - mb) / mb

    point = float(gap(x, y))
    if x.size < 2 or not np.isfinite(point):
        return point, point, point
    return (point, *_percentile_interval((x, y), gap, paired=True))


def difference_interval(
    x: Sequence[float] | np.ndarray, y: Sequence[float] | np.ndarray
) -> tuple[float, float, float]:
    """(d, low, high): the difference of means d = mean x - mean y of two independent groups
    of scores (e.g. two algorithms' per-seed scores) and its 95 % percentile bootstrap
    interval, each group resampled on its own (seeded). An interval that excludes 0 is a
    difference beyond the seeds' spread; one that holds 0 is a tie."""
    x, y = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
    if x.size == 0 or y.size == 0:
        raise ValueError(f"difference_interval: scores in both groups; got {x.size} and {y.size}")

    def diff(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
        return np.mean(a, axis=axis) - np.mean(b, axis=axis)

    point = float(diff(x, y))
    if (x.size < 2 and y.size < 2) or not np.isfinite(point):
        return point, point, point
    xs, ys = (a if a.size > 1 else np.repeat(a, 2) for a in (x, y))
    return (point, *_percentile_interval((xs, ys), diff, paired=False))
