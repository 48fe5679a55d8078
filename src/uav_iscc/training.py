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
import functools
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

from uav_iscc.algos import registry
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
    run_dir: Path, cfg: registry.Config, params: EnvParams, seed: int, scenario: str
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


def read_config(run_dir: Path) -> tuple[registry.Config, EnvParams, int, str]:
    """(trainer config, env params, seed, scenario) of a run; the config class is the one
    of `train.algo` (a MAPPO variant or MADDPG), JSON lists restored to tuples."""
    doc = json.loads((Path(run_dir) / "config.json").read_text())
    train = doc["train"]
    cls = registry.config_class(train.get("algo", "atb-mappo"))
    for f in dataclasses.fields(cls):
        if isinstance(f.default, tuple) and f.name in train:
            train[f.name] = tuple(train[f.name])
    return cls(**train), EnvParams(**doc["env"]), doc["seed"], doc["scenario"]


@functools.lru_cache(maxsize=16)
def jitted_trainer(cfg: registry.Config) -> tuple[Any, Any]:
    """(init(key, params), update(runner, params)), jitted once per config.

    The EnvParams are an argument, so runs that differ only in non-static params (R_min,
    omega, ...) reuse one compilation.
    """
    init = jax.jit(lambda k, p: registry.make_trainer(cfg, p).init(k))
    update = jax.jit(lambda r, p: registry.make_trainer(cfg, p).update(r))
    return init, update


def load_run(run_dir: Path) -> tuple[registry.Config, EnvParams, Any, int, str]:
    """(cfg, params, runner, seed, scenario) of a run directory's latest checkpoint.

    The checkpoint template comes from `jax.eval_shape` of the trainer's init, so no
    initialisation is computed.
    """
    cfg, params, seed, scenario = read_config(run_dir)
    template = jax.eval_shape(
        lambda k: registry.make_trainer(cfg, params).init(k), jax.random.PRNGKey(0)
    )
    runner = load_checkpoint(run_dir, template)
    return cfg, params, jax.tree_util.tree_map(jax.numpy.asarray, runner), seed, scenario


def atomic_write(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, then rename over `path`."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_checkpoint(run_dir: Path, runner: Any) -> None:
    atomic_write(Path(run_dir) / CHECKPOINT, serialization.to_bytes(jax.device_get(runner)))


def load_checkpoint(run_dir: Path, template: Any) -> Any:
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
    cfg: registry.Config,
    params: EnvParams,
    run_dir: Path,
    seed: int,
    scenario: str = "custom",
    resume: bool = False,
    checkpoint_every: int = 10,
    progress: bool = True,
) -> Any:
    """Train (or resume) into run_dir; Ctrl-C writes a checkpoint before exiting.

    `cfg` is any registered trainer config (`registry.ALGOS`); the returned runner state
    has `.params` and `.update`.
    """
    from tqdm import tqdm

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    init, update = jitted_trainer(cfg)
    if resume:
        template = jax.eval_shape(init, jax.random.PRNGKey(seed), params)
        runner = jax.tree_util.tree_map(jax.numpy.asarray, load_checkpoint(run_dir, template))
        truncate_csv(run_dir / "metrics.csv", int(runner.update))
    else:
        runner = init(jax.random.PRNGKey(seed), params)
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
            runner, metrics = update(runner, params)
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
