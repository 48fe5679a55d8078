"""Check each figure's stated trend on our numbers and write the Markdown report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from uav_iscc import stats
from uav_iscc.experiments import table
from uav_iscc.experiments.figures import curve_data, sweep_data
from uav_iscc.experiments.specs import EVAL_SPLIT, STUDY_KINDS, Figure, Trend


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def _sweep_means(data: pd.DataFrame, fig: Figure, metric: str, method: str) -> pd.DataFrame:
    return table.sweep(data[data["method"] == method], fig.x, metric).sort_values(fig.x)


def _curve_means(curves: pd.DataFrame, metric: str, method: str) -> np.ndarray:
    s = table.curve_stats(curves[curves["method"] == method], metric)
    return s.sort_values("env_steps")["mean"].to_numpy()


def _variant_means(data: pd.DataFrame, fig: Figure, metric: str, method: str) -> pd.Series:
    """The mean over seeds of `metric` per variant of `method`, in the declared order."""
    d = data[data["method"] == method]
    if d.empty or "variant" not in d.columns:
        return pd.Series(dtype=float)
    means = d.groupby("variant")[metric].mean()
    return means.reindex([v.name for v in fig.variants]).dropna()


def check(trend: Trend, fig: Figure, results: pd.DataFrame, curves: pd.DataFrame) -> tuple:
    """(holds: bool | None, evidence: str); None when the data are missing."""
    methods = trend.methods or fig.methods
    if trend.kind in ("increases", "decreases"):
        data = sweep_data(results, fig)
        sign = 1.0 if trend.kind == "increases" else -1.0
        parts, ok = [], []
        for m in methods:
            if fig.variants:  # from the first variant to the last
                y = _variant_means(data, fig, trend.metric, m)
            else:
                y = _sweep_means(data, fig, trend.metric, m)["mean"]
            if len(y) < 2:
                continue
            y0, y1 = float(y.iloc[0]), float(y.iloc[-1])
            ok.append(sign * (y1 - y0) > 0)
            parts.append(f"{m}: {_fmt(y0)} -> {_fmt(y1)}")
        return (all(ok) if ok else None), "; ".join(parts)
    if trend.kind in ("lowest", "highest"):
        subject, others = (
            methods[0],
            methods[1:] or tuple(m for m in fig.methods if m != methods[0]),
        )
        better = np.less if trend.kind == "lowest" else np.greater
        if fig.kind == "ranking":  # the means over seeds
            data = sweep_data(results, fig)
            means = data.groupby("method")[trend.metric].mean() if not data.empty else {}
            got = {m: float(means[m]) for m in (subject, *others) if m in means}
            if subject not in got or len(got) < 2:
                return None, "no data"
            ev = ", ".join(f"{m} {_fmt(v)}" for m, v in got.items())
            return all(better(got[subject], v) for m, v in got.items() if m != subject), (
                f"means over seeds: {ev}"
            )
        if fig.kind == "sweep":
            data = sweep_data(results, fig)
            s0 = _sweep_means(data, fig, trend.metric, subject).set_index(fig.x)["mean"]
            wins, total = 0, 0
            for x, y in s0.items():
                rivals = [
                    _sweep_means(data, fig, trend.metric, m).set_index(fig.x)["mean"].get(x)
                    for m in others
                ]
                rivals = [r for r in rivals if r is not None and not math.isnan(r)]
                if rivals:
                    total += 1
                    wins += int(all(better(y, r) for r in rivals))
            if not total:
                return None, "no data"
            return wins == total, f"{subject} {trend.kind} at {wins} of {total} points"
        c = curve_data(curves, fig)
        ends = {m: table.tail_mean(_curve_means(c, trend.metric, m)) for m in (subject, *others)
                if len(_curve_means(c, trend.metric, m))}  # fmt: skip
        if subject not in ends or len(ends) < 2:
            return None, "no data"
        ev = ", ".join(f"{m} {_fmt(v)}" for m, v in ends.items())
        return all(better(ends[subject], v) for m, v in ends.items() if m != subject), (
            f"final fifth: {ev}"
        )
    if trend.kind == "rises":
        c = curve_data(curves, fig)
        parts, ok = [], []
        for m in methods:
            y = _curve_means(c, trend.metric, m)
            if len(y) < 2:
                continue
            a, b = table.head_mean(y), table.tail_mean(y)
            ok.append(b > a)
            parts.append(f"{m}: {_fmt(a)} -> {_fmt(b)}")
        return (all(ok) if ok else None), "; ".join(parts)
    if trend.kind == "converges":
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
        return st < sh, f"spread over seeds: first fifth {_fmt(sh)}, last fifth {_fmt(st)}"
    if trend.kind == "equals":
        data = sweep_data(results, fig)
        parts, ok = [], []
        for m in methods:
            d = data[data["method"] == m]
            for x, g in d.groupby(fig.x):
                target = float(x) * float(g["num_uavs"].iloc[0])
                y = float(g[trend.metric].mean())
                ok.append(abs(y - target) <= 0.1 * target)
                parts.append(f"{m}@{_fmt(x)}: {_fmt(y)} vs {_fmt(target)}")
        return (all(ok) if ok else None), "; ".join(parts)
    raise ValueError(f"Trend.kind = {trend.kind!r}; allowed: increases, decreases, lowest, "
                     "highest, rises, converges, equals")  # fmt: skip


def cost_table(results: pd.DataFrame, methods: tuple[str, ...]) -> str:
    """Table I: measured cost per training run and per decision, one row per method."""
    d = results[results["env_overrides"] == "{}"]
    d = d[d["scenario"] == "default"]
    lines = [
        "| method | training run (s, compile incl.) | env steps | env steps/s | decision (ms) "
        "| FLOPs / decision |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for m in methods:
        g = d[d["method"] == m]
        if g.empty:
            continue
        row = g.sort_values("seed").iloc[0]

        def get(c: str, r: pd.Series = row) -> float:
            v = r.get(c, float("nan"))
            return float(v) if v is not None and v == v else float("nan")

        train_s, steps = get("train_s"), get("env_steps")
        sps = steps / train_s if train_s == train_s and train_s > 0 else float("nan")
        lines.append(
            f"| {m} | {_fmt(train_s)} | {_fmt(steps)} | {_fmt(sps)} | "
            f"{_fmt(get('decision_ms'))} | {_fmt(get('decision_flops'))} |"
        )
    return "\n".join(lines)


def ablation_table(results: pd.DataFrame, fig: Figure) -> str:
    """One line per variant (numbered, in the declared order): each metric's mean over
    seeds +- its spread (the standard deviation over the seeds, as docs/learning.md's
    table)."""
    head = "| # | row | " + " | ".join(fig.metrics) + " |\n|---:|---|" + "---:|" * len(fig.metrics)
    lines = [head]
    for i, v in enumerate(fig.variants):
        rs = results[results["variant"] == v.name] if "variant" in results else results[:0]
        if rs.empty:
            continue
        cells = [f"{rs[k].mean():.3f} ± {np.std(rs[k].to_numpy(float)):.3f}" for k in fig.metrics]
        lines.append(f"| {i} | {v.name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ranking_table(results: pd.DataFrame, fig: Figure) -> str:
    """One line per method: each metric's mean over seeds with its 95 % bootstrap interval
    (`table.summary`); then the difference of means of each of `fig.comparisons` with its
    95 % interval (`stats.difference_interval`; an interval holding 0 is a tie)."""
    data = sweep_data(results, fig)
    head = "| method | " + " | ".join(f"{k} [95 %]" for k in fig.metrics) + " | seeds |"
    lines = [head, "|---|" + "---:|" * len(fig.metrics) + "---:|"]
    for m in fig.methods:
        d = data[data["method"] == m]
        if d.empty:
            continue
        cells = []
        for k in fig.metrics:
            r = table.summary(d, ["method"], k).iloc[0]
            cells.append(f"{_fmt(r['mean'])} [{_fmt(r['lo'])}, {_fmt(r['hi'])}]")
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {len(d)} |")
    diffs = ["", "| comparison | " + " | ".join(fig.metrics) + " |",
             "|---|" + "---:|" * len(fig.metrics)]  # fmt: skip
    for a, b in fig.comparisons:
        da, db = data[data["method"] == a], data[data["method"] == b]
        if da.empty or db.empty:
            continue
        cells = []
        for k in fig.metrics:
            d, lo, hi = stats.difference_interval(da[k].to_numpy(), db[k].to_numpy())
            cells.append(f"{d:+.4g} [{lo:+.4g}, {hi:+.4g}]" + (": tie" if lo <= 0 <= hi else ""))
        diffs.append(f"| {a} − {b} | " + " | ".join(cells) + " |")
    return "\n".join(lines + (diffs if len(diffs) > 3 else []))


def write_report(
    figs: list[Figure],
    results: pd.DataFrame,
    curves: pd.DataFrame,
    images: dict[str, Path | None],
    out: Path,
    header: str,
    frames: dict[str, tuple[pd.DataFrame, pd.DataFrame]] | None = None,
) -> Path:
    """`out/report.md`: per figure, the paper's trend (a study's claim), our figure, its
    table (cost, ablation, ranking) and each check. `frames`: each figure's own (results,
    curves), where they are not the whole `results` and `curves`."""
    lines = [f"# Reproduction report\n\n{header}\n", "| figure | check | holds | evidence |",
             "|---|---|---|---|"]  # fmt: skip
    body: list[str] = []
    for fig in figs:
        results_f, curves_f = (frames or {}).get(fig.id, (results, curves))
        said = "Claim" if fig.kind in STUDY_KINDS else "Paper"
        body += [f"\n## {fig.heading}\n", f"**{said}:** {fig.paper_trend}\n"]
        if fig.preset or fig.eval_split != EVAL_SPLIT:
            body.append(
                f"Preset `{fig.preset or 'as given'}`; evaluated on the {fig.eval_split} "
                "episodes.\n"
            )
        img = images.get(fig.id)
        if img is not None:
            body.append(f"![Fig. {fig.id}]({Path(img).name})\n")
        if fig.kind == "cost":
            body.append(cost_table(results_f, fig.methods) + "\n")
        if fig.kind == "ablation":
            body.append(ablation_table(results_f, fig) + "\n")
        if fig.kind == "ranking":
            body.append(ranking_table(results_f, fig) + "\n")
        for t in fig.trends:
            holds, ev = check(t, fig, results_f, curves_f)
            mark = {True: "yes", False: "**no**", None: "n/a"}[holds]
            body.append(f"- {t.text}: {mark} ({ev})")
            lines.append(f"| {fig.id} | {t.text} | {mark} | {ev} |")
    path = Path(out) / "report.md"
    path.write_text("\n".join(lines + body) + "\n")
    return path
