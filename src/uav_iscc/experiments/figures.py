"""Draw each declared figure from the tidy tables: the mean over seeds with its 95 %
bootstrap interval as a band (`stats.curve_stats`, `table.sweep`)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from uav_iscc import plots, scenarios, stats
from uav_iscc.experiments import table
from uav_iscc.experiments.specs import STUDY_KINDS, Figure

LABELS = {
    "charts/reward_mu": "MU reward per slot",
    "charts/reward_uav": "UAV reward per slot",
    "weighted_energy_per_slot": "weighted energy per slot",
    "mu_energy_per_slot_J": "MU energy per slot (J)",
    "uav_energy_per_slot_J": "UAV energy per slot (J)",
    "total_radar_rate_bps": "total radar rate (bit/s)",
    "env/objective": "weighted energy / slot (J), training",
    "env/latency_violation": "late tasks (share), training",
    "env/radar_violation": "radar misses (share), training",
}


def of_figure(df: pd.DataFrame, names: dict[str, str]) -> pd.DataFrame:
    """The rows of `df` whose trial is one of a figure's (`names`: trial_id -> variant
    name, `Figure.variant_trials`), with the column "variant"."""
    if df.empty:
        return df
    keep = df[df["trial_id"].isin(names)]
    return keep.assign(variant=keep["trial_id"].map(names))


def _select(df: pd.DataFrame, fig: Figure) -> pd.DataFrame:
    """The rows of `df` that belong to `fig`: its methods, scenarios, and x and variant
    overrides."""
    allowed = ({fig.x} if fig.x else set()).union(*(v.env for v in fig.variants))
    overrides = df["env_overrides"].map(lambda s: set(json.loads(s)) <= allowed)
    keep = df["method"].isin(fig.methods) & df["scenario"].isin(fig.scenarios) & overrides
    return df[keep]


def sweep_data(results: pd.DataFrame, fig: Figure) -> pd.DataFrame:
    """The results rows of a sweep figure, with the swept value in column `fig.x`."""
    return _select(results, fig)


def curve_data(curves: pd.DataFrame, fig: Figure) -> pd.DataFrame:
    return _select(curves, fig) if not curves.empty else curves


def _band(ax, s: pd.DataFrame, x: str, label: str, alpha: float = 0.2, **style) -> None:
    """The mean over seeds with its 95 % interval as a band (`table.sweep` columns)."""
    xs = s[x].to_numpy()
    marker = "o" if len(xs) < 12 else None
    (line,) = ax.plot(xs, s["mean"], marker=marker, lw=1.6, label=label, **style)
    ax.fill_between(xs, s["lo"], s["hi"], color=line.get_color(), alpha=alpha)


def _row_curves(ax, c: pd.DataFrame, fig: Figure, metric: str) -> None:
    """One band per row of a study (`STUDY_KINDS`): its variants (numbered as in the report's
    table), or else its methods; neighbouring rows differ in colour and dash. A study of
    variants and several methods (the budget study) has a colour per method and a dash per
    variant."""
    by = "variant" if fig.variants else "method"
    names = [v.name for v in fig.variants] if fig.variants else list(fig.methods)
    if fig.variants and len(fig.methods) > 1:
        tab = plt.get_cmap("tab10")(np.arange(len(fig.methods)))
        rows = [((m, n), f"{m}, {n}", tab[j], i) for j, m in enumerate(fig.methods)
                for i, n in enumerate(names)]  # fmt: skip
    else:
        turbo = plt.get_cmap("turbo")(np.linspace(0.05, 0.95, len(names)))
        rows = [((None, n), f"{i}. {n}" if fig.variants else n, turbo[i], i)
                for i, n in enumerate(names)]  # fmt: skip
    if c.empty or by not in c.columns:
        return
    for (method, name), label, color, dash in rows:
        pick = c[by] == name
        if method is not None:
            pick &= c["method"] == method
        s = stats.curve_stats(c[pick], metric, by)
        if not s.empty:
            _band(ax, s, "env_steps", label, 0.1, color=color, ls=("-", "--", ":")[dash % 3])
    if metric == "env/objective":
        ax.set_yscale("log")


def _focus(ax, late: list) -> None:
    """Zoom the y axis onto the means after the first fifth of training, so that one
    method's early excursion (MADDPG's warmup) does not flatten the others."""
    vals = np.concatenate([np.asarray(v, float) for v in late]) if late else np.array([])
    if vals.size:
        lo, hi = float(vals.min()), float(vals.max())
        pad = 0.15 * max(hi - lo, 1e-3)
        ax.set_ylim(lo - pad, hi + pad)


def draw(
    fig: Figure, results: pd.DataFrame, curves: pd.DataFrame, out: Path, trajs: dict
) -> Path | None:
    """Write `out/fig<id>.png`; `trajs` maps scenario -> trajectory for Fig. 11."""
    path = Path(out) / f"fig{fig.id}.png"
    if fig.kind == "cost":
        return None
    if fig.kind == "trajectories":
        n = len(fig.scenarios)
        f, axes = plt.subplots(1, n, figsize=(4.6 * n, 4.6))
        for ax, (i, s) in zip(np.atleast_1d(axes), enumerate(fig.scenarios), strict=True):
            if s in trajs:
                plots.draw_trajectories(ax, trajs[s], scenarios.get(s), f"({'abcd'[i]}) {s}")
            else:
                ax.set_title(f"({'abcd'[i]}) {s}: no result")
    else:
        panels = fig.curves if fig.kind in STUDY_KINDS else fig.metrics
        n = len(panels)
        f, axes = plt.subplots(1, n, figsize=(5.2 * n, 3.8), squeeze=False)
        for ax, metric in zip(axes[0], panels, strict=True):
            if fig.kind == "sweep":
                data = sweep_data(results, fig)
                for method in fig.methods:
                    s = table.sweep(data[data["method"] == method], fig.x, metric)
                    if not s.empty:
                        _band(ax, s, fig.x, method)
                for t in fig.trends:  # the reference line of an "equals M x" trend
                    if t.kind == "equals" and t.metric == metric and not data.empty:
                        xs = np.sort(data[fig.x].unique())
                        m = float(data["num_uavs"].iloc[0])
                        ax.plot(xs, m * xs, "k--", lw=1, label=f"{m:g} x {fig.x}")
                ax.set_xlabel(fig.x_label or fig.x)
                if fig.log_x:
                    ax.set_xscale("log")
            elif fig.kind == "curves":
                c = curve_data(curves, fig)
                late = []
                for method in fig.methods:
                    s = stats.curve_stats(c[c["method"] == method], metric)
                    if not s.empty:
                        _band(ax, s, "env_steps", method)
                        late.append(s["mean"][s["env_steps"] >= 0.2 * s["env_steps"].max()])
                _focus(ax, late)
                ax.set_xlabel("env steps")
            elif fig.kind == "seeds":
                c = curve_data(curves, fig)
                c = c[c["metric"] == metric]
                for seed, g in c.groupby("seed"):
                    ax.plot(g["env_steps"], g["value"], lw=1.4, label=f"seed {seed}")
                ax.set_xlabel("env steps")
            elif fig.kind in STUDY_KINDS:
                _row_curves(ax, curve_data(curves, fig), fig, metric)
                ax.set_xlabel("env steps")
            ax.set_ylabel(LABELS.get(metric, metric))
            ax.grid(alpha=0.3)
            if fig.kind not in STUDY_KINDS:
                ax.legend(fontsize=7)
    f.suptitle(fig.heading, fontsize=10)
    if fig.kind in STUDY_KINDS:  # one legend for the panels, right of them
        f.legend(*axes[0][0].get_legend_handles_labels(), loc="center right", fontsize=7)
        f.tight_layout(rect=(0, 0, 0.78, 1))
    else:
        f.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    f.savefig(path, dpi=110)
    plt.close(f)
    return path
