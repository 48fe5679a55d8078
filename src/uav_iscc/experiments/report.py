"""The Markdown report: each figure's checks (`checks.check`) and tables."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from uav_iscc import stats
from uav_iscc.experiments.checks import check, fmt, verdict
from uav_iscc.experiments.figures import sweep_data
from uav_iscc.experiments.specs import EVAL_SPLIT, STUDY_KINDS, Figure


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
            f"| {m} | {fmt(train_s)} | {fmt(steps)} | {fmt(sps)} | "
            f"{fmt(get('decision_ms'))} | {fmt(get('decision_flops'))} |"
        )
    return "\n".join(lines)


# The ratios to the proposed algorithm that Sec. III's complexity paragraph states at
# K = 10, W = 8 (CNN-LSTM-Net "about 20 times", WMMSE 500, SCA 6.4e4).
PAPER_RATIOS = {"CNN-LSTM-Net": 20.0, "WMMSE": 500.0, "SCA": 6.4e4}


def complexity_counts(
    K: int = 10, W: int = 8, L: int = 1, Pec: int = 5, V: int = 64,
    layers: tuple[int, ...] = (18, 64, 128, 10), Epl: int = 200,
) -> dict[str, float]:  # fmt: skip
    """Table I's formulas per training iteration (each has the factor Mte, which cancels in
    a ratio): WMMSE 2K^2W^3 + 2K^3 + K^(1/2)(4K+W)(3K+W)^2 + 6K^2; SCA
    sqrt(WL+K)(W^6K^3 + W^4L^2K + K^3); the proposed Pec I^2 V + Epl sum_{i=2}^{I-1}
    (C_{i-1}C_i + C_iC_{i+1}) with C_1..C_I = `layers` (I of them). CNN-LSTM-Net's formula
    uses symbols the paper does not give values for (N_e, a_i, b_i, s_i, G_1, G_2): not
    computed. Defaults: the paper's K = 10, W = 8, Epl = 200 and V = 64 (Table III); Pec =
    5 (our PPO epochs; the paper gives none); L = 1 (not given); the MU actor's layers at
    K = 10, M = 5: input 18 (`observations.obs_sizes`), hidden 64 and 128 (Table III),
    output M + 1 association logits + 2 x 2 Beta parameters = 10."""
    I = len(layers)  # the paper's symbol
    mlp = sum(layers[i - 1] * layers[i] + layers[i] * layers[i + 1] for i in range(1, I - 1))
    return {
        "WMMSE": 2 * K**2 * W**3 + 2 * K**3 + math.sqrt(K) * (4 * K + W) * (3 * K + W) ** 2
        + 6 * K**2,
        "SCA": math.sqrt(W * L + K) * (W**6 * K**3 + W**4 * L**2 * K + K**3),
        "proposed": Pec * I**2 * V + Epl * mlp,
        "proposed, one decision (the MLP sum)": float(mlp),
    }  # fmt: skip


def complexity_table(results: pd.DataFrame | None = None, **kw: Any) -> str:
    """Table I: each formula's count per training iteration at the paper's K = 10, W = 8
    (`complexity_counts`), its ratio to the proposed algorithm's and the paper's stated
    ratio; then the formula's cost of one decision beside the measured FLOPs of one
    ATB-MAPPO decision (`decision_flops` of `results`, all agents of the default scenario)."""
    n = complexity_counts(**kw)
    lines = ["| algorithm | count per iteration (Table I) | ratio to proposed | paper's ratio |",
             "|---|---:|---:|---:|"]  # fmt: skip
    for name in ("WMMSE", "SCA"):
        lines.append(f"| {name} | {n[name]:.4g} | {n[name] / n['proposed']:.4g} | "
                     f"{PAPER_RATIOS[name]:.4g} |")  # fmt: skip
    lines += [
        f"| CNN-LSTM-Net | not computable (symbols without values) | – | "
        f"{PAPER_RATIOS['CNN-LSTM-Net']:.4g} |",
        f"| proposed | {n['proposed']:.4g} | 1 | 1 |",
    ]
    flops = float("nan")
    if results is not None and not results.empty and "decision_flops" in results:
        d = results[(results["method"] == "atb-mappo") & (results["env_overrides"] == "{}")]
        d = d[d["scenario"] == "default"]
        if not d.empty:
            flops = float(d.sort_values("seed")["decision_flops"].iloc[0])
    one = n["proposed, one decision (the MLP sum)"]
    lines.append(
        f"\nOne decision: Table I's MLP sum {one:.4g} (multiply-adds of one MU actor at "
        f"K = 10); measured ATB-MAPPO decision (every agent, default scenario): "
        f"{fmt(flops)} FLOPs."
    )
    return "\n".join(lines)


def ablation_table(results: pd.DataFrame, fig: Figure) -> str:
    """One line per variant (numbered, in the declared order), and per method where the
    figure has several: each metric's mean over seeds +- its spread (the standard
    deviation over the seeds, as docs/learning.md's table)."""
    several = len(fig.methods) > 1
    cols = "| # | row | method | " if several else "| # | row | "
    rule = "|---:|---|---|" if several else "|---:|---|"
    lines = [cols + " | ".join(fig.metrics) + " |\n" + rule + "---:|" * len(fig.metrics)]
    for i, v in enumerate(fig.variants):
        rv = results[results["variant"] == v.name] if "variant" in results else results[:0]
        for m in fig.methods:
            rs = rv[rv["method"] == m]
            if rs.empty:
                continue
            cells = [f"{rs[k].mean():.3f} ± {np.std(rs[k].to_numpy(float)):.3f}"
                     for k in fig.metrics]  # fmt: skip
            name = f"{v.name} | {m}" if several else v.name
            lines.append(f"| {i} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def ranking_table(results: pd.DataFrame, fig: Figure) -> str:
    """One line per method: each metric's mean over seeds with its 95 % bootstrap interval
    (`stats.summary`); then the difference of means of each of `fig.comparisons` with its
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
            r = stats.summary(d, ["method"], k).iloc[0]
            cells.append(f"{fmt(r['mean'])} [{fmt(r['lo'])}, {fmt(r['hi'])}]")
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
    trajectories: dict[str, dict[str, dict]] | None = None,
) -> Path:
    """`out/report.md`: per figure, the paper's trend (a study's claim), our figure, its
    table (cost, ablation, ranking) and each check. `frames`: each figure's own (results,
    curves), where they are not the whole `results` and `curves`; `trajectories`: each
    figure's scenario -> trajectory (Fig. 11's check)."""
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
            body.append(complexity_table(results_f) + "\n")
        if fig.kind in ("ablation", "budget"):
            body.append(ablation_table(results_f, fig) + "\n")
        if fig.kind == "ranking":
            body.append(ranking_table(results_f, fig) + "\n")
        for t in fig.trends:
            holds, ev = check(t, fig, results_f, curves_f, (trajectories or {}).get(fig.id))
            mark = verdict(holds)
            body.append(f"- {t.text}: {mark} ({ev})")
            lines.append(f"| {fig.id} | {t.text} | {mark} | {ev} |")
    path = Path(out) / "report.md"
    path.write_text("\n".join(lines + body) + "\n")
    return path
