"""Figures: UAV trajectories in the style of Fig. 11."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from uav_iscc.params import EnvParams


def draw_trajectories(ax: Any, traj: dict[str, Any], params: EnvParams, title: str = "") -> None:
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


def trajectory_plot(traj: dict[str, Any], params: EnvParams, path: Path, title: str = "") -> Path:
    """One trajectory figure in the style of Fig. 11 (see `draw_trajectories`)."""
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    draw_trajectories(ax, traj, params, title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def learning_curves(csv_path: Path, path: Path, title: str = "") -> Path:
    """MU and UAV reward per slot against env steps, from a run's metrics.csv."""
    import csv

    with open(csv_path) as fh:
        rows = list(csv.DictReader(fh))
    x = np.array([float(r["env_steps"]) for r in rows])
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    panels = [
        ("charts/reward_mu", "MU reward / slot"),
        ("charts/reward_uav", "UAV reward / slot"),
        ("env/objective", "weighted energy / slot"),
    ]
    for ax, (key, label) in zip(axes, panels, strict=True):
        ax.plot(x, [float(r[key]) for r in rows], lw=1.5)
        ax.set(xlabel="env steps", ylabel=label)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
