"""Figures: UAV trajectories in the style of Fig. 11, and learning curves over runs."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from uav_iscc import runlog, stats
from uav_iscc.design import EnvSpec


def draw_trajectories(ax: Any, traj: dict[str, Any], params: EnvSpec, title: str = "") -> None:
    """UAV paths (start o, end *), MU start and end positions, and sensing targets on `ax`."""
    uav = np.asarray(traj["uav_pos"])  # [T+1, M, 2]
    mu = np.asarray(traj["mu_pos"])  # [T+1, K, 2]
    tgt = np.asarray(traj["target_pos"])  # [M, 2]
    ax.scatter(mu[0, :, 0], mu[0, :, 1], s=12, c="0.6", label="MU start")
    ax.scatter(mu[-1, :, 0], mu[-1, :, 1], s=12, c="k", marker="x", label="MU end")
    colors = plt.cm.tab10(np.arange(uav.shape[1]) % 10)
    for m in range(uav.shape[1]):
        ax.plot(uav[:, m, 0], uav[:, m, 1], c=colors[m], lw=1.5)
        ax.scatter(*uav[0, m], c=[colors[m]], marker="o", s=40, edgecolor="k")
        ax.scatter(*uav[-1, m], c=[colors[m]], marker="*", s=120, edgecolor="k")
        ax.scatter(*tgt[m], c=[colors[m]], marker="^", s=60, edgecolor="k")
    ax.plot([], [], "k-", label="UAV path (o start, * end)")
    ax.scatter([], [], marker="^", c="w", edgecolor="k", label="sensing target")
    side = float(params.area_side_m)
    ax.set(xlim=(0, side), ylim=(0, side), xlabel="x (m)", ylabel="y (m)", aspect="equal")
    ax.set_title(title or f"M={params.num_uavs}, K={params.num_mus}")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)


def trajectory_plot(traj: dict[str, Any], params: EnvSpec, path: Path, title: str = "") -> Path:
    """One trajectory figure in the style of Fig. 11 (see `draw_trajectories`)."""
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    draw_trajectories(ax, traj, params, title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# Panels of `learning_curves`: (metrics.csv column, axis label).
CURVE_PANELS = (
    ("charts/reward_mu", "MU reward / slot"),
    ("charts/reward_uav", "UAV reward / slot"),
    ("env/objective", "weighted energy / slot (J)"),
    ("env/latency_violation", "late tasks (share)"),
    ("env/radar_violation", "radar misses (share)"),
)


def runs_matrix(
    tables: Sequence[Sequence[dict[str, str]]], key: str
) -> tuple[np.ndarray, np.ndarray]:
    """(env steps [n], values [runs, n]) of column `key`, row by row (update by update),
    cut to the shortest run."""
    n = min(len(t) for t in tables)
    x = np.array([float(r["env_steps"]) for r in tables[0][:n]])
    return x, np.array([[float(r[key]) for r in t[:n]] for t in tables])


def runs_band(
    tables: Sequence[Sequence[dict[str, str]]], key: str, smooth: int = 1
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(env steps, mean, lo, hi) of column `key` over runs (`runs_matrix`): at each step the
    mean over runs and its 95 % bootstrap interval (`stats.curve_stats`, the statistic of
    the reproduction's figures too; the point itself for one run). With `smooth` > 1 each
    point is first the mean over a window of that many updates, drawn at the window's
    mean env step."""
    import pandas as pd

    x, y = runs_matrix(tables, key)
    if smooth > 1 and len(x) >= smooth:
        w = np.ones(smooth) / smooth
        x = np.convolve(x, w, "valid")
        y = np.stack([np.convolve(v, w, "valid") for v in y])
    long = pd.DataFrame(
        {"run": np.repeat(np.arange(len(y)), len(x)), "env_steps": np.tile(x, len(y))}
    ).assign(metric=key, value=y.ravel())
    s = stats.curve_stats(long, key, by="metric").sort_values("env_steps")
    return x, s["mean"].to_numpy(), s["lo"].to_numpy(), s["hi"].to_numpy()


def learning_curves(
    csv_paths: Path | Sequence[Path], path: Path, title: str = "", smooth: int = 1
) -> Path:
    """`CURVE_PANELS` against env steps from one or several runs' metrics.csv: the mean
    over runs with its 95 % bootstrap interval as a band (`stats.interval`); with
    `smooth` > 1 each point is the mean over a window of that many updates, drawn at the
    window's mean env step. Columns a run did not log are skipped."""
    paths = [csv_paths] if isinstance(csv_paths, str | Path) else list(csv_paths)
    tables = [runlog.read(p) for p in paths]
    panels = [(k, lab) for k, lab in CURVE_PANELS if all(k in t[0] for t in tables)]
    fig, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.4), squeeze=False)
    for ax, (key, label) in zip(axes[0], panels, strict=True):
        x, mean, lo, hi = runs_band(tables, key, smooth)
        ax.plot(x, mean, lw=1.5)
        if len(tables) > 1:
            ax.fill_between(x, lo, hi, alpha=0.25)
        ax.set(xlabel="env steps", ylabel=label)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
