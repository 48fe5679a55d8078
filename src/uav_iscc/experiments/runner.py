"""Run trials: one function per trial, a local process pool or Ray tasks around it.

`run_trial(trial, out)` trains (learned methods) and evaluates, then writes
`out/trials/<trial_id>.json` atomically. A trial whose file exists is skipped, and an
interrupted training run resumes from its checkpoint in `out/runs/<run_id>/`, so an
interrupted reproduction loses at most the updates since the last checkpoint. Trials
that differ only in how they evaluate share that run (`Trial.run_id`): the first one
trains it, the others find it finished.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from uav_iscc import runlog, runtime
from uav_iscc.algos import registry
from uav_iscc.experiments.specs import Trial

CURVE_COLUMNS = (
    "env_steps", "charts/reward_mu", "charts/reward_uav", "env/objective",
    "env/latency_violation", "env/radar_violation",
)  # fmt: skip
BACKENDS = ("local", "ray")


def trial_path(out: Path, trial: Trial) -> Path:
    return Path(out) / "trials" / f"{trial.trial_id}.json"


def _read_curve(path: Path) -> dict[str, list[float]]:
    rows = runlog.read(path)
    return {c: [float(r[c]) for r in rows if r.get(c, "") != ""] for c in CURVE_COLUMNS}


def check_reused(run_dir: Path, cfg: Any, params: Any, seed: int) -> None:
    """A run directory found in place must hold the trial's training: its configuration
    (but for the evaluation-only fields, `registry.EVAL_ONLY`), params and seed, not a
    stale run; ValueError naming it otherwise."""
    from uav_iscc import training

    got_cfg, got_params, got_seed, _ = training.read_config(run_dir)
    same = registry.training_config(got_cfg) == registry.training_config(cfg)
    if not same or got_params != params or got_seed != seed:
        raise ValueError(
            f"{run_dir} holds a run of another configuration or seed than its trial; move it "
            "away or use another --out"
        )


def _setup_jax() -> None:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from uav_iscc.runtime import enable_compile_cache

    enable_compile_cache()


def run_trial(trial: Trial, out: str | Path, measure_cost: bool | None = None) -> dict[str, Any]:
    """Train and/or evaluate one trial; write and return its result row (idempotent)."""
    out = Path(out)
    path = trial_path(out, trial)
    if path.exists():
        return json.loads(path.read_text())
    _setup_jax()
    import numpy as np

    from uav_iscc import evaluation, training
    from uav_iscc.algos import heuristics

    params = trial.env_params()
    if measure_cost is None:  # Table I: seed 0 of each learned method's base point
        measure_cost = trial.learned and trial.seed == 0 and not trial.env
    row: dict[str, Any] = {
        "trial_id": trial.trial_id,
        "config_hash": trial.config_hash,
        "method": trial.method,
        "learned": trial.learned,
        "scenario": trial.scenario,
        "seed": trial.seed,
        "budget": trial.budget,
        "preset": trial.preset,
        "env_overrides": json.dumps(dict(trial.env), sort_keys=True),
        "train_overrides": json.dumps(dict(trial.train), sort_keys=True, default=str),
        "num_uavs": params.num_uavs,
        "num_mus": params.num_mus,
        "r_rad_min_bps": float(params.r_rad_min_bps),
        "omega": float(params.omega),
        **dict(trial.env),
    }
    t0, c0 = time.perf_counter(), time.process_time()
    if trial.learned:
        cfg = trial.train_config()
        run_dir = out / "runs" / trial.run_id
        resume = (run_dir / training.CHECKPOINT).exists()
        if resume:
            check_reused(run_dir, cfg, params, trial.seed)
        runner = training.train_run(
            cfg, params, run_dir, trial.seed, trial.scenario, resume=resume,
            checkpoint_every=5, progress=False, preset=trial.preset,
        )  # fmt: skip
        row["train_s"] = time.perf_counter() - t0
        row["env_steps"] = int(runner.update) * int(cfg.num_envs * cfg.rollout_steps)
        row["resumed"] = resume
        t1 = time.perf_counter()
        summary, traj = evaluation.evaluate_learned(
            cfg, params, runner.weights, trial.eval_episodes, trial.split
        )
        curve = _read_curve(run_dir / runlog.FILE)
        if measure_cost:
            row.update(evaluation.decision_cost(cfg, params, runner.weights))
    else:
        policy = heuristics.get(trial.method)
        scheme_params = heuristics.policy_params(trial.method, params)
        t1 = time.perf_counter()
        # Every method and seed meets the same episodes.
        summary, traj = evaluation.evaluate(policy, scheme_params, trial.eval_episodes, trial.split)
        curve = {}
    row["eval_s"] = time.perf_counter() - t1
    row["eval_split"] = trial.split
    row.update(summary)
    row["wall_s"] = time.perf_counter() - t0
    row["cpu_s"] = time.process_time() - c0  # every thread of the process (XLA's too)
    row["xla_flags"] = os.environ.get("XLA_FLAGS", "")
    row["git_sha"] = training.git_sha()
    row["versions"] = json.dumps(training.versions(), sort_keys=True)
    row["curve"] = curve
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, **{k: np.asarray(v) for k, v in traj.items()})
    training.atomic_write(path.with_suffix(".traj.npz"), buf.getvalue())
    training.atomic_write(path, json.dumps(row, indent=1, default=float).encode())
    return row


@dataclasses.dataclass
class Outcome:
    """What `execute` did: rows of every finished trial, and the failures."""

    rows: list[dict[str, Any]]
    failed: dict[str, str]  # trial_id -> last error
    skipped: int  # trials already done before this call


def _attempt(trial: Trial, out: str, retries: int) -> tuple[dict | None, str]:
    err = ""
    for _ in range(retries + 1):
        try:
            return run_trial(trial, out), ""
        except Exception:  # recorded and reported; the sweep goes on
            err = traceback.format_exc()
    return None, err


# A chunk's CPU time is one trace and compile of its programs plus one run per trial.
# Fitted to the trials' `cpu_s` in cold quick reproductions on two cores (BENCHMARKS.md,
# "Reproduction, quick budget"): compile seconds by method (ATB-MAPPO's attention critics
# compile slowest of the MAPPO variants; other learned methods: "mappo" or "replay"), then
# run seconds per agent (K + M) per 2,000 env steps of training, or per 2 evaluation
# episodes of a heuristic.
_COMPILE_S = {"atb-mappo": 22.0, "beta-mappo": 12.0, "pure-mappo": 10.0, "mappo": 20.0,
              "replay": 35.0, "heuristic": 12.0}  # fmt: skip
_RUN_S_PER_AGENT = {"mappo": 0.3, "replay": 0.5, "heuristic": 0.04}


def chunk_cost(chunk: list[Trial]) -> float:
    """Estimated CPU seconds of a chunk of trials that share compiled code."""
    t = chunk[0]
    p = t.env_params()
    if not t.learned:
        kind, length = "heuristic", t.eval_episodes / 2
    else:
        kind = "replay" if registry.uses_replay(t.method) else "mappo"
        length = t.train_config().total_steps / 2_000
    compile_s = _COMPILE_S.get(t.method, _COMPILE_S[kind])
    return compile_s + len(chunk) * length * _RUN_S_PER_AGENT[kind] * (p.num_uavs + p.num_mus)


def _chunks(trials: list[Trial]) -> list[list[Trial]]:
    """Consecutive trials sharing compiled code go to one worker, in order; the chunks
    longest first (`chunk_cost`), so that the pool ends on short chunks."""
    groups: dict[tuple, list[Trial]] = {}
    for t in trials:
        groups.setdefault(t.shape_key, []).append(t)
    return sorted(groups.values(), key=chunk_cost, reverse=True)


def _trial_of(chunk: list[Trial], tid: str) -> Trial:
    return next(t for t in chunk if t.trial_id == tid)


# Seconds between the pool's looks for trial records that workers have written.
POLL_S = 10.0


def written(trials: list[Trial], out: Path, reported: set[str]) -> list[tuple[str, dict]]:
    """(trial id, row) of each of `trials` whose record is on disk and not in `reported`,
    which it joins: how the pool reports a trial of a running chunk when it finishes."""
    new = []
    for t in trials:
        if t.trial_id not in reported and trial_path(out, t).exists():
            reported.add(t.trial_id)
            new.append((t.trial_id, json.loads(trial_path(out, t).read_text())))
    return new


def _run_chunk(trials: list[Trial], out: str, retries: int) -> list[tuple[str, dict | None, str]]:
    return [(t.trial_id, *_attempt(t, out, retries)) for t in trials]


def _exit_at_once() -> None:
    """Flush and end the process without Python's teardown (`os._exit`)."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _worker_init(xla_flags: str) -> None:
    """A pool worker runs under `xla_flags` and skips JAX's teardown when it exits.

    The flags are set here, before the worker's first computation, because a worker is
    spawned whenever the pool replaces one (each runs one chunk, `_local`), when the
    parent's environment may hold another group's flags. The teardown frees every
    program the worker compiled, one by one: about 2.3 s after three trainers
    (BENCHMARKS.md, "Reproduction, quick budget"), while the main process waits.
    Everything a worker does is on disk (trials, checkpoints and stored programs are
    written atomically; compiled programs synchronously) or sent back before then.
    Registered last, the handler runs first; handlers registered later (a TensorBoard
    writer's flush) run before it."""
    import atexit

    os.environ["XLA_FLAGS"] = xla_flags
    atexit.register(_exit_at_once)


def _flag_groups(trials: list[Trial]) -> dict[tuple[str, ...], list[Trial]]:
    """The trials by the XLA flags they run under (`Trial.xla_flags`), in order."""
    groups: dict[tuple[str, ...], list[Trial]] = {}
    for t in trials:
        groups.setdefault(t.xla_flags, []).append(t)
    return groups


def _local(
    trials: list[Trial],
    out: Path,
    workers: int,
    retries: int,
    report: Callable,
    run_chunk: Callable = _run_chunk,
) -> dict[str, tuple[dict | None, str]]:
    results: dict[str, tuple[dict | None, str]] = {}
    groups = _flag_groups(trials)
    if workers <= 1 and all(runtime.xla_flags_set(f) for f in groups):  # as this process
        for t in trials:
            results[t.trial_id] = _attempt(t, str(out), retries)
            report(t.trial_id, *results[t.trial_id])
        return results
    # A worker that dies (killed, out of memory) breaks its pool and every chunk in it:
    # the chunks without their records run again in a new pool, up to `retries` times.
    todo = trials
    for attempt in range(retries + 1):
        last = attempt == retries
        todo = _pool_pass(todo, out, workers, retries, report, results, last, run_chunk)
        if not todo:
            break
    return results


def _pool_pass(
    trials: list[Trial],
    out: Path,
    workers: int,
    retries: int,
    report: Callable,
    results: dict[str, tuple[dict | None, str]],
    last: bool,
    run_chunk: Callable = _run_chunk,
) -> list[Trial]:
    """One pass of the process pools over `trials`, each chunk run by `run_chunk` (a
    module-level function, as the pool pickles it); reports each finished trial into
    `results` and returns the trials of chunks whose worker died without their record
    (reported as failed instead when this is the `last` pass)."""
    import contextlib
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    # A pool of `workers` processes per set of XLA flags, all submitted at once: with two
    # sets the processes share the cores. Each process runs one chunk and exits
    # (`max_tasks_per_child`): a long-lived worker keeps every program it compiled, and
    # over a long run those filled the memory of the machine.
    ctx = multiprocessing.get_context("spawn")
    futs, rerun = {}, []
    with contextlib.ExitStack() as stack:
        for flags, group in _flag_groups(trials).items():
            env_flags = runtime.xla_flags_with(
                (*runtime.WORKER_FLAGS, *flags), os.environ.get("XLA_FLAGS", "")
            )
            pool = stack.enter_context(
                ProcessPoolExecutor(
                    workers, mp_context=ctx, initializer=_worker_init, initargs=(env_flags,),
                    max_tasks_per_child=1,
                )
            )  # fmt: skip
            futs |= {pool.submit(run_chunk, c, str(out), retries): c for c in _chunks(group)}
        reported = set(results)
        pending = set(futs)
        while pending:
            finished, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
            for f in finished:
                died = False
                try:
                    done = f.result()
                except Exception as e:  # a worker died (e.g. killed): its chunk failed
                    died = isinstance(e, BrokenProcessPool)
                    err = f"{type(e).__name__}: {e}"
                    done = [(t.trial_id, None, err) for t in futs[f]]
                for tid, row, err in done:
                    if tid in reported:  # polled while its chunk ran
                        continue
                    trial = _trial_of(futs[f], tid)
                    if row is None and trial_path(out, trial).exists():
                        row = json.loads(trial_path(out, trial).read_text())
                        err = ""  # it finished before its worker died
                    if row is None and died and not last:
                        rerun.append(trial)
                        continue
                    reported.add(tid)
                    results[tid] = (row, err)
                    report(tid, row, err)
            # A chunk's trials as their records appear, before the whole chunk ends.
            for tid, row in written([t for f in pending for t in futs[f]], out, reported):
                results[tid] = (row, "")
                report(tid, row, "")
    return rerun


def _run_groups(trials: list[Trial]) -> list[list[Trial]]:
    """The trials by training run (`Trial.run_id`), in order."""
    groups: dict[str, list[Trial]] = {}
    for t in trials:
        groups.setdefault(t.run_id, []).append(t)
    return list(groups.values())


def _run_in_order(trials: list[Trial], out: str) -> list[dict[str, Any]]:
    """`run_trial` of each trial in turn (the trials of one training run: a Ray task)."""
    return [run_trial(t, out) for t in trials]


def _ray(
    trials: list[Trial], out: Path, address: str, workers: int, retries: int, report: Callable
) -> dict[str, tuple[dict | None, str]]:
    try:
        import ray
    except ImportError as e:  # pragma: no cover - depends on the extra
        raise SystemExit("the ray backend needs Ray: pip install 'uav-iscc[distributed]'") from e
    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
        ray.init(**kw, include_dashboard=False, log_to_driver=False)
    task = ray.remote(num_cpus=1, max_retries=retries, retry_exceptions=True)(_run_in_order)
    where = str(Path(out).resolve())
    refs = {}
    for flags, group in _flag_groups(trials).items():  # a worker reads them when JAX starts
        env = {"env_vars": {"XLA_FLAGS": runtime.xla_flags_with(flags)}}
        for same_run in _run_groups(group):  # one task: they must not train it at once
            refs[task.options(runtime_env=env).remote(same_run, where)] = same_run
    results: dict[str, tuple[dict | None, str]] = {}
    try:
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                rows = dict(zip((t.trial_id for t in refs[done[0]]), ray.get(done[0]), strict=True))
                err = ""
            except Exception as e:  # a trial failed after its retries
                rows, err = {}, f"{type(e).__name__}: {e}"
            for t in refs[done[0]]:
                path = trial_path(out, t)
                row = rows.get(t.trial_id) or (
                    json.loads(path.read_text()) if path.exists() else None
                )
                results[t.trial_id] = (row, "" if row else err)
                report(t.trial_id, *results[t.trial_id])
    finally:
        if started:
            ray.shutdown()
    return results


def execute(
    trials: Iterable[Trial],
    out: str | Path,
    backend: str = "local",
    workers: int = 1,
    address: str = "",
    retries: int = 1,
    log: Callable[[str], None] = lambda s: print(s, file=sys.stderr, flush=True),
    on_trial: Callable[[int, dict | None], None] | None = None,
) -> Outcome:
    """Run every trial not yet done; return all rows (done before and now) and failures.
    `on_trial(n, row)` is called after each of them: n the number finished in this call,
    row its record (None if it failed)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}; allowed: {', '.join(BACKENDS)}")
    if workers < 1:
        raise ValueError(f"workers = {workers}; allowed: an integer >= 1")
    out = Path(out)
    trials = list(trials)
    todo = [t for t in trials if not trial_path(out, t).exists()]
    log(f"{len(trials)} trials: {len(trials) - len(todo)} done before, {len(todo)} to run")
    n_done = [0]
    t_start = time.perf_counter()

    def report(tid: str, row: dict | None, err: str) -> None:
        n_done[0] += 1
        what = f"{row['wall_s']:.1f} s" if row else "FAILED: " + err.strip().splitlines()[-1]
        el = time.perf_counter() - t_start
        log(f"[{n_done[0]}/{len(todo)} {el:.0f} s] {tid}: {what}")
        if on_trial is not None:
            on_trial(n_done[0], row)

    if backend == "ray":
        res = _ray(todo, out, address, workers, retries, report)
    else:
        res = _local(todo, out, workers, retries, report)
    failed = {tid: err for tid, (row, err) in res.items() if row is None}
    rows = [
        json.loads(trial_path(out, t).read_text()) for t in trials if trial_path(out, t).exists()
    ]
    return Outcome(rows, failed, len(trials) - len(todo))
