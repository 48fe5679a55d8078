"""The report's checks of the paper's claims (`checks.check`), one test per kind, on
results and curves frames built by hand: each shows the kind passing, failing and (where
it applies) tying, with the expected numbers worked out in the docstring."""

import dataclasses
import json
import math

import numpy as np
import pandas as pd
import pytest

from uav_iscc import observations, scenarios
from uav_iscc.experiments import checks, report, specs
from uav_iscc.experiments.specs import Figure, Trend


def _results(values: dict[str, dict[float, list[float]]], x: str = "omega", **cols) -> pd.DataFrame:
    """One row per (method, x, seed): metric "y" = values[method][x][seed]."""
    rows = []
    for method, points in values.items():
        for xv, ys in points.items():
            for seed, y in enumerate(ys):
                rows.append(
                    {"trial_id": f"{method}-{xv}-s{seed}", "method": method,
                     "scenario": cols.get("scenario", "tiny"), "seed": seed,
                     "env_overrides": json.dumps({x: xv}), x: xv,
                     "num_uavs": cols.get("num_uavs", 2), cols.get("metric", "y"): y}
                )  # fmt: skip
    return pd.DataFrame(rows)


def _curves(values: dict[str, list[list[float]]], dt: float = 100.0) -> pd.DataFrame:
    """Long-format curves of metric "r": values[method][seed] at env steps 0, dt, 2 dt..."""
    rows = [
        {"trial_id": f"{m}-s{s}", "method": m, "scenario": "tiny", "env_overrides": "{}",
         "seed": s, "env_steps": i * dt, "metric": "r", "value": v}
        for m, seeds in values.items() for s, ys in enumerate(seeds) for i, v in enumerate(ys)
    ]  # fmt: skip
    return pd.DataFrame(rows)


def _sweep(*trends: Trend, methods=("a", "b")) -> Figure:
    return Figure("s", "sweep", "sweep", methods, ("y",), "-", trends, scenarios=("tiny",),
                  x="omega")  # fmt: skip


def _curve_fig(*trends: Trend, kind: str = "curves") -> Figure:
    return Figure("c", "curves", kind, ("a", "b"), ("r",), "-", trends, scenarios=("tiny",))


NONE = pd.DataFrame()


def test_verdict_words():
    assert [checks.verdict(v) for v in (True, False, checks.TIE, None)] == [
        "yes", "**no**", "tie", "n/a"
    ]  # fmt: skip


# --------------------------------------------------------------------------- monotone


def test_increases_and_decreases_need_every_step():
    """a: 1 -> 2 -> 3 rises at both steps: yes. b: 1 -> 3 -> 2 ends above its start (the old
    first-to-last rule said yes) but falls from omega=2 to omega=3: no, and the evidence
    names that step. "decreases" on a fails at its first step (1 -> 2)."""
    df = _results({"a": {1.0: [1.0], 2.0: [2.0], 3.0: [3.0]},
                   "b": {1.0: [1.0], 2.0: [3.0], 3.0: [2.0]}})  # fmt: skip
    up = Trend("up", "increases", "y", ("a",))
    fig = _sweep(up)
    assert checks.check(up, fig, df, NONE) == (True, "a: 1 -> 2 -> 3")
    holds, ev = checks.check(Trend("up", "increases", "y", ("a", "b")), fig, df, NONE)
    assert holds is False
    assert ev == "a: 1 -> 2 -> 3; b: 1 -> 3 -> 2 (first failing step: omega=2 -> omega=3)"
    holds, ev = checks.check(Trend("down", "decreases", "y", ("a",)), fig, df, NONE)
    assert holds is False and ev.endswith("(first failing step: omega=1 -> omega=2)")
    # a flat step is no increase
    flat = _results({"a": {1.0: [1.0], 2.0: [1.0], 3.0: [2.0]}})
    assert checks.check(up, fig, flat, NONE)[0] is False
    # one point only: no data
    assert checks.check(up, fig, _results({"a": {1.0: [1.0]}}), NONE) == (None, "no data")


def test_significant_steps_must_clear_the_seeds_spread():
    """Seeds (1, 1.1), (2, 2.1), (3, 3.1): means 1.05, 2.05, 3.05; the bootstrap means of
    two seeds lie in [1, 1.1] etc., so each step's interval is within [0.9, 1.1], clear
    of 0: yes. Seeds (0, 10), (1, 11), (2, 12): means 5, 6, 7 rise, but a point's bootstrap
    means range over its two seeds (0 to 10), so the first step's interval spans about
    [-9, 11] and holds 0: a tie when `significant`, yes without it."""
    tight = _results({"a": {1.0: [1.0, 1.1], 2.0: [2.0, 2.1], 3.0: [3.0, 3.1]}})
    wide = _results({"a": {1.0: [0.0, 10.0], 2.0: [1.0, 11.0], 3.0: [2.0, 12.0]}})
    sig = Trend("up", "increases", "y", ("a",), significant=True)
    fig = _sweep(sig)
    assert checks.check(sig, fig, tight, NONE)[0] is True
    holds, ev = checks.check(sig, fig, wide, NONE)
    assert holds == checks.TIE
    assert ev.startswith("a: 5 -> 6 -> 7 (within the seeds' spread at omega=1 -> omega=2, +1 [")
    assert checks.check(Trend("up", "increases", "y", ("a",)), fig, wide, NONE)[0] is True
    # a wrong-way step is a fail, not a tie, whatever the spread
    back = _results({"a": {1.0: [0.0, 10.0], 2.0: [1.0, 11.0], 3.0: [0.0, 10.0]}})
    assert checks.check(sig, fig, back, NONE)[0] is False


def test_a_study_steps_through_its_variants_in_declared_order():
    """Variants first (y 3), second (2), third (2.5): falls, then rises: no at second ->
    third."""
    rows = tuple(specs.Variant(n) for n in ("first", "second", "third"))
    fig = Figure("v", "study", "ablation", ("a",), ("y",), "-", scenarios=("tiny",), variants=rows)
    df = pd.DataFrame(
        [{"trial_id": f"a-{n}", "method": "a", "scenario": "tiny", "seed": 0,
          "env_overrides": "{}", "variant": n, "y": y}
         for n, y in (("third", 2.5), ("first", 3.0), ("second", 2.0))]
    )  # fmt: skip
    holds, ev = checks.check(Trend("falls", "decreases", "y"), fig, df, NONE)
    assert (holds, ev) == (False, "a: 3 -> 2 -> 2.5 (first failing step: second -> third)")


def _lengths_fig() -> Figure:
    rows = tuple(specs.Variant(n) for n in ("24k", "48k", "96k"))
    trend = Trend("48k level with 96k", "level", "y", ("a", "b"), target="48k")
    return Figure("b", "budget", "budget", ("a", "b"), ("y",), "-", (trend,),
                  scenarios=("tiny",), variants=rows)  # fmt: skip


def _length_rows(values: dict[str, dict[str, list[float]]]) -> pd.DataFrame:
    return pd.DataFrame(
        [{"trial_id": f"{m}-{n}-s{s}", "method": m, "scenario": "tiny", "seed": s,
          "env_overrides": "{}", "variant": n, "y": y}
         for m, rows in values.items() for n, ys in rows.items() for s, y in enumerate(ys)]
    )  # fmt: skip


def test_level_compares_the_target_variant_with_the_longest():
    """a: 48k (2.0, 2.2) against 96k (2.1, 2.1): d = 0 <= 0, yes, +0.0 %. b: 48k (3, 3)
    against 96k (2, 2): d = +1 with the interval [1, 1], +50 %: no at tolerance 0; at 0.5
    the allowance is 1 and d <= 1: yes. b at 48k (2.1, 2.9), 96k (2, 2): d = +0.5 (+25 %);
    at tolerance 0.1 (allowance 0.2) the interval [+0.1, +0.9] reaches below 0.2: tie. b
    at 48k (1, 1): below the longest, yes. The 24k variant plays no part."""
    fig = _lengths_fig()
    trend = fig.trends[0]
    df = _length_rows({"a": {"24k": [9.0, 9.0], "48k": [2.0, 2.2], "96k": [2.1, 2.1]},
                       "b": {"48k": [3.0, 3.0], "96k": [2.0, 2.0]}})  # fmt: skip
    holds, ev = checks.check(trend, fig, df, NONE)
    assert holds is False
    assert ev == ("a: 48k − 96k +0 [-0.1, +0.1] (+0.0 %); "
                  "b: 48k − 96k +1 [+1, +1] (+50.0 %)")  # fmt: skip
    assert checks.check(dataclasses.replace(trend, tolerance=0.5), fig, df, NONE)[0] is True
    df = _length_rows({"b": {"48k": [2.1, 2.9], "96k": [2.0, 2.0]}})
    tie = checks.check(dataclasses.replace(trend, tolerance=0.1), fig, df, NONE)
    assert tie == (checks.TIE, "b: 48k − 96k +0.5 [+0.1, +0.9] (+25.0 %)")
    df = _length_rows({"a": {"48k": [2.0, 2.2], "96k": [2.1, 2.1]},
                       "b": {"48k": [1.0, 1.0], "96k": [2.0, 2.0]}})  # fmt: skip
    assert checks.check(trend, fig, df, NONE)[0] is True
    assert checks.check(trend, fig, _length_rows({"a": {"48k": [1.0]}}), NONE) == (
        None, "no data"
    )  # fmt: skip


def test_budget_table_has_a_line_per_variant_and_method():
    """Mean +- the seeds' population std: a at 48k (2, 2.2): 2.100 +- 0.100."""
    df = _length_rows({"a": {"48k": [2.0, 2.2], "96k": [2.1, 2.1]}, "b": {"96k": [2.0, 4.0]}})
    assert report.ablation_table(df, _lengths_fig()).splitlines()[2:] == [
        "| 1 | 48k | a | 2.100 ± 0.100 |",
        "| 2 | 96k | a | 2.100 ± 0.000 |",
        "| 2 | 96k | b | 3.000 ± 1.000 |",
    ]


# --------------------------------------------------------------------------- rankings


def test_lowest_at_every_sweep_point_with_intervals():
    """a (1, 1.1) against b (5, 5.1) at both points: a's mean is lower and the difference
    -4 has the interval [-4.1, -3.9]: yes. With b at 0.5 at omega=2, a is beaten there:
    no, named. With a (0, 10) and b (1, 11) a's mean 5 is below b's 6, but the interval of
    -1 spans about [-11, 9]: tie, and the evidence says where."""
    low = Trend("a lowest", "lowest", "y", ("a", "b"))
    fig = _sweep(low)
    df = _results(
        {"a": {1.0: [1.0, 1.1], 2.0: [1.0, 1.1]}, "b": {1.0: [5.0, 5.1], 2.0: [5.0, 5.1]}}
    )
    assert checks.check(low, fig, df, NONE) == (True, "a lowest at 2 of 2 points")
    beaten = _results({"a": {1.0: [1.0, 1.1], 2.0: [1.0, 1.1]}, "b": {1.0: [5.0, 5.1], 2.0: [0.5]}})
    assert checks.check(low, fig, beaten, NONE) == (
        False, "a lowest at 1 of 2 points; fails against: b at omega=2"
    )  # fmt: skip
    tie = _results({"a": {1.0: [0.0, 10.0], 2.0: [1.0, 1.1]}, "b": {1.0: [1.0, 11.0], 2.0: [5.0]}})
    holds, ev = checks.check(low, fig, tie, NONE)
    assert holds == checks.TIE
    assert ev.startswith("a lowest at 2 of 2 points; tie: a − b at omega=1 -1 [")
    assert ev.endswith("] holds 0")
    assert checks.check(Trend("b", "highest", "y", ("b", "a")), fig, df, NONE)[0] is True


def test_highest_at_the_end_of_training_over_the_seeds_last_fifths():
    """Five points a curve: the last fifth is the last point. a's seeds end at 2 and 2.2,
    b's at 1 and 1.1: a highest, interval of +1.05 within [0.9, 1.2]: yes. b's seeds ending
    at 0 and 4 (mean 2, below a's 2.1) against a's 2 and 2.2: the interval spans 0: a
    tie."""
    c = _curves(
        {"a": [[0, 0, 0, 0, 2.0], [0, 0, 0, 0, 2.2]], "b": [[0, 0, 0, 0, 1.0], [0, 0, 0, 0, 1.1]]}
    )
    hi = Trend("a highest", "highest", "r", ("a", "b"))
    fig = _curve_fig(hi)
    assert checks.check(hi, fig, NONE, c) == (True, "final fifth: a 2.1, b 1.05")
    c2 = _curves(
        {"a": [[0, 0, 0, 0, 2.0], [0, 0, 0, 0, 2.2]], "b": [[0, 0, 0, 0, 0.0], [0, 0, 0, 0, 4.0]]}
    )
    holds, ev = checks.check(hi, fig, NONE, c2)
    assert holds == checks.TIE and "tie: a − b at the end +0.1 [" in ev
    assert checks.check(Trend("b", "highest", "r", ("b", "a")), fig, NONE, c)[0] is False


def test_a_ranking_ties_where_the_seeds_overlap():
    """Ranking over seeds: a (1, 9), b (2, 10): a's mean 5 below b's 6, interval of -1
    about [-9, 7]: a tie; a (1, 1.2), b (2, 2.2): -1 within [-1.2, -0.8]: yes."""
    fig = Figure("r", "ranking", "ranking", ("a", "b"), ("y",), "-", scenarios=("tiny",))
    low = Trend("a lowest", "lowest", "y", ("a", "b"))
    rows = lambda a, b: pd.DataFrame(  # noqa: E731
        [{"method": m, "scenario": "tiny", "env_overrides": "{}", "seed": s, "y": y}
         for m, ys in (("a", a), ("b", b)) for s, y in enumerate(ys)]
    )  # fmt: skip
    holds, ev = checks.check(low, fig, rows([1.0, 9.0], [2.0, 10.0]), NONE)
    assert holds == checks.TIE and ev.startswith("means over seeds: a 5, b 6; tie: a − b at")
    assert checks.check(low, fig, rows([1.0, 1.2], [2.0, 2.2]), NONE) == (
        True, "means over seeds: a 1.1, b 2.1"
    )  # fmt: skip


# --------------------------------------------------------------------------- new kinds


def test_convergence_step_by_hand():
    """Rising y = 0, 5, 9.5, 10 x 7 (env steps 0, 100, ...): y0 0, final (last 2 of 10) 10,
    level 9, first reached at index 2: 200. Linear 0..9: final 8.5, level 7.65, reached at
    8 (800). Falling 10, 0, 0...: y0 10, final 0, level 1, reached at index 1 (100). Flat:
    at its first step."""
    steps = np.arange(10) * 100.0
    assert checks.convergence_step(steps, np.array([0, 5, 9.5] + [10] * 7, float)) == 200.0
    assert checks.convergence_step(steps, np.arange(10.0)) == 800.0
    assert checks.convergence_step(steps, np.array([10.0] + [0.0] * 9)) == 100.0
    assert checks.convergence_step(steps, np.ones(10)) == 0.0


def test_faster_compares_the_mean_curves_convergence_steps():
    """a's seeds (0, 4, 9, 10...) and (0, 6, 10, 10...) average to 0, 5, 9.5, 10 x 7: 200
    steps; b linear 0..9: 800. a faster than b: yes; b faster than a: no; two equal curves:
    a tie."""
    fast = [[0, 4, 9] + [10] * 7, [0, 6, 10] + [10] * 7]
    c = _curves({"a": fast, "b": [list(range(10))]})
    fig = _curve_fig()
    assert checks.check(Trend("a", "faster", "r", ("a", "b")), fig, NONE, c) == (
        True, "env steps to 90 % of the rise: a 200, b 800"
    )  # fmt: skip
    assert checks.check(Trend("b", "faster", "r", ("b", "a")), fig, NONE, c)[0] is False
    same = _curves({"a": fast, "b": fast})
    assert checks.check(Trend("a", "faster", "r", ("a", "b")), fig, NONE, same)[0] == checks.TIE
    assert checks.check(Trend("a", "faster", "r", ("a", "b")), fig, NONE, NONE)[0] is None


def test_convex_growth_needs_growing_slopes():
    """x 1, 2, 3, 4 and y 1, 2, 4, 8: slopes 1, 2, 4 grow: yes. y 1, 3, 4, 5: slopes 2, 1, 1
    fall at the step from omega=2 to omega=3: no. x 1, 2, 4 and y 0, 1, 3: increments 1 and
    2 grow but the slopes are 1 and 1 (per unit of x): no. Two points: no data."""
    t = Trend("convex", "convex", "y", ("a",))
    fig = _sweep(t)
    ok = _results({"a": {1.0: [1.0], 2.0: [2.0], 3.0: [4.0], 4.0: [8.0]}})
    assert checks.check(t, fig, ok, NONE) == (True, "a: slopes 1, 2, 4")
    bad = _results({"a": {1.0: [1.0], 2.0: [3.0], 3.0: [4.0], 4.0: [5.0]}})
    assert checks.check(t, fig, bad, NONE) == (
        False, "a: slopes 2, 1, 1 (first failing: omega=2 -> omega=3)"
    )  # fmt: skip
    uneven = _results({"a": {1.0: [0.0], 2.0: [1.0], 4.0: [3.0]}})
    assert checks.check(t, fig, uneven, NONE)[0] is False
    assert checks.check(t, fig, _results({"a": {1.0: [0.0], 2.0: [1.0]}}), NONE)[0] is None


def test_gap_widens_and_narrows():
    """a 1, 2, 3 and b 2, 4, 7: gaps |b - a| 1, 2, 4 widen: gap_widens yes, gap_narrows no.
    maddpg 10, 8, 7 against atb 1, 2, 3: gaps 9, 6, 4 narrow: yes; with maddpg at 9 at
    the last point the gap 6 stays: no at omega=2 -> omega=3."""
    fig = _sweep(methods=("a", "b", "atb", "maddpg"))
    df = _results({"a": {1.0: [1.0], 2.0: [2.0], 3.0: [3.0]},
                   "b": {1.0: [2.0], 2.0: [4.0], 3.0: [7.0]}})  # fmt: skip
    assert checks.check(Trend("w", "gap_widens", "y", ("a", "b")), fig, df, NONE) == (
        True, "gap b − a: 1 -> 2 -> 4"
    )  # fmt: skip
    holds, ev = checks.check(Trend("n", "gap_narrows", "y", ("a", "b")), fig, df, NONE)
    assert holds is False and ev.endswith("(first failing step: omega=1 -> omega=2)")
    narrows = Trend("n", "gap_narrows", "y", ("maddpg", "atb"))
    df = _results({"atb": {1.0: [1.0], 2.0: [2.0], 3.0: [3.0]},
                   "maddpg": {1.0: [10.0], 2.0: [8.0], 3.0: [7.0]}})  # fmt: skip
    assert checks.check(narrows, fig, df, NONE) == (True, "gap atb − maddpg: 9 -> 6 -> 4")
    df = _results({"atb": {1.0: [1.0], 2.0: [2.0], 3.0: [3.0]},
                   "maddpg": {1.0: [10.0], 2.0: [8.0], 3.0: [9.0]}})  # fmt: skip
    holds, ev = checks.check(narrows, fig, df, NONE)
    assert holds is False and ev.endswith("(first failing step: omega=2 -> omega=3)")


def test_fig8_equals_with_energy_min_and_no_computation():
    """Fig. 8 as declared (M = 5): energy-min at exactly 5 R_min, no-computation at 1.05 x
    that (within 10 %), accuracy-max at 2 x: the three claims hold. No-computation at 1.2 x
    5 R_min misses the target by 20 %: "equals" fails."""
    fig = specs.FIGURES["8"]
    rising, highest, equals = fig.trends
    assert equals.methods == ("energy-min", "no-computation")
    xs = (1e4, 2.2e4, 3.4e4)

    def frame(no_comp: float) -> pd.DataFrame:
        vals = {"accuracy-max": {x: [10 * x] for x in xs}, "energy-min": {x: [5 * x] for x in xs},
                "no-computation": {x: [no_comp * 5 * x] for x in xs}}  # fmt: skip
        return _results(vals, "r_rad_min_bps", scenario="default", num_uavs=5,
                        metric="total_radar_rate_bps")  # fmt: skip

    df = frame(1.05)
    assert checks.check(rising, fig, df, NONE)[0] is True
    assert checks.check(highest, fig, df, NONE) == (True, "accuracy-max highest at 3 of 3 points")
    holds, ev = checks.check(equals, fig, df, NONE)
    assert holds is True and "no-computation@2.2e+04: 1.155e+05 vs 1.1e+05" in ev
    assert checks.check(equals, fig, frame(1.2), NONE)[0] is False


def _traj(uav: list, mu: list, slots: int = 5) -> dict:
    """UAVs and MUs standing at the given positions for `slots` positions."""
    u, m = np.array(uav, float), np.array(mu, float)
    return {"uav_pos": np.repeat(u[None], slots, 0), "mu_pos": np.repeat(m[None], slots, 0),
            "target_pos": u}  # fmt: skip


MUS = [(400, 500), (420, 500), (600, 500), (640, 500)]


def test_hover_distance_and_threshold_by_hand():
    """UAVs at (300, 500) and (700, 500): the first two MUs are nearest to UAV 0 (100 and
    120 m against 300+), the last two to UAV 1; centroids (410, 500) and (620, 500), at
    110 and 80 m: mean 95, max 110. Moved out to (100, 500) and (900, 500): 310 and 280
    m, mean 295. A third UAV at (0, 0) nearest to no MU counts its distance to the nearest
    MU, (400, 500): 640.3 m. Thresholds: Fig. 11(a) 2.448 x 80 = 195.8 m, (c)-(d) 2.448 x
    100 = 244.8 m, (b) uniform: d_th = 350 m."""
    assert checks.hover_distance(_traj([(300, 500), (700, 500)], MUS)) == pytest.approx((95, 110))
    far = _traj([(100, 500), (900, 500)], MUS)
    assert checks.hover_distance(far) == pytest.approx((295, 310))
    lone = checks.hover_distance(_traj([(300, 500), (700, 500), (0, 0)], MUS))
    assert lone == pytest.approx(((110 + 80 + math.hypot(400, 500)) / 3, math.hypot(400, 500)))
    th = {s: checks.hover_threshold(scenarios.get(s)) for s in specs.FIGURES["11"].scenarios}
    assert th == pytest.approx({"s1-random": 195.8, "s2-fixed": 350.0, "s3-random": 244.8,
                                "s4-fixed": 244.8}, abs=0.05)  # fmt: skip
    # only the last fifth counts: a UAV far away at the start and over its MUs at the end
    moving = _traj([(300, 500), (700, 500)], MUS)
    moving["uav_pos"][:4] = 0.0
    assert checks.hover_distance(moving) == pytest.approx((95, 110))


def test_hovers_checks_each_scenario_with_a_trajectory():
    """Fig. 11's claim: near (mean 95 m) in s1-random: yes; far (295 m) in s1-random (limit
    195.8 m): no; the same far positions in s2-fixed (uniform MUs, limit 350 m): yes;
    without trajectories: n/a."""
    t = specs.FIGURES["11"].trends[0]
    assert t.kind == "hovers"
    fig = specs.FIGURES["11"]
    near, far = _traj([(300, 500), (700, 500)], MUS), _traj([(100, 500), (900, 500)], MUS)
    assert checks.check(t, fig, NONE, NONE, {"s1-random": near}) == (
        True, "s1-random: 95 m <= 195.8 m (farthest UAV 110 m)"
    )  # fmt: skip
    holds, ev = checks.check(t, fig, NONE, NONE, {"s1-random": near, "s3-random": far})
    assert holds is False and "s3-random: 295 m > 244.8 m" in ev
    assert checks.check(t, fig, NONE, NONE, {"s2-fixed": far})[0] is True
    assert checks.check(t, fig, NONE, NONE, None) == (None, "no trajectories")


def test_table1_ratios_from_the_papers_formulas():
    """K = 10, W = 8, L = 1. WMMSE: 2 K^2 W^3 = 102400, 2 K^3 = 2000, sqrt(10) (48)(38)^2 =
    219181.8, 6 K^2 = 600: 324183.8. SCA: sqrt(18) (8^6 10^3 + 8^4 10 + 10^3) = 4.2426 x
    262185960 = 1.11236e9. Proposed, layers 18, 64, 128, 10 (I = 4): the sum
    (18 x 64 + 64 x 128) + (64 x 128 + 128 x 10) = 18816; 5 x 16 x 64 + 200 x 18816 =
    3768320. Ratios: WMMSE 0.08603, SCA 295.2 (the paper: 500 and 6.4e4)."""
    n = report.complexity_counts()
    assert n["WMMSE"] == pytest.approx(324183.79, rel=1e-7)
    assert n["SCA"] == pytest.approx(1.112361e9, rel=1e-6)
    assert n["proposed"] == 3768320 and n["proposed, one decision (the MLP sum)"] == 18816
    assert n["WMMSE"] / n["proposed"] == pytest.approx(0.08603, rel=1e-3)
    assert n["SCA"] / n["proposed"] == pytest.approx(295.2, rel=1e-3)
    # the MU actor's input at K = 10 (M = 5), the first of the default layers
    p = scenarios.get("default", num_mus=10)
    assert (p.num_uavs, observations.obs_sizes(p)[0]) == (5, 18)
    results = pd.DataFrame([{"method": "atb-mappo", "scenario": "default", "env_overrides": "{}",
                             "seed": 0, "decision_flops": 1.5e6}])  # fmt: skip
    text = report.complexity_table(results)
    assert "| WMMSE | 3.242e+05 | 0.08603 | 500 |" in text
    assert "| SCA | 1.112e+09 | 295.2 | 6.4e+04 |" in text
    assert "ATB-MAPPO decision (every agent, default scenario): 1.5e+06 FLOPs" in text


# --------------------------------------------------------------------------- report


def test_report_writes_ties_and_fig11s_check(tmp_path):
    """The verdict table says "tie" for a tie, and Fig. 11's check reads the trajectories
    given to `write_report`; the cost figure gets Table I's formulas."""
    low = Trend("a lowest", "lowest", "y", ("a", "b"))
    sweep = _sweep(low)
    df = _results({"a": {1.0: [0.0, 10.0]}, "b": {1.0: [1.0, 11.0]}})
    fig11, cost = specs.FIGURES["11"], specs.FIGURES["table1"]
    trajs = {"11": {"s1-random": _traj([(300, 500), (700, 500)], MUS)}}
    path = report.write_report([sweep, fig11, cost], df, NONE, {}, tmp_path, "h",
                               trajectories=trajs)  # fmt: skip
    text = path.read_text()
    assert "| s | a lowest | tie | a lowest at 1 of 1 points; tie: a − b at omega=1" in text
    assert f"| 11 | {fig11.trends[0].text} | yes | s1-random: 95 m <= 195.8 m" in text
    assert "| SCA | 1.112e+09 | 295.2 | 6.4e+04 |" in text


def test_every_declared_kind_is_checked():
    """Each trend of the figures and studies has a kind `check` knows; the new claims sit
    where the paper says them."""
    for f in (*specs.FIGURES.values(), *specs.STUDIES.values()):
        for t in f.trends:
            assert t.kind in checks.KINDS, (f.id, t.kind)
    kinds = {fid: {(t.kind, t.methods) for t in f.trends} for fid, f in specs.FIGURES.items()}
    assert ("faster", ("atb-mappo", "beta-mappo")) in kinds["3"]
    assert ("faster", ("atb-mappo", "beta-mappo")) in kinds["4"]
    assert ("highest", ("atb-mappo", "pure-mappo")) in kinds["3"]
    assert {k for k, _ in kinds["5"]} >= {"increases", "lowest", "convex", "gap_widens"}
    assert ("gap_narrows", ("maddpg", "atb-mappo", "beta-mappo", "pure-mappo")) in kinds["6"]
    assert {k for k, _ in kinds["11"]} == {"hovers"}
    with pytest.raises(ValueError, match="allowed: increases"):
        checks.check(Trend("?", "grows", "y"), _sweep(), NONE, NONE)
