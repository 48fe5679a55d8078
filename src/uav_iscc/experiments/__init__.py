"""Reproduce Sec. IV and run the studies of docs/learning.md: declared figure specs ->
trials (local or Ray) -> tidy table -> plots -> report.

`reproduce(...)` is what `uav-iscc reproduce` runs:

    specs.py    one `Figure` per paper figure/table and per study (the ablation, the
                ranking), the budgets and the trial identity
    ablation.py the ablation's rows
    runner.py   one trial = train + evaluate, written atomically; local pool or Ray tasks
    table.py    the tidy results table and curves, aggregation over seeds
    figures.py  the plots (mean over seeds, 95 % interval bands)
    report.py   the paper's trend beside ours, checked, in a Markdown report
"""

from __future__ import annotations

import csv
import datetime
import importlib
import json
import os
import time
from pathlib import Path
from typing import Any

from uav_iscc import runlog
from uav_iscc.experiments import runner, specs

# The plotting half (pandas, matplotlib: about 0.8 s to import) loads on first use, so
# the reproduction's workers, which import `runner`, do not pay for it.
_LAZY = ("figures", "report", "table")


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _trajectories(out: Path, trials: list[specs.Trial], fig: specs.Figure) -> dict[str, Any]:
    import numpy as np

    trajs = {}
    for t in trials:
        if t.method == fig.methods[0] and t.scenario in fig.scenarios and t.seed == 0:
            p = runner.trial_path(out, t).with_suffix(".traj.npz")
            if p.exists():
                with np.load(p) as z:
                    trajs[t.scenario] = {k: z[k] for k in z.files}
    return trajs


def _frames(
    figs: list[specs.Figure], named: dict[str, dict[str, str]], results: Any, curves: Any
) -> dict[str, tuple[Any, Any]]:
    """Each figure's (results, curves). A study reads its own trials only, with their
    variant names (`figures.of_figure`); a figure of Sec. IV reads every trial of the
    reproduction but those that only the studies run (it picks its rows by method,
    scenario and sweep point, `figures._select`)."""
    from uav_iscc.experiments import figures

    def ids(studies: bool) -> set[str]:
        return set().union(*(named[f.id] for f in figs if (f.kind in specs.STUDY_KINDS) == studies))

    theirs = ids(True) - ids(False)
    out = {}
    for f in figs:
        if f.kind in specs.STUDY_KINDS:
            out[f.id] = (figures.of_figure(results, named[f.id]),
                         figures.of_figure(curves, named[f.id]))  # fmt: skip
        else:
            out[f.id] = tuple(
                df if df.empty else df[~df["trial_id"].isin(theirs)] for df in (results, curves)
            )
    return out


INVOCATIONS = "invocations.csv"  # one line per `reproduce` call on an output folder
_CALL_FIELDS = ["started_utc", "elapsed_s", "trials_run", "trials_planned", "workers", "cores",
                "trials_cpu_s"]  # fmt: skip


def record_invocation(out: Path, started: float, elapsed: float, ran: int, total: int,
                      workers: int, cpu_s: float = 0.0) -> None:  # fmt: skip
    """Append this call's wall time so far, and the CPU time of the trials it has finished
    (`cpu_s`), to `out/invocations.csv` (`runlog`'s CSV writer): a run that stops and
    resumes (another session, another machine) keeps the cost of every part. `reproduce`
    appends a row after each finished trial, so a call that is killed keeps its cost up to
    its last trial; `cost_summary` counts each call's last row. A file from before the
    `trials_cpu_s` column is rewritten with it (empty for its old rows)."""
    path = Path(out) / INVOCATIONS
    if not path.exists():
        runlog.start(path, _CALL_FIELDS)
    else:
        with open(path, newline="") as fh:
            header = next(csv.reader(fh), [])
        if header != _CALL_FIELDS:
            runlog.start(path, _CALL_FIELDS, runlog.read(path))
    when = datetime.datetime.fromtimestamp(started, datetime.UTC).isoformat(timespec="seconds")
    row = [when, f"{elapsed:.1f}", ran, total, workers, os.cpu_count(), f"{cpu_s:.1f}"]
    runlog.append(path, _CALL_FIELDS, dict(zip(_CALL_FIELDS, row, strict=True)))


def cost_summary(out: Path, rows: list[dict[str, Any]]) -> str:
    """The whole run's cost from `out/invocations.csv` and the trials' records: its wall
    time over every call, the trials' CPU time, and the pool's utilisation, the CPU of
    the trials each call finished over its wall time x cores ("" without a record). Calls
    recorded before the `trials_cpu_s` column are left out of the utilisation, which
    then names the calls it covers."""
    path = Path(out) / INVOCATIONS
    if not path.exists():
        return ""
    # Each call's last row (the rows of one call share its start time).
    calls = list({c["started_utc"]: c for c in runlog.read(path)}.values())
    wall = sum(float(c["elapsed_s"]) for c in calls)
    cores = max(int(c["cores"]) for c in calls)
    cpu = sum(float(r.get("cpu_s", 0.0)) for r in rows)
    known = [c for c in calls if c.get("trials_cpu_s")]
    known_wall = sum(float(c["elapsed_s"]) for c in known)
    use = "n/a"
    if known_wall > 0:
        share = sum(float(c["trials_cpu_s"]) for c in known) / (known_wall * cores)
        use = f"{100 * share:.0f} % of {cores} cores"
        if len(known) < len(calls):
            use += f" (over the {len(known)} call(s) that record their trials' CPU)"
    return (f"Wall time {wall / 3600:.2f} h over {len(calls)} call(s); trials' CPU "
            f"{cpu / 3600:.2f} h; utilisation {use}.")  # fmt: skip


def reproduce(
    figure: str = "all",
    budget: str = "quick",
    seeds: int | None = None,
    backend: str = "local",
    address: str = "",
    out: str | Path = "runs/reproduce",
    workers: int = 2,
    retries: int = 1,
    preset: str = "paper",
) -> int:
    """Run (or resume) every trial of the selected figures, then tabulate, plot, report.

    Returns the number of failed trials (0 on success).
    """
    from uav_iscc.experiments import figures, report, table

    figs = specs.select(figure)
    if seeds is None:
        seeds = specs.BUDGETS.get(budget, specs.BUDGETS["quick"]).seeds
    trials = specs.plan(figs, budget, seeds, preset)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started, t0 = time.time(), time.perf_counter()

    cpu = [0.0]  # the CPU time of the trials this call has finished

    def beat(n: int, row: dict | None) -> None:  # the cost so far, kept if the call is killed
        cpu[0] += float(row.get("cpu_s", 0.0)) if row else 0.0
        record_invocation(out, started, time.perf_counter() - t0, n, len(trials), workers, cpu[0])

    res = runner.execute(trials, out, backend, workers, address, retries, on_trial=beat)
    elapsed = time.perf_counter() - t0
    ran = len(trials) - res.skipped
    record_invocation(out, started, elapsed, ran, len(trials), workers, cpu[0])
    results_csv, curves_csv = table.write(res.rows, out)
    results, curves = table.results_frame(res.rows), table.curves_frame(res.rows)
    named = {f.id: {t.trial_id: v for v, t in f.variant_trials(budget, seeds, preset)}
             for f in figs}  # fmt: skip
    frames = _frames(figs, named, results, curves)
    images: dict[str, Path | None] = {}
    trajs = {f.id: _trajectories(out, trials, f) for f in figs if f.kind == "trajectories"}
    if not results.empty:
        for f in figs:
            images[f.id] = figures.draw(f, *frames[f.id], out, trajs.get(f.id, {}))
    # A study that sets its own preset (the ranking, the budget study) runs under it.
    shown = sorted({f.preset or preset for f in figs})
    header = (
        f"Preset `{'`, `'.join(shown)}`, budget `{budget}`, {seeds} seed(s), backend `{backend}`: "
        f"{len(trials)} trials "
        f"({res.skipped} done before), {elapsed:.0f} s. Table: `{results_csv.name}`, "
        f"curves: `{curves_csv.name}`."
    )
    header += (" " + cost_summary(out, res.rows)).rstrip()
    if res.failed:
        header += f" **{len(res.failed)} trial(s) failed:** " + ", ".join(sorted(res.failed))
    path = report.write_report(figs, results, curves, images, out, header, frames, trajs)
    (out / "failures.json").write_text(json.dumps(res.failed, indent=1))
    print(f"{len(res.rows)} of {len(trials)} trials done in {elapsed:.0f} s; report: {path}")
    for tid, err in sorted(res.failed.items()):
        print(f"FAILED {tid}: {err.strip().splitlines()[-1] if err else '?'}")
    return len(res.failed)


__all__ = ["figures", "report", "reproduce", "runner", "specs", "table"]
