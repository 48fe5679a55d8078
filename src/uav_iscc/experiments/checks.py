"""The paper's claims as checks: each `Trend` of a figure judged on our results, curves
and trajectories (`check`), with its verdict (yes, no, tie, n/a) and its evidence."""

from __future__ import annotations

import itertools
import math
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from uav_iscc import scenarios, stats
from uav_iscc.design import EnvSpec
from uav_iscc.experiments import table
from uav_iscc.experiments.figures import curve_data, sweep_data
from uav_iscc.experiments.specs import Figure, Trend


def fmt(v: float) -> str:
    return f"{v:.4g}"


def _curve_means(curves: pd.DataFrame, metric: str, method: str) -> np.ndarray:
    s = stats.curve_stats(curves[curves["method"] == method], metric)
    return s.sort_values("env_steps")["mean"].to_numpy()


TIE = "tie"  # a verdict of `check`: the stated order holds in the means, not beyond the seeds
VERDICTS = {True: "yes", False: "**no**", TIE: "tie", None: "n/a"}


def verdict(holds: bool | str | None) -> str:
    """The report's word for a `check` result: "yes", "**no**", "tie" or "n/a" (no data)."""
    return VERDICTS[holds]


def _combine(rows: list[tuple], empty: str = "no data") -> tuple:
    """(verdict, evidence) of several (verdict, evidence) rows, one per method or scenario:
    "no" if any fails, else "tie" if any ties, else "yes", their evidence joined by "; ";
    (None, `empty`) without any."""
    if not rows:
        return None, empty
    verdicts = [v for v, _ in rows]
    evidence = "; ".join(e for _, e in rows)
    if any(v is False for v in verdicts):
        return False, evidence
    return (TIE if any(v == TIE for v in verdicts) else True), evidence


def _steps(values: list[float], holds: Any, note: Any) -> tuple[bool, str]:
    """(whether holds(values[i], values[i + 1]) at every step, and " (note(i))" for the
    first step i where it does not, else "")."""
    fail = next((i for i in range(len(values) - 1) if not holds(values[i], values[i + 1])), None)
    return fail is None, "" if fail is None else f" ({note(fail)})"


def fmt_interval(d: float, lo: float, hi: float) -> str:
    return f"{d:+.4g} [{lo:+.4g}, {hi:+.4g}]"


def _points(data: pd.DataFrame, fig: Figure, metric: str, method: str) -> list[tuple]:
    """(label, x, per-seed values) of `method` at each point of the figure, in order: its
    variants as declared (x: their index), else its sweep values ascending."""
    d = data[data["method"] == method]
    if d.empty:
        return []
    if fig.variants:
        if "variant" not in d.columns:
            return []
        groups = {k: g[metric].to_numpy(float) for k, g in d.groupby("variant")}
        names = [v.name for v in fig.variants if v.name in groups]
        return [(n, float(i), groups[n]) for i, n in enumerate(names)]
    return [(f"{fig.x}={fmt(x)}", float(x), g[metric].to_numpy(float))
            for x, g in sorted(d.groupby(fig.x), key=lambda kv: kv[0])]  # fmt: skip


def _monotone(trend: Trend, fig: Figure, data: pd.DataFrame, methods: tuple) -> tuple:
    """Kinds "increases" / "decreases": the means over seeds move in the stated direction at
    every step between adjacent points; with `trend.significant` each step's 95 % interval
    of the difference of means (`stats.difference_interval`) must also exclude 0 (else a
    tie)."""
    sign = 1.0 if trend.kind == "increases" else -1.0
    rows = []
    for m in methods:
        pts = _points(data, fig, trend.metric, m)
        if len(pts) < 2:
            continue
        part = f"{m}: " + " -> ".join(fmt(float(np.mean(v))) for _, _, v in pts)
        fail, tie = "", ""
        for (la, _, va), (lb, _, vb) in itertools.pairwise(pts):
            if not sign * (np.mean(vb) - np.mean(va)) > 0:
                fail = f"{la} -> {lb}"
                break
            if trend.significant and not tie:
                d, lo, hi = stats.difference_interval(vb, va)
                if lo <= 0 <= hi:
                    tie = f"{la} -> {lb}, {fmt_interval(d, lo, hi)}"
        if fail:
            part += f" (first failing step: {fail})"
        elif tie:
            part += f" (within the seeds' spread at {tie})"
        rows.append((False if fail else TIE if tie else True, part))
    return _combine(rows)


def _rank(points: list[tuple], subject: str, others: tuple, better: Any) -> tuple:
    """`subject` against each of `others` at each (where, {method: per-seed values}):
    (verdict, points compared, points where its mean beats all, "beaten" notes, tie notes).
    A point where its mean does not beat a rival's is a fail; one where it does but the
    95 % interval of the difference of means holds 0 is a tie."""
    total, wins, beaten, ties = 0, 0, [], []
    for where, vals in points:
        rivals = [r for r in others if r in vals and len(vals[r])]
        if subject not in vals or not len(vals[subject]) or not rivals:
            continue
        total += 1
        s = vals[subject]
        lost = [r for r in rivals if not better(np.mean(s), np.mean(vals[r]))]
        wins += not lost
        beaten += [f"{r} at {where}" for r in lost]
        for r in rivals:
            if r in lost:
                continue
            d, lo, hi = stats.difference_interval(s, vals[r])
            if lo <= 0 <= hi:
                ties.append(f"{subject} − {r} at {where} {fmt_interval(d, lo, hi)} holds 0")
    holds = None if not total else False if beaten else TIE if ties else True
    return holds, total, wins, beaten, ties


def _notes(beaten: list[str], ties: list[str]) -> str:
    out = f"; fails against: {', '.join(beaten)}" if beaten else ""
    return out + (f"; tie: {'; '.join(ties)}" if ties else "")


def _seed_ends(c: pd.DataFrame, metric: str, method: str) -> np.ndarray:
    """Each seed's mean over the last fifth of its `metric` curve."""
    if c.empty:
        return np.array([])
    c = c[(c["metric"] == metric) & (c["method"] == method)]
    return np.array([table.tail_mean(g.sort_values("env_steps")["value"].to_numpy(float))
                     for _, g in c.groupby("seed")])  # fmt: skip


def convergence_step(steps: np.ndarray, y: np.ndarray, frac: float = 0.9) -> float:
    """The env steps at which the curve `y` first reaches `frac` of the way from its first
    value y0 to its final value yf (the mean of its last fifth, `table.tail_mean`): the
    first step with y >= y0 + frac (yf - y0) for a rising curve (<= for a falling one); a
    flat curve (yf = y0) has converged at its first step."""
    y0, yf = float(y[0]), table.tail_mean(y)
    level = y0 + frac * (yf - y0)
    reached = y >= level if yf >= y0 else y <= level
    return float(steps[int(np.argmax(reached))])


def _curve(c: pd.DataFrame, metric: str, method: str) -> tuple[np.ndarray, np.ndarray]:
    """The env steps and the mean over seeds of `method`'s `metric` curve."""
    if c.empty:
        return np.array([]), np.array([])
    s = stats.curve_stats(c[c["method"] == method], metric).sort_values("env_steps")
    return s["env_steps"].to_numpy(float), s["mean"].to_numpy(float)


def hover_distance(traj: dict[str, Any], frac: float = 0.2) -> tuple[float, float]:
    """Fig. 11's measure: how close the UAVs end up to the MUs they are nearest to.

    At each slot of the last `frac` of the episode (positions `uav_pos` [T+1, M, 2] and
    `mu_pos` [T+1, K, 2]), each MU is given to its nearest UAV (horizontal distance; the
    trajectory stores no association, and the nearest UAV is the one the distance part of
    the UAV reward, eq. (44), pulls towards its served MUs), and each UAV's distance to the
    centroid of its MUs is taken (a UAV nearest to no MU: its distance to the nearest MU).
    Returns (mean over UAVs, max over UAVs), each averaged over those slots, in metres."""
    uav = np.asarray(traj["uav_pos"], np.float64)
    mu = np.asarray(traj["mu_pos"], np.float64)
    n = max(1, round(uav.shape[0] * frac))
    means, maxes = [], []
    for u, k in zip(uav[-n:], mu[-n:], strict=True):
        dist = np.linalg.norm(k[:, None, :] - u[None, :, :], axis=-1)  # [K, M]
        nearest = np.argmin(dist, axis=1)
        d = np.empty(u.shape[0])
        for m in range(u.shape[0]):
            mine = k[nearest == m]
            d[m] = np.linalg.norm(u[m] - mine.mean(0)) if len(mine) else dist[:, m].min()
        means.append(d.mean())
        maxes.append(d.max())
    return float(np.mean(means)), float(np.mean(maxes))


# The share of a 2-D Gaussian cluster's MUs within r of its centre is 1 - exp(-r^2 / 2 s^2):
# 95 % lie within s sqrt(-2 ln 0.05) = 2.448 s.
CLUSTER_RADIUS_STDS = math.sqrt(-2.0 * math.log(0.05))


def hover_threshold(params: EnvSpec) -> float:
    """The distance within which a UAV hovers over its MUs (`hover_distance`), in metres.

    Clustered MUs (`mu_layout = "clustered"`): the radius holding 95 % of a Gaussian
    cluster's MUs, 2.448 `cluster_std_m` (Fig. 11(a), 80 m: 196 m; (c)-(d), 100 m:
    245 m), capped at `d_th_m`: a UAV that close to its MUs' centroid is over the cluster.
    Uniform MUs (Fig. 11(b), no clusters): the paper's UAV-MU distance threshold `d_th_m`
    (350 m, Table III), beyond which the UAV reward's distance penalty, eq. (44), grows."""
    if params.mu_layout == "clustered":
        return min(CLUSTER_RADIUS_STDS * float(params.cluster_std_m), float(params.d_th_m))
    return float(params.d_th_m)


def _hovers(fig: Figure, trajectories: dict[str, dict] | None) -> tuple:
    """Kind "hovers": in each scenario with a trajectory, the mean over UAVs of
    `hover_distance` is at most `hover_threshold` of the scenario."""
    rows = []
    for s in fig.scenarios:
        traj = (trajectories or {}).get(s)
        if traj is None:
            continue
        mean, worst = hover_distance(traj)
        limit = hover_threshold(scenarios.get(s))
        rows.append((bool(mean <= limit),
                     f"{s}: {fmt(mean)} m {'<=' if mean <= limit else '>'} {fmt(limit)} m "
                     f"(farthest UAV {fmt(worst)} m)"))  # fmt: skip
    return _combine(rows, "no trajectories")


class _Claim(NamedTuple):
    """What a check reads: the claim, its figure, the results and curves tables, the
    trajectories by scenario (Fig. 11) and the methods it names."""

    trend: Trend
    fig: Figure
    results: pd.DataFrame
    curves: pd.DataFrame
    trajectories: dict[str, dict] | None
    methods: tuple[str, ...]


def _monotone_check(c: _Claim) -> tuple:
    trend, fig, results, methods = c.trend, c.fig, c.results, c.methods
    return _monotone(trend, fig, sweep_data(results, fig), methods)


def _rank_check(c: _Claim) -> tuple:
    trend, fig, results, curves, methods = c.trend, c.fig, c.results, c.curves, c.methods
    subject, others = (
        methods[0],
        methods[1:] or tuple(m for m in fig.methods if m != methods[0]),
    )
    better = np.less if trend.kind == "lowest" else np.greater
    if fig.kind == "ranking":  # the seeds' scores
        data = sweep_data(results, fig)
        vals = {m: data.loc[data["method"] == m, trend.metric].to_numpy(float)
                for m in (subject, *others)}  # fmt: skip
        got = {m: float(np.mean(v)) for m, v in vals.items() if len(v)}
        if subject not in got or len(got) < 2:
            return None, "no data"
        holds, _, _, _, ties = _rank([("the seeds", vals)], subject, others, better)
        ev = ", ".join(f"{m} {fmt(v)}" for m, v in got.items())
        return holds, f"means over seeds: {ev}" + _notes([], ties)
    if fig.kind == "sweep":
        data = sweep_data(results, fig)
        pts: dict[float, dict] = {}
        for m in (subject, *others):
            for label, x, v in _points(data, fig, trend.metric, m):
                pts.setdefault(x, {"": label})[m] = v
        points = [(p.pop(""), p) for _, p in sorted(pts.items())]
        holds, total, wins, beaten, ties = _rank(points, subject, others, better)
        if holds is None:
            return None, "no data"
        return holds, f"{subject} {trend.kind} at {wins} of {total} points" + _notes(beaten, ties)
    c = curve_data(curves, fig)
    vals = {m: _seed_ends(c, trend.metric, m) for m in (subject, *others)}
    ends = {m: float(np.mean(v)) for m, v in vals.items() if len(v)}
    if subject not in ends or len(ends) < 2:
        return None, "no data"
    holds, _, _, _, ties = _rank([("the end", vals)], subject, others, better)
    ev = ", ".join(f"{m} {fmt(v)}" for m, v in ends.items())
    return holds, f"final fifth: {ev}" + _notes([], ties)


def _rises(c: _Claim) -> tuple:
    trend, fig, curves, methods = c.trend, c.fig, c.curves, c.methods
    c = curve_data(curves, fig)
    rows = []
    for m in methods:
        y = _curve_means(c, trend.metric, m)
        if len(y) < 2:
            continue
        a, b = table.head_mean(y), table.tail_mean(y)
        rows.append((bool(b > a), f"{m}: {fmt(a)} -> {fmt(b)}"))
    return _combine(rows, "")


def _converges(c: _Claim) -> tuple:
    trend, fig, curves = c.trend, c.fig, c.curves
    c = curve_data(curves, fig)
    c = c[c["metric"] == trend.metric]
    heads, tails = [], []
    for _, g in c.groupby("seed"):
        y = g.sort_values("env_steps")["value"].to_numpy()
        heads.append(table.head_mean(y))
        tails.append(table.tail_mean(y))
    if len(heads) < 2:
        return None, "needs at least 2 seeds"
    sh, st = float(np.std(heads)), float(np.std(tails))
    return st < sh, f"spread over seeds: first fifth {fmt(sh)}, last fifth {fmt(st)}"


def _equals(c: _Claim) -> tuple:
    trend, fig, results, methods = c.trend, c.fig, c.results, c.methods
    data = sweep_data(results, fig)
    rows = []
    for m in methods:
        d = data[data["method"] == m]
        for x, g in d.groupby(fig.x):
            target = float(x) * float(g["num_uavs"].iloc[0])
            y = float(g[trend.metric].mean())
            rows.append((bool(abs(y - target) <= 0.1 * target),
                         f"{m}@{fmt(x)}: {fmt(y)} vs {fmt(target)}"))  # fmt: skip
    return _combine(rows, "")


def _faster(c: _Claim) -> tuple:
    trend, fig, curves, methods = c.trend, c.fig, c.curves, c.methods
    c = curve_data(curves, fig)
    speed = {}
    for m in methods:
        steps, y = _curve(c, trend.metric, m)
        if len(y) >= 2:
            speed[m] = convergence_step(steps, y)
    subject = methods[0]
    if subject not in speed or len(speed) < 2:
        return None, "no data"
    rivals = [v for m, v in speed.items() if m != subject]
    holds = (True if all(speed[subject] < v for v in rivals)
             else False if any(speed[subject] > v for v in rivals) else TIE)  # fmt: skip
    ev = ", ".join(f"{m} {fmt(v)}" for m, v in speed.items())
    return holds, f"env steps to 90 % of the rise: {ev}"


def _convex(c: _Claim) -> tuple:
    trend, fig, results, methods = c.trend, c.fig, c.results, c.methods
    data = sweep_data(results, fig)
    rows = []
    for m in methods:
        pts = _points(data, fig, trend.metric, m)
        if len(pts) < 3:
            continue
        ys = [float(np.mean(v)) for _, _, v in pts]
        slopes = [(ys[i + 1] - ys[i]) / (pts[i + 1][1] - pts[i][1]) for i in range(len(ys) - 1)]
        ok, note = _steps(
            slopes,
            lambda a, b: b > a,
            lambda i, p=pts: f"first failing: {p[i + 1][0]} -> {p[i + 2][0]}",
        )
        rows.append((ok, f"{m}: slopes " + ", ".join(fmt(s) for s in slopes) + note))
    return _combine(rows)


def _gap(c: _Claim) -> tuple:
    trend, fig, results, methods = c.trend, c.fig, c.results, c.methods
    data = sweep_data(results, fig)
    subject = methods[0]
    others = methods[1:] or tuple(m for m in fig.methods if m != subject)
    mine = {x: float(np.mean(v)) for _, x, v in _points(data, fig, trend.metric, subject)}
    labels = {x: lab for lab, x, _ in _points(data, fig, trend.metric, subject)}
    sign = 1.0 if trend.kind == "gap_widens" else -1.0
    rows = []
    for r in others:
        theirs = {x: float(np.mean(v)) for _, x, v in _points(data, fig, trend.metric, r)}
        xs = sorted(set(mine) & set(theirs))
        if len(xs) < 2:
            continue
        gaps = [abs(theirs[x] - mine[x]) for x in xs]
        ok, note = _steps(
            gaps,
            lambda a, b: sign * (b - a) > 0,
            lambda i, xs=xs: f"first failing step: {labels[xs[i]]} -> {labels[xs[i + 1]]}",
        )
        rows.append((ok, f"gap {r} − {subject}: " + " -> ".join(fmt(g) for g in gaps) + note))
    return _combine(rows)


def _level(c: _Claim) -> tuple:
    """Kind "level": for each method, its variant named `trend.target` against the last
    variant (a study's longest training), on a cost: the difference of means d (target -
    last), its 95 % interval [lo, hi] and the allowance a = `trend.tolerance` x |mean of
    the last|. Yes if d <= a; a tie if d > a but lo <= a (beyond the allowance in the
    means, not beyond the seeds); no if lo > a."""
    data = sweep_data(c.results, c.fig)
    last = c.fig.variants[-1].name
    rows = []
    for m in c.methods:
        pts = {label: v for label, _, v in _points(data, c.fig, c.trend.metric, m)}
        if c.trend.target not in pts or last not in pts:
            continue
        d, lo, hi = stats.difference_interval(pts[c.trend.target], pts[last])
        ref = abs(float(np.mean(pts[last])))
        allowed = c.trend.tolerance * ref
        holds = True if d <= allowed else TIE if lo <= allowed else False
        rows.append((holds, f"{m}: {c.trend.target} − {last} {fmt_interval(d, lo, hi)} "
                            f"({100 * d / ref:+.1f} %)"))  # fmt: skip
    return _combine(rows)


def _hovers_check(c: _Claim) -> tuple:
    fig, trajectories = c.fig, c.trajectories
    return _hovers(fig, trajectories)


# One function per kind of claim (`Trend.kind`): _Claim -> (holds, evidence).
_CHECKS = {
    "increases": _monotone_check,
    "decreases": _monotone_check,
    "lowest": _rank_check,
    "highest": _rank_check,
    "rises": _rises,
    "converges": _converges,
    "equals": _equals,
    "faster": _faster,
    "convex": _convex,
    "gap_widens": _gap,
    "gap_narrows": _gap,
    "hovers": _hovers_check,
    "level": _level,
}
KINDS = tuple(_CHECKS)


def check(
    trend: Trend,
    fig: Figure,
    results: pd.DataFrame,
    curves: pd.DataFrame,
    trajectories: dict[str, dict] | None = None,
) -> tuple:
    """(holds, evidence) of one claim: holds is True ("yes"), False ("**no**"), `TIE`
    (the stated order holds in the means but a 95 % interval holds 0) or None (no data;
    `verdict` names each). `trajectories`: scenario -> trajectory (Fig. 11, "hovers")."""
    if trend.kind not in _CHECKS:
        raise ValueError(f"Trend.kind = {trend.kind!r}; allowed: {', '.join(KINDS)}")
    methods = trend.methods or fig.methods
    return _CHECKS[trend.kind](_Claim(trend, fig, results, curves, trajectories, methods))
