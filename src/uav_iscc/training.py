"""Training runs on disk: run directories, CSV + TensorBoard logs, atomic checkpoints, resume.

A run directory holds:
    config.json       full environment and trainer configuration, versions, git sha
    metrics.csv       one row per update (appended on resume)
    tb/               TensorBoard event files
    checkpoint.msgpack  latest RunnerState (flax msgpack, no pickle), written atomically
The update is jitted once; the host loop logs and checkpoints between updates, so a run
resumed from its checkpoint replays the same key stream and ends with the same parameters
as an uninterrupted run.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

from uav_iscc.algos import mappo
from uav_iscc.params import EnvParams

CHECKPOINT = "checkpoint.msgpack"


def git_sha() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            cwd=Path(__file__).resolve().parent,
            timeout=5,
        )
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def versions() -> dict[str, str]:
    import flax
    import optax

    import uav_iscc

    return {
        "uav_iscc": uav_iscc.__version__,
        "jax": jax.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def env_params_dict(p: EnvParams) -> dict[str, Any]:
    return {f.name: getattr(p, f.name) for f in dataclasses.fields(p)}


def write_config(
    run_dir: Path, cfg: mappo.MAPPOConfig, params: EnvParams, seed: int, scenario: str
) -> None:
    doc = {
        "scenario": scenario,
        "seed": seed,
        "train": dataclasses.asdict(cfg),
        "env": env_params_dict(params),
        "versions": versions(),
        "git_sha": git_sha(),
    }
    atomic_write(run_dir / "config.json", json.dumps(doc, indent=2).encode())


def read_config(run_dir: Path) -> tuple[mappo.MAPPOConfig, EnvParams, int, str]:
    doc = json.loads((Path(run_dir) / "config.json").read_text())
    train = doc["train"]
    train["hidden"] = tuple(train["hidden"])
    return mappo.MAPPOConfig(**train), EnvParams(**doc["env"]), doc["seed"], doc["scenario"]


def atomic_write(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, then rename over `path`."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_checkpoint(run_dir: Path, runner: mappo.RunnerState) -> None:
    atomic_write(Path(run_dir) / CHECKPOINT, serialization.to_bytes(jax.device_get(runner)))


def load_checkpoint(run_dir: Path, template: mappo.RunnerState) -> mappo.RunnerState:
    data = (Path(run_dir) / CHECKPOINT).read_bytes()
    return serialization.from_bytes(template, data)


class Logger:
    """CSV + TensorBoard, one row per update."""

    def __init__(self, run_dir: Path, resume: bool) -> None:
        from tensorboardX import SummaryWriter

        self.path = Path(run_dir) / "metrics.csv"
        self.resume = resume and self.path.exists()
        self.fields: list[str] | None = None
        if self.resume:
            with open(self.path) as fh:
                self.fields = next(csv.reader(fh))
        self.tb = SummaryWriter(str(Path(run_dir) / "tb"))

    def log(self, step: int, row: dict[str, float]) -> None:
        if self.fields is None:
            self.fields = list(row)
            with open(self.path, "w", newline="") as fh:
                csv.writer(fh).writerow(self.fields)
        with open(self.path, "a", newline="") as fh:
            csv.writer(fh).writerow([row.get(k, "") for k in self.fields])
        for k, v in row.items():
            if "/" in k:
                self.tb.add_scalar(k, v, step)

    def close(self) -> None:
        self.tb.close()


def truncate_csv(path: Path, max_update: int) -> None:
    """Drop rows logged after the checkpoint (an interrupted run may have logged more)."""
    if not path.exists():
        return
    with open(path) as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    head, body = rows[0], rows[1:]
    col = head.index("update")
    body = [r for r in body if int(float(r[col])) <= max_update]
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows([head, *body])


def train_run(
    cfg: mappo.MAPPOConfig,
    params: EnvParams,
    run_dir: Path,
    seed: int,
    scenario: str = "custom",
    resume: bool = False,
    checkpoint_every: int = 10,
    progress: bool = True,
) -> mappo.RunnerState:
    """Train (or resume) into run_dir; Ctrl-C writes a checkpoint before exiting."""
    from tqdm import tqdm

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    trainer = mappo.make_trainer(cfg, params)
    init = jax.jit(trainer.init)
    update = jax.jit(trainer.update)
    runner = init(jax.random.PRNGKey(seed))
    if resume:
        runner = load_checkpoint(run_dir, runner)
        truncate_csv(run_dir / "metrics.csv", int(runner.update))
    else:
        write_config(run_dir, cfg, params, seed, scenario)
    logger = Logger(run_dir, resume)
    start = int(runner.update)
    steps_per_update = cfg.num_envs * cfg.rollout_steps
    bar = tqdm(
        total=cfg.num_updates, initial=start, disable=not progress, unit="upd", dynamic_ncols=True
    )
    t_last = time.perf_counter()
    try:
        for _ in range(start, cfg.num_updates):
            runner, metrics = update(runner)
            metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            now = time.perf_counter()
            sps = steps_per_update / max(now - t_last, 1e-9)
            t_last = now
            u = int(runner.update)
            row = {"update": u, "env_steps": u * steps_per_update, "charts/SPS": sps, **metrics}
            logger.log(u * steps_per_update, row)
            bar.set_postfix(
                SPS=f"{sps:,.0f}",
                mu=f"{metrics['charts/reward_mu']:.3f}",
                uav=f"{metrics['charts/reward_uav']:.3f}",
            )
            bar.update(1)
            if u % checkpoint_every == 0 or u == cfg.num_updates:
                save_checkpoint(run_dir, runner)
    except KeyboardInterrupt:
        save_checkpoint(run_dir, runner)
        bar.close()
        logger.close()
        print(
            f"\ninterrupted: checkpoint at update {int(runner.update)} in {run_dir}; "
            f"continue with: uav-iscc train --resume {run_dir}"
        )
        raise
    bar.close()
    logger.close()
    return runner
