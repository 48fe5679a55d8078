"""Training runs on disk: run directories, CSV + TensorBoard logs, atomic checkpoints, resume.

A run directory holds:
    config.json         full environment and trainer configuration, preset, versions, git sha
    metrics.csv         one row per update (appended on resume; `runlog`)
    tb/                 TensorBoard event files
    checkpoint.msgpack  latest runner state (flax msgpack, no pickle) behind a header with
                        its SHA-256, length and array shapes; written atomically, refused
                        on load if it is truncated, corrupted or not what config.json builds
The update is jitted once; the host loop logs and checkpoints between updates, so a run
resumed from its checkpoint replays the same key stream and ends with the same weights
as an uninterrupted run. SIGINT and SIGTERM write a checkpoint of the last finished
update before the process exits.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import platform
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jax
import numpy as np
from flax import serialization

from uav_iscc import design, runlog
from uav_iscc.algos import registry
from uav_iscc.design import EnvSpec

CHECKPOINT = "checkpoint.msgpack"
CONFIG = "config.json"
MAGIC = b"UAVISCC-CKPT-1\n"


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


def write_config(
    run_dir: Path,
    cfg: registry.Config,
    params: EnvSpec,
    seed: int,
    scenario: str,
    preset: str = "paper",
) -> None:
    model, design_fields = design.to_dicts(params)
    doc = {
        "scenario": scenario,
        "seed": seed,
        "preset": preset,
        "train": dataclasses.asdict(cfg),
        "env": model,
        "design": design_fields,
        "versions": versions(),
        "git_sha": git_sha(),
    }
    atomic_write(run_dir / CONFIG, json.dumps(doc, indent=2).encode())


def _config_doc(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run directory (no {CONFIG})")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path} is not valid JSON: {e}") from None


def read_config(run_dir: Path) -> tuple[registry.Config, EnvSpec, int, str]:
    """(trainer config, env params, seed, scenario) of a run; the config class is the one
    of `train.algo` (a MAPPO variant or MADDPG), JSON lists restored to tuples."""
    doc = _config_doc(run_dir)
    try:
        train = dict(doc["train"])
        cls = registry.config_class(train["algo"])
        for f in dataclasses.fields(cls):
            if isinstance(f.default, tuple) and f.name in train:
                train[f.name] = tuple(train[f.name])
        env = design.spec(**doc["env"], **doc.get("design", {}))
        return cls(**train), env, doc["seed"], doc["scenario"]
    except (KeyError, TypeError) as e:
        raise ValueError(f"{Path(run_dir) / CONFIG} does not describe a run: {e}") from None


def read_preset(run_dir: Path) -> str:
    """The preset a run was started with."""
    try:
        return _config_doc(run_dir)["preset"]
    except KeyError:
        raise ValueError(f"{Path(run_dir) / CONFIG} names no preset") from None


@functools.lru_cache(maxsize=16)
def _jitted(key: registry.Config) -> tuple[Any, Any]:
    init = jax.jit(lambda k, p, h: registry.make_trainer(key, p).init(k, h))
    update = jax.jit(lambda r, p: registry.make_trainer(key, p).update(r))
    return init, _StoredUpdate(update, key)


@functools.cache
def _source_digest() -> str:
    """SHA-256 of the package's source: a stored program is valid only for this code."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return h.hexdigest()


def stored_programs_dir() -> Path | None:
    """Where `_StoredUpdate` keeps exported programs: `uav_iscc-programs` in the persistent
    compilation cache's directory (None, nothing stored, when that cache is off)."""
    cache = jax.config.jax_compilation_cache_dir
    return Path(cache) / "uav_iscc-programs" if cache else None


class _StoredUpdate:
    """`update(runner, params)`, run through a `jax.export` of its program that is kept on
    disk beside the persistent compilation cache (`<cache>/uav_iscc-programs`).

    The compilation cache skips only XLA's compile: every fresh process still traced and
    lowered the update, about 5 s for a tiny trainer (BENCHMARKS.md, "Cold start"). A
    stored program is keyed by the trainer's compile key, the runner's and the params'
    structure and shapes, the JAX version, XLA_FLAGS and a digest of this package's
    source, so a later process (a resumed run, a reproduction worker) deserialises it
    instead. Every process runs the exported program, the one that was stored or the one
    it has just exported, so all of them compute the same bits, and those are the plain
    jitted update's (`tests/test_training.py`). Without a cache directory, or if the
    export fails, it is the plain jitted update.
    """

    def __init__(self, update: Any, key: registry.Config) -> None:
        self._update, self._key = update, key
        self._programs: dict[Any, Any] = {}

    def __call__(self, runner: Any, params: EnvSpec) -> tuple[Any, dict]:
        leaves, tree = jax.tree_util.tree_flatten((runner, params))
        sig = (tree, _avals(leaves))
        if sig not in self._programs:
            self._programs[sig] = self._program(runner, leaves, tree, sig[1])
        program = self._programs[sig]
        return self._update(runner, params) if program is None else program(leaves)

    def path(self, tree: Any, avals: tuple) -> Path | None:
        """The stored program's path without suffix (None when nothing is stored)."""
        where = stored_programs_dir()
        if where is None:
            return None
        ident = repr((self._key, str(tree), [str(a) for a in avals], jax.__version__,
                      os.environ.get("XLA_FLAGS", ""), _source_digest()))  # fmt: skip
        return where / hashlib.sha256(ident.encode()).hexdigest()

    def _program(self, runner: Any, leaves: list, tree: Any, avals: tuple) -> Any:
        path = self.path(tree, avals)
        if path is None:
            return None
        try:
            exported = jax.export.deserialize(bytearray(path.with_suffix(".bin").read_bytes()))
            names = json.loads(path.with_suffix(".json").read_text())
        except Exception:  # not stored yet, or a damaged file (any decoding error): export
            try:
                exported, names = self._export(leaves, tree)
            except Exception:  # e.g. no flatbuffers installed: the plain jitted update
                return None
            if exported is None:
                return None
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(path.with_suffix(".json"), json.dumps(names).encode())
            atomic_write(path.with_suffix(".bin"), bytes(exported.serialize()))
        out_tree = jax.tree_util.tree_structure((runner, dict.fromkeys(names, 0)))
        call, device = jax.jit(exported.call), jax.devices()[0]
        # Committed inputs, like the program's outputs: the first runner (uncommitted, from
        # init) and the later ones then hit the same compiled call.
        return lambda leaves: jax.tree_util.tree_unflatten(
            out_tree, call(*jax.device_put(leaves, device))
        )

    def _export(self, leaves: list, tree: Any) -> tuple[Any, list[str]]:
        """(Exported of the update on flat leaves, its metric names), or None if its
        output is not (a runner like the input, a dict of metrics)."""
        out: dict[str, Any] = {}

        def flat(*xs: Any) -> list:
            res = self._update(*jax.tree_util.tree_unflatten(tree, xs))
            out["tree"], out["names"] = jax.tree_util.tree_structure(res), sorted(res[1])
            return jax.tree_util.tree_leaves(res)

        exported = jax.export.export(jax.jit(flat))(*_avals(leaves))
        runner = jax.tree_util.tree_unflatten(tree, leaves)[0]
        expect = jax.tree_util.tree_structure((runner, dict.fromkeys(out["names"], 0)))
        return (exported if out["tree"] == expect else None), out["names"]


def _avals(leaves: list) -> tuple:
    """Shape and dtype of each leaf, weak types made strong: the program is exported for
    strong types, so Python-float params (weakly typed) and arrays of the same dtype
    share it. Every leaf is float32 or an integer, so weak and strong typing promote
    alike (the bits equal the plain update's, BENCHMARKS.md "Cold start")."""
    return tuple(jax.ShapeDtypeStruct(np.shape(x), jax.numpy.result_type(x)) for x in leaves)


def jitted_trainer(cfg: registry.Config) -> tuple[Any, Any]:
    """(init(key, params), update(runner, params)), compiled once per (algorithm, shapes).

    The env spec is an argument and the numeric hyperparameters (`cfg.hyper()`) live in
    the runner state, so runs that differ only in non-static params (R_min, omega, ...), in
    learning rates, coefficients or `total_steps` share one compilation
    (`cfg.compile_key()`).
    """
    init, update = _jitted(cfg.compile_key())
    hyper = cfg.hyper()
    return (lambda k, p: init(k, p, hyper)), update


def runner_template(cfg: registry.Config, params: EnvSpec) -> Any:
    """The runner state's structure, shapes and dtypes (`jax.eval_shape`, nothing computed)."""
    return jax.eval_shape(
        lambda k: registry.make_trainer(cfg, params).init(k, cfg.hyper()), jax.random.PRNGKey(0)
    )


def load_run(run_dir: Path) -> tuple[registry.Config, EnvSpec, Any, int, str]:
    """(cfg, params, runner, seed, scenario) of a run directory's latest checkpoint."""
    cfg, params, seed, scenario = read_config(run_dir)
    runner = load_checkpoint(run_dir, runner_template(cfg, params))
    return cfg, params, jax.tree_util.tree_map(jax.numpy.asarray, runner), seed, scenario


def atomic_write(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, then rename over `path`.
    The temporary file is this process's own, so concurrent writers of one path (two
    processes storing the same update program) never write into each other's."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _shapes(tree: Any) -> list[list[Any]]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [[jax.tree_util.keystr(p), list(np.shape(x)), str(np.asarray(x).dtype)]
            for p, x in leaves]  # fmt: skip


def _template_shapes(template: Any) -> list[list[Any]]:
    leaves, _ = jax.tree_util.tree_flatten_with_path(template)
    return [[jax.tree_util.keystr(p), list(x.shape), str(x.dtype)] for p, x in leaves]


def _state_dict(runner: Any) -> Any:
    """The runner's state dict without its fields that hold None (MAPPO's `lagrange` under
    "penalty"): a checkpoint holds arrays only, and `_restore` puts the Nones back."""
    d = serialization.to_state_dict(runner)
    return {k: v for k, v in d.items() if v is not None} if isinstance(d, dict) else d


def _restore(template: Any, payload: bytes) -> Any:
    """`serialization.from_bytes` of a `_state_dict` payload: the fields that hold None in
    `template` and are not stored come back as None."""
    state = serialization.msgpack_restore(payload)
    if isinstance(state, dict) and hasattr(template, "_asdict"):
        state = {**{k: None for k, v in template._asdict().items() if v is None}, **state}
    return serialization.from_state_dict(template, state)


def save_checkpoint(run_dir: Path, runner: Any) -> None:
    """The runner state behind a header: MAGIC, then one JSON line with the payload's
    SHA-256 and length, the update count and every array's path, shape and dtype."""
    host = jax.device_get(runner)
    payload = serialization.msgpack_serialize(_state_dict(host), in_place=True)  # as to_bytes
    header = {
        "sha256": hashlib.sha256(payload).hexdigest(),
        "bytes": len(payload),
        "update": int(np.asarray(host.update)),
        "shapes": _shapes(host),
    }
    line = json.dumps(header, separators=(",", ":")).encode() + b"\n"
    atomic_write(Path(run_dir) / CHECKPOINT, MAGIC + line + payload)


def _read_checkpoint(run_dir: Path) -> tuple[dict[str, Any], bytes]:
    path = Path(run_dir) / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} has no checkpoint ({CHECKPOINT}); train it first")
    data = path.read_bytes()
    if not data.startswith(MAGIC):
        raise ValueError(f"{path} is not a uav-iscc checkpoint (bad header)")
    end = data.find(b"\n", len(MAGIC))
    try:
        header = json.loads(data[len(MAGIC) : end])
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise ValueError(f"{path} is corrupted (unreadable header)") from None
    payload = data[end + 1 :]
    if len(payload) != header.get("bytes") or hashlib.sha256(payload).hexdigest() != header.get(
        "sha256"
    ):
        raise ValueError(
            f"{path} is truncated or corrupted: {len(payload)} bytes, header says "
            f"{header.get('bytes')} with another SHA-256"
        )
    return header, payload


def check_checkpoint(run_dir: Path) -> int:
    """Verify a run's checkpoint (header, digest, length) without loading it; returns its
    update count."""
    header, _ = _read_checkpoint(run_dir)
    return int(header["update"])


def load_checkpoint(run_dir: Path, template: Any) -> Any:
    """The checkpoint's runner state, checked against its digest and length and against
    the shapes of `template` (`runner_template` of the run's config.json); ValueError
    naming the file otherwise."""
    header, payload = _read_checkpoint(run_dir)
    want = _template_shapes(template)
    if header["shapes"] != want:
        bad = next((h, w) for h, w in zip(header["shapes"], want, strict=False) if h != w)
        raise ValueError(
            f"{Path(run_dir) / CHECKPOINT} does not match its config: saved {bad[0]}, "
            f"the config builds {bad[1]}"
            if len(header["shapes"]) == len(want)
            else f"{Path(run_dir) / CHECKPOINT} does not match its config: "
            f"{len(header['shapes'])} arrays saved, the config builds {len(want)}"
        )
    return _restore(template, payload)


class Logger:
    """`runlog` (metrics.csv) + TensorBoard, one row per update."""

    def __init__(self, run_dir: Path, resume: bool) -> None:
        from tensorboardX import SummaryWriter

        self.path = Path(run_dir) / runlog.FILE
        self.fields: list[str] | None = None
        if resume and self.path.exists():
            rows = runlog.read(self.path)
            self.fields = list(rows[0]) if rows else None
        self.tb = SummaryWriter(str(Path(run_dir) / "tb"))

    def log(self, step: int, row: dict[str, float]) -> None:
        if self.fields is None:
            self.fields = list(row)
            runlog.start(self.path, self.fields)
        runlog.append(self.path, self.fields, row)
        for k, v in row.items():
            if "/" in k and np.isfinite(v):
                self.tb.add_scalar(k, v, step)

    def close(self) -> None:
        self.tb.close()


class TrainingInterruptedError(Exception):
    """SIGINT or SIGTERM during training; a checkpoint of the last update was written."""

    def __init__(self, signum: int, message: str = "") -> None:
        super().__init__(message or f"signal {signum}")
        self.signum = signum


class _Signals:
    """SIGINT and SIGTERM set a flag that the training loop reads between updates.

    The handler never raises: an exception thrown into arbitrary code (the TensorBoard
    writer's queue, a checkpoint being written, a JAX dispatch) can leave a lock held and
    hang the clean-up (CI saw `uav-iscc train` stuck after SIGINT). A running XLA call is
    not interrupted either way, so the flag costs nothing. A second signal while the first
    is pending raises at once, for a user who does not want to wait for a long update.
    """

    def __init__(self) -> None:
        self.signum: int | None = None

    def _handler(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise TrainingInterruptedError(signum)
        self.signum = signum

    @contextlib.contextmanager
    def installed(self) -> Iterator[_Signals]:
        old = {}
        try:
            for s in (signal.SIGINT, signal.SIGTERM):
                old[s] = signal.signal(s, self._handler)
        except ValueError:  # not the main thread (e.g. a worker thread): leave them alone
            old = {}
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)


# Progress-bar fields: (label, metric, format); the ones a trainer does not log are skipped.
PROGRESS = (
    ("mu", "charts/reward_mu", ".3f"),
    ("uav", "charts/reward_uav", ".3f"),
    ("obj", "env/objective", ".2f"),
    ("late", "env/latency_violation", ".1%"),
    ("kl", "diagnostics/approx_kl_mu", ".3f"),
    ("ev_mu", "diagnostics/explained_variance_mu", ".2f"),
    ("ev_uav", "diagnostics/explained_variance_uav", ".2f"),
)


def progress_fields(metrics: dict[str, float], sps: float) -> dict[str, str]:
    """The progress bar's postfix: steps/s, both rewards, objective, lateness, KL and the
    critics' explained variance."""
    out = {"SPS": f"{sps:,.0f}"}
    out.update({k: format(metrics[m], f) for k, m, f in PROGRESS if m in metrics})
    return out


def train_run(
    cfg: registry.Config,
    params: EnvSpec,
    run_dir: Path,
    seed: int,
    scenario: str = "custom",
    resume: bool = False,
    checkpoint_every: int = 10,
    progress: bool = True,
    preset: str = "paper",
) -> Any:
    """Train (or resume) into run_dir. SIGINT / SIGTERM write a checkpoint of the last
    finished update and raise `TrainingInterruptedError`; `--resume` then continues
    bit-exactly.

    `cfg` is any registered trainer config (`registry.ALGOS`); the returned runner state
    has `.weights` and `.update`.

    This is the one way a run trains (CLI, demo, reproduction). It runs the trainer's
    `init` and `update` (`registry.make_trainer`) from the host, one compiled update per
    step of the loop, so that it can log, checkpoint and stop between updates;
    `registry.make_train` is the same training as one pure program (no files), which
    benchmarks and tests jit or vmap over seeds.
    """
    from tqdm import tqdm

    if checkpoint_every < 1:
        raise ValueError(f"checkpoint_every = {checkpoint_every}; allowed: an integer >= 1")
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    init, update = jitted_trainer(cfg)
    if resume:
        runner = jax.tree_util.tree_map(
            jax.numpy.asarray, load_checkpoint(run_dir, runner_template(cfg, params))
        )
        # The numbers come from `cfg` (an extended run may change e.g. total_steps, on
        # which a schedule depends); from the CLI it is the run's own config.json.
        runner = runner._replace(hyper=cfg.hyper())
        runlog.truncate(run_dir / runlog.FILE, int(runner.update))
    else:
        write_config(run_dir, cfg, params, seed, scenario, preset)
        runner = init(jax.random.PRNGKey(seed), params)
    logger = Logger(run_dir, resume)
    start = int(runner.update)
    steps_per_update = cfg.num_envs * cfg.rollout_steps
    bar = tqdm(
        total=cfg.num_updates, initial=start, disable=not progress, unit="upd", dynamic_ncols=True
    )
    t_last = time.perf_counter()
    try:
        with _Signals().installed() as signals:
            for _ in range(start, cfg.num_updates):
                if signals.signum is not None:
                    raise TrainingInterruptedError(signals.signum)
                nxt, metrics = update(runner, params)
                metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
                now = time.perf_counter()
                sps = steps_per_update / max(now - t_last, 1e-9)
                t_last = now
                u = int(nxt.update)
                row = {"update": u, "env_steps": u * steps_per_update, "charts/SPS": sps}
                logger.log(u * steps_per_update, {**row, **metrics})
                if u % checkpoint_every == 0 or u == cfg.num_updates:
                    save_checkpoint(run_dir, nxt)
                # Only now is update u done: an interrupt (a second signal) before this line
                # resumes from u - 1 (the rows logged after the checkpoint are dropped).
                runner = nxt
                bar.set_postfix(progress_fields(metrics, sps))
                bar.update(1)
            if signals.signum is not None:  # a signal during the last update
                raise TrainingInterruptedError(signals.signum)
    except TrainingInterruptedError as e:
        save_checkpoint(run_dir, runner)
        raise TrainingInterruptedError(
            e.signum,
            f"interrupted (signal {e.signum}): checkpoint at update {int(runner.update)} in "
            f"{run_dir}; continue with: uav-iscc train --resume {run_dir}",
        ) from None
    finally:
        bar.close()
        logger.close()
    return runner
