"""Intervals, probability of improvement and the marl-eval layout (`uav_iscc.stats`),
against values worked out by hand and an independent resampling."""

from __future__ import annotations

import numpy as np
import pytest

from uav_iscc import stats


def test_interval_is_the_percentile_bootstrap_of_the_mean() -> None:
    """The mean is the plain mean; the interval matches a hand-written percentile bootstrap
    (2.5 % and 97.5 % quantiles of resampled means) to the resampling noise, and covers
    the mean."""
    x = np.array([1.0, 2.0, 4.0, 7.0, 11.0])
    mean, lo, hi = stats.interval(x)
    assert mean == pytest.approx(5.0)
    rng = np.random.default_rng(1)
    boot = rng.choice(x, size=(20_000, x.size)).mean(axis=1)
    want_lo, want_hi = np.quantile(boot, [0.025, 0.975])
    assert lo == pytest.approx(want_lo, abs=0.25) and hi == pytest.approx(want_hi, abs=0.25)
    assert lo < mean < hi
    assert stats.interval(x) == (mean, lo, hi)  # seeded: the same scores, the same interval


def test_interval_of_strata_resamples_each_on_its_own() -> None:
    """Two strata: the point is the mean of the strata's means (not of the pooled scores),
    and a constant stratum adds no width: the interval is the other stratum's, halved."""
    a, b = np.array([1.0, 2.0, 3.0, 10.0]), np.array([5.0, 5.0])
    mean, lo, hi = stats.interval(a, b)
    assert mean == pytest.approx((4.0 + 5.0) / 2)
    _, lo_a, hi_a = stats.interval(a)
    assert lo == pytest.approx((lo_a + 5.0) / 2, abs=0.2)
    assert hi == pytest.approx((hi_a + 5.0) / 2, abs=0.2)
    assert stats.interval([3.0]) == (3.0, 3.0, 3.0)  # one run: nothing to resample
    with pytest.raises(ValueError, match="no scores"):
        stats.interval([])


def test_probability_of_improvement_by_hand() -> None:
    """x = (1, 2, 3) against y = (2, 4), lower is better: pairs (1,2) (1,4) (2,4) (3,4)
    win, (2,2) ties (a half), (3,2) loses: (4 + 0.5) / 6 = 0.75."""
    assert stats.probability_of_improvement([1, 2, 3], [2, 4]) == pytest.approx(0.75)
    assert stats.probability_of_improvement([1, 2, 3], [2, 4], lower_is_better=False) == (
        pytest.approx(1.5 / 6)
    )


def test_gap_interval_of_paired_scores() -> None:
    """The point is 100 (mean x - mean y) / mean y; a constant ratio x = 1.1 y gives 10 %
    with no width (every resample has the same ratio)."""
    y = np.array([1.0, 2.0, 3.0, 4.0])
    g, lo, hi = stats.gap_interval(1.1 * y, y)
    assert g == pytest.approx(10.0) and lo == pytest.approx(10.0) and hi == pytest.approx(10.0)
    x = np.array([1.2, 2.0, 3.5, 4.1])
    g, lo, hi = stats.gap_interval(x, y)
    assert g == pytest.approx(100 * (x.mean() - y.mean()) / y.mean())
    assert lo <= g <= hi
    with pytest.raises(ValueError, match="paired"):
        stats.gap_interval(x, y[:3])


def test_marl_eval_layout() -> None:
    """env -> task -> algorithm -> run_i -> step_0 (step_count and per-episode metrics)
    and absolute_metrics (the same lists), as marl-eval's README gives it."""
    doc = stats.marl_eval(
        {"default": {"atb-mappo": [{"step_count": 48_000, "metrics": {"e": [1.0, 2.0]}}] * 2}}
    )
    runs = doc["uav-iscc"]["default"]["atb-mappo"]
    assert list(runs) == ["run_0", "run_1"]
    assert runs["run_1"]["step_0"] == {"step_count": 48_000, "e": [1.0, 2.0]}
    assert runs["run_1"]["absolute_metrics"] == {"e": [1.0, 2.0]}


def test_difference_interval_of_two_groups() -> None:
    """The difference of means with an interval that nearly mirrors when the groups swap, holds
    the point, excludes 0 for groups far apart beyond their spread and holds 0 for the same
    group shifted by much less than its spread; constant groups give the point itself."""
    x, y = np.array([1.0, 1.1, 0.9, 1.05, 0.95]), np.array([2.0, 2.1, 1.9, 2.05, 1.95])
    d, lo, hi = stats.difference_interval(x, y)
    assert d == pytest.approx(-1.0) and lo <= d <= hi < 0
    d2, lo2, hi2 = stats.difference_interval(y, x)
    assert d2 == pytest.approx(1.0)  # the resamples differ, so the bounds only nearly mirror
    assert (lo2, hi2) == pytest.approx((-hi, -lo), abs=0.02)
    _, lo, hi = stats.difference_interval(x + 0.01, x)
    assert lo < 0 < hi
    assert stats.difference_interval([3.0, 3.0], [1.0]) == (2.0, 2.0, 2.0)
    with pytest.raises(ValueError, match="both groups"):
        stats.difference_interval([], [1.0])
