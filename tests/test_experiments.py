"""Experiment specs, the trial runner (local and Ray), the tidy table, plots and report."""

import collections
import contextlib
import dataclasses
import itertools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from uav_iscc import algos, presets, stats
from uav_iscc.algos import registry
from uav_iscc.experiments import checks, figures, report, runner, specs, table
from uav_iscc.experiments.specs import Figure, Trend, Trial

# --------------------------------------------------------------------------- specs


def test_ablation_rows_add_one_group_each_and_end_at_the_tuned_preset():
    """docs/learning.md's ablation: row 0 is `paper` (no overrides), each later row is the
    previous one with its own fields set (a new field, or a new value of one: the median
    replaces the mode), and the last row is exactly the `tuned` preset: its trial trains
    and plays what the ranking's ATB-MAPPO trial does. The ranking runs the four learners
    under `tuned`, MADDPG with the preset's MADDPG fields."""
    from uav_iscc import algos, presets
    from uav_iscc.experiments import ablation

    fig = specs.STUDIES["ablation"]
    rows = [(v.name, v.env, v.train) for v in fig.variants]
    assert [r[0] for r in rows] == [s[0] for s in ablation.STEPS]
    assert rows[0][1:] == ({}, {})
    pairs = zip(itertools.pairwise(rows), ablation.STEPS[1:], strict=True)
    for ((_, env0, tr0), (_, env1, tr1)), (_, e, t) in pairs:
        assert env1 == {**env0, **e} and tr1 == {**tr0, **t}
        assert (env1, tr1) != (env0, tr0)  # every row changes something
    assert rows[-1][1] == presets.design_overrides("tuned")
    assert rows[-1][2] == presets.train_overrides("tuned", "atb-mappo")
    last = fig.trials("paper", 1)[-1]
    learned = [t for t in specs.STUDIES["ranking"].trials("paper", 1) if t.learned]
    assert [t.method for t in learned] == list(specs.LEARNED)
    assert last.train_config() == learned[0].train_config()
    assert last.env_params() == learned[0].env_params()
    tuned_maddpg = algos.make_config("maddpg", **presets.train_overrides("tuned", "maddpg"))
    assert learned[3].train_config() == tuned_maddpg
    # Every row trains the tuned preset's length at the paper budget; a short budget's
    # fields win over a row's, as over a preset's.
    assert {t.train_config().total_steps for t in fig.trials("paper", 1)} == {48_000}
    quick = {
        (c.num_envs, c.total_steps) for c in (t.train_config() for t in fig.trials("quick", 1))
    }
    assert quick == {(4, 2_000)}


def test_a_run_dir_of_another_configuration_is_refused(tmp_path):
    """`--figure` names figures that exist; a run directory found in place is reused only
    if its config.json is the trial's training (a stale one is an error, not a silent
    reuse). An evaluation-only field may differ: training never reads it."""
    from uav_iscc import training

    with pytest.raises(ValueError, match=r"unknown figure 'nope'; allowed: all, 3, .*ablation"):
        specs.select("ablation,nope")
    row0, row1 = specs.STUDIES["ablation"].trials("smoke", 1)[:2]
    stale = tmp_path / "runs" / row0.run_id
    stale.mkdir(parents=True)
    training.write_config(stale, row1.train_config(), row1.env_params(), 0, "default")
    (stale / training.CHECKPOINT).write_bytes(b"")
    with pytest.raises(ValueError, match=rf"{row0.run_id} holds a run of another config"):
        runner.run_trial(row0, tmp_path)
    cfg, params = row0.train_config(), row0.env_params()
    training.write_config(stale, cfg, params, 1, "default")  # row 0's, but seed 1
    with pytest.raises(ValueError, match=rf"{row0.run_id} holds a run of another config"):
        runner.run_trial(row0, tmp_path)
    runner.check_reused(stale, dataclasses.replace(cfg, deterministic="median"), params, 1)
    with pytest.raises(ValueError, match=r"holds a run of another config"):
        runner.check_reused(stale, dataclasses.replace(cfg, epochs=3), params, 1)


def test_studies_evaluate_on_their_episode_sets_and_share_runs_that_differ_in_evaluation():
    """The ablation is a design tool: its trials are evaluated on validation episodes (10
    at the paper budget), never on the test set; the ranking reports on the test set (the
    headline's 50 episodes). The deterministic point is part of a trial's identity, not of
    its training run's: rows 7 and 8 (the mode) and rows 13 and 14 (the median) each share
    one run, which one worker trains and then evaluates twice."""
    ablation = specs.STUDIES["ablation"]
    trials = ablation.variant_trials("paper", 2)
    assert {(t.split, t.eval_episodes) for _, t in trials} == {("validation", 10)}
    ranking = specs.STUDIES["ranking"].trials("paper", 2)
    assert {(t.split, t.eval_episodes) for t in ranking} == {("test", 50)}
    names = [v.name for v in ablation.variants]
    by_row = {(names.index(n), t.seed): t for n, t in trials}
    for a, b in ((7, 8), (13, 14)):
        for seed in (0, 1):
            ta, tb = by_row[a, seed], by_row[b, seed]
            assert ta.trial_id != tb.trial_id and ta.run_id == tb.run_id
            assert ta.shape_key == tb.shape_key
    assert len({t.run_id for _, t in trials}) == len(trials) - 2 * 2
    # A trial whose evaluation-only fields are at their defaults names its run by its id.
    assert all(t.run_id == t.trial_id for t in specs.plan(specs.select("all"), "quick", 1))


def test_every_paper_figure_is_declared():
    assert set(specs.FIGURES) == {"3", "4", "5", "6", "7", "8", "9", "10", "11", "table1"}
    for f in specs.FIGURES.values():
        if f.kind == "sweep":
            for budget in ("paper", "quick"):
                pts = f.points[budget]
                assert len(pts) >= 3 and list(pts) == sorted(pts)
                # The default scenario's own value is a sweep point (a shared trial).
                assert getattr(specs.scenarios.get("default"), f.x) in pts


@pytest.mark.parametrize("budget", list(specs.BUDGETS))
def test_every_trial_of_every_preset_and_budget_builds_its_configs(budget):
    """Every trial that `reproduce` can plan (each figure and study, both presets, this
    budget) resolves to a valid environment and trainer config: a budget's overrides on
    top of a preset's must pass the config's own checks (under `tuned`, MADDPG's
    `train_every` 4 must divide the budget's rollout), before anything trains."""
    figures = [*specs.FIGURES.values(), *specs.STUDIES.values()]
    for preset in presets.NAMES:
        for trial in specs.plan(figures, budget, 1, preset):
            trial.env_params()
            if registry.is_learned(trial.method):
                trial.train_config()


def test_plan_shares_trials_between_figures():
    f3, f4, f9 = (specs.FIGURES[i] for i in ("3", "4", "9"))
    a = specs.plan([f3], "quick", 2)
    assert {t.trial_id for t in specs.plan([f3, f4, f9], "quick", 2)} == {t.trial_id for t in a}
    assert len(a) == 4 * 2
    # Fig. 5's K = 25 point is the default trial of Fig. 3 (no override).
    fig5 = specs.FIGURES["5"]
    f5 = {t.trial_id for t in specs.plan([fig5], "quick", 2)}
    assert {t.trial_id for t in a if t.method in fig5.methods_for("quick")} <= f5
    assert len(f5) == 3 * (2 + 1)  # quick sweeps atb-mappo (2 seeds) and energy-min (1)


def test_headings_name_figures_and_table_as_the_paper_does():
    f = {**specs.FIGURES, **specs.STUDIES}
    assert f["9"].heading.startswith("Fig. 9: ATB-MAPPO convergence across training seeds")
    assert f["table1"].heading.startswith("Table I: Measured cost")
    assert f["budget"].heading == f["budget"].title


def test_seeds_per_point():
    """A heuristic runs once per point (its result does not depend on the seed); a learned
    method runs --seeds, and at least the paper budget's 5 at the default point of a Sec.
    IV figure (not of a study, nor under a max_seeds)."""
    n = collections.Counter(
        (t.method, t.env) for t in specs.FIGURES["5"].trials("paper", 3, "tuned")
    )
    assert n["energy-min", ()] == 1 and n["energy-min", (("num_mus", 15),)] == 1
    assert n["atb-mappo", ()] == 5 and n["maddpg", (("num_mus", 35),)] == 3
    assert n["maddpg", ()] == 5
    assert {t.seed for t in specs.FIGURES["5"].trials("paper", 7) if t.learned} == set(range(7))
    assert len(specs.FIGURES["table1"].trials("paper", 3)) == len(specs.LEARNED)
    quick = collections.Counter(t.method for t in specs.FIGURES["3"].trials("quick", 2))
    assert set(quick.values()) == {2}
    budget = collections.Counter(t.method for t in specs.STUDIES["budget"].trials("paper", 3))
    assert budget == {m: 3 * len(specs.LENGTHS) for m in specs.LEARNED}


def test_budget_study_scales_the_schedules_with_the_length():
    """Each length L: total_steps = L; MAPPO's kickstart weight falls to 0 over bc_steps =
    L and it anneals over L / 3 (the preset's 16k of 48k); MADDPG, which has no anneal
    field and holds its weight (bc_steps 0), keeps the rest; the middle length is the
    preset's own configuration."""
    for name, t in specs.STUDIES["budget"].variant_trials("paper", 1):
        c = t.train_config()
        steps = int(name.split("k")[0]) * 1000
        replay = registry.uses_replay(t.method)
        assert (c.total_steps, c.bc_steps) == (steps, 0 if replay else steps)
        if not replay:
            assert c.anneal_steps == steps // 3
        if steps == presets.TUNED_MAPPO["total_steps"]:
            preset = algos.make_config(t.method, **presets.train_overrides("tuned", t.method))
            assert c == preset
        assert t.split == "validation"


def test_trial_identity():
    def em(omega: float, seed: int) -> Trial:
        return Trial("energy-min", "default", (("omega", omega),), seed, "quick")

    t = em(0.01, 0)
    assert t.config_hash == em(0.01, 5).config_hash
    assert t.trial_id != em(0.01, 1).trial_id
    assert t.config_hash != em(0.02, 0).config_hash
    # A learned trial's hash covers its training config, so budgets differ.
    q = Trial("atb-mappo", "default", (), 0, "quick")
    p = Trial("atb-mappo", "default", (), 0, "paper")
    assert q.config_hash != p.config_hash
    assert q.train_config().total_steps == specs.BUDGETS["quick"].mappo["total_steps"]
    # The hash is of the resolved configs: an override at the scenario's own value is no
    # change, and a preset's environment options change a heuristic's identity too.
    same = Trial("energy-min", "default", (("num_mus", 25), ("omega", 0.01)), 0, "quick")
    assert same.config_hash == t.config_hash
    assert Trial(*dataclasses.astuple(t)[:5], "tuned").config_hash != t.config_hash


def test_trials_of_one_program_share_a_shape_key():
    """The runner gives trials of one `shape_key` to one worker: Fig. 11's pairs (same K
    and M, traced start layouts) share one, as do traced sweeps (omega); K, the method
    and the budget do not."""

    def key(method: str, scenario: str, env: tuple = (), budget: str = "quick") -> tuple:
        return Trial(method, scenario, env, 0, budget).shape_key

    assert key("atb-mappo", "s3-random") == key("atb-mappo", "s4-fixed")
    assert key("atb-mappo", "s1-random") == key("atb-mappo", "s2-fixed")
    assert key("atb-mappo", "default", (("omega", 0.01),)) == key("atb-mappo", "default")
    assert key("atb-mappo", "s1-random") != key("atb-mappo", "s3-random")
    assert key("atb-mappo", "default", (("num_mus", 35),)) != key("atb-mappo", "default")
    assert key("atb-mappo", "default") != key("beta-mappo", "default")
    assert key("atb-mappo", "default") != key("atb-mappo", "default", budget="paper")


def test_chunks_run_longest_first_with_one_compile_each():
    """A chunk costs one compile plus a run per trial (`runner.chunk_cost`): the pool takes
    the chunks in falling cost, so it ends on short ones. Under the quick budget, compiling
    dominates: the default network's ten ATB-MAPPO trials go first, and Beta- and
    Pure-MAPPO (no attention critic to compile) after ATB-MAPPO's two-trial sweep points
    of a larger network. Under the paper budget the runs dominate: 60,000 env steps per
    trial make a trial 30 times the quick one's."""
    chunks = runner._chunks(specs.plan(specs.select("all"), "quick", 2))
    costs = [runner.chunk_cost(c) for c in chunks]
    assert costs == sorted(costs, reverse=True)
    first = chunks[0][0]
    assert (first.method, first.env_params().num_mus, len(chunks[0])) == ("atb-mappo", 25, 10)
    mappo = [c[0] for c in chunks if c[0].xla_flags == first.xla_flags]
    assert [t.method for t in mappo[-2:]] == ["beta-mappo", "pure-mappo"]
    atb = [c for c in chunks if c[0].method == "atb-mappo"]
    one, two = runner.chunk_cost(atb[-1][:1]), runner.chunk_cost(atb[-1])
    paper = Trial(atb[-1][0].method, atb[-1][0].scenario, atb[-1][0].env, 0, "paper")
    assert runner.chunk_cost([paper, paper]) - runner.chunk_cost([paper]) == pytest.approx(
        30 * (two - one)
    )


def test_pool_workers_exit_without_teardown_after_later_exit_handlers(tmp_path):
    """`runner._worker_init` sets the worker's XLA flags and ends it at exit without
    Python's (and JAX's) teardown: exit handlers registered before it are skipped, those
    registered after it (a TensorBoard writer's flush) still run, and buffered output is
    flushed."""
    early, late = tmp_path / "early", tmp_path / "late"
    script = (
        "import atexit, pathlib\n"
        "from uav_iscc.experiments import runner\n"
        f"atexit.register(pathlib.Path({str(early)!r}).write_text, 'ran')\n"
        "runner._worker_init('--xla_cpu_multi_thread_eigen=false')\n"
        f"atexit.register(pathlib.Path({str(late)!r}).write_text, 'ran')\n"
        "import os\n"
        "print(os.environ['XLA_FLAGS'], 'buffered', end='')\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    assert proc.stdout == b"--xla_cpu_multi_thread_eigen=false buffered"
    assert late.read_text() == "ran" and not early.exists()


def test_trial_xla_flags_by_budget_and_kind():
    """The quick budget compiles MAPPO trainings at -O0, MADDPG's trainings and heuristic
    evaluations at -O1; the paper budget keeps XLA's defaults. The flags are part of a
    short budget's trial identity, and absent from the paper's (its hashes stay)."""
    from uav_iscc import runtime

    def trial(method: str, budget: str) -> Trial:
        return Trial(method, "default", (), 0, budget)

    assert trial("atb-mappo", "quick").xla_flags == runtime.FAST_COMPILE_FLAGS
    assert trial("pure-mappo", "quick").xla_flags == runtime.FAST_COMPILE_FLAGS
    assert trial("maddpg", "quick").xla_flags == runtime.BALANCED_COMPILE_FLAGS
    assert trial("energy-min", "quick").xla_flags == runtime.BALANCED_COMPILE_FLAGS
    for method in ("atb-mappo", "maddpg", "energy-min"):
        assert trial(method, "paper").xla_flags == ()
        for budget in ("paper", "quick"):
            t = trial(method, budget)
            assert t.spec()["xla_flags"] == list(t.xla_flags)
        assert trial(method, "paper").config_hash != trial(method, "quick").config_hash
    assert trial("energy-min", "smoke").xla_flags == runtime.FAST_COMPILE_FLAGS  # the tests'


def test_bad_selection_names_allowed_values():
    with pytest.raises(ValueError, match="allowed: all, 3"):
        specs.select("12")
    with pytest.raises(ValueError, match="allowed: paper"):
        specs.plan(specs.select("3"), "huge", 1)
    with pytest.raises(ValueError, match="seeds = 0"):
        specs.plan(specs.select("3"), "quick", 0)


# --------------------------------------------------------------------------- synthetic table

SWEEP = Figure(
    "s",
    "synthetic sweep",
    "sweep",
    ("a", "b"),
    ("y",),
    "y grows with x; a lowest",
    (
        Trend("y grows", "increases", "y", ("a", "b")),
        Trend("y falls", "decreases", "y", ("a",)),
        Trend("a lowest", "lowest", "y", ("a", "b")),
        Trend("b at M x", "equals", "y", ("b",), target="x_times_M"),
    ),
    scenarios=("tiny",),
    x="omega",
    points={"quick": (1.0, 2.0, 3.0)},
)
CURVES = Figure(
    "c",
    "synthetic curves",
    "curves",
    ("a", "b"),
    ("r",),
    "rewards rise",
    (Trend("r rises", "rises", "r"), Trend("b ends highest", "highest", "r", ("b",))),
    scenarios=("tiny",),
)
SEEDS = Figure(
    "d", "seeds", "seeds", ("a",), ("r",), "converge", (Trend("conv", "converges", "r"),),
    scenarios=("tiny",),
)  # fmt: skip


def _synthetic_rows() -> list[dict]:
    """y = x + 10 (method a) or M x (method b, M = 2); seeds add 0 or 1."""
    rows = []
    for method in ("a", "b"):
        for x in (1.0, 2.0, 3.0):
            for seed in (0, 1):
                y = (x + 10 if method == "a" else 2 * x) + seed
                over = {} if x == 1.0 else {"omega": x}
                steps = [0.0, 1.0, 2.0, 3.0, 4.0]
                # Curves: a from -seed to 1 (converging), b from 0 to 2.
                r = [(-seed if method == "a" else 0.0) + i / 4 * (1 + seed if method == "a" else 2)
                     for i in range(5)]  # fmt: skip
                rows.append(
                    {
                        "trial_id": f"{method}-{x}-s{seed}",
                        "config_hash": f"{method}{x}",
                        "method": method,
                        "learned": method == "a",
                        "scenario": "tiny",
                        "seed": seed,
                        "budget": "quick",
                        "env_overrides": json.dumps(over),
                        "num_uavs": 2,
                        "num_mus": 4,
                        "r_rad_min_bps": 220.0,
                        "omega": x,
                        "y": y,
                        "git_sha": "abc",
                        "versions": "{}",
                        "curve": {"env_steps": steps, "r": r} if x == 1.0 else {},
                    }
                )
    return rows


def test_aggregation_over_seeds():
    df = table.results_frame(_synthetic_rows())
    s = table.sweep(df[df["method"] == "a"], "omega", "y")
    np.testing.assert_allclose(s["mean"], [11.5, 12.5, 13.5])
    np.testing.assert_allclose(s["std"], np.std([0, 1], ddof=1))
    assert list(s["count"]) == [2, 2, 2]
    c = stats.curve_stats(table.curves_frame(_synthetic_rows()), "r")
    a = c[c["method"] == "a"].sort_values("env_steps")
    # seed 0: 0, .25, .5, .75, 1; seed 1: -1, -.5, 0, .5, 1
    np.testing.assert_allclose(a["mean"], [-0.5, -0.125, 0.25, 0.625, 1.0])
    # identity columns lead, provenance trails
    assert list(df.columns[:3]) == ["trial_id", "config_hash", "method"]
    assert list(df.columns[-2:]) == ["git_sha", "versions"]


def test_trend_checks_on_synthetic_table():
    rows = _synthetic_rows()
    df, cur = table.results_frame(rows), table.curves_frame(rows)
    got = {t.text: checks.check(t, SWEEP, df, cur)[0] for t in SWEEP.trends}
    # a: 11.5 -> 13.5 rises; b: 2.5 -> 6.5 rises; a is never lowest (b is); b = M x + 0.5.
    assert got == {"y grows": True, "y falls": False, "a lowest": False, "b at M x": False}
    holds, ev = checks.check(SWEEP.trends[3], SWEEP, df[df["seed"] == 0], cur)
    assert holds and "b@3: 6 vs 6" in ev
    got = {t.text: checks.check(t, CURVES, df, cur)[0] for t in CURVES.trends}
    assert got == {"r rises": True, "b ends highest": True}
    holds, ev = checks.check(SEEDS.trends[0], SEEDS, df, cur)
    assert holds, ev  # spread 0.5 at the start, 0 at the end


def test_plots_and_report_on_synthetic_table(tmp_path):
    rows = _synthetic_rows()
    df, cur = table.results_frame(rows), table.curves_frame(rows)
    images = {f.id: figures.draw(f, df, cur, tmp_path, {}) for f in (SWEEP, CURVES, SEEDS)}
    for p in images.values():
        assert p.exists() and p.stat().st_size > 5_000
    path = report.write_report([SWEEP, CURVES, SEEDS], df, cur, images, tmp_path, "synthetic")
    text = path.read_text()
    assert "![Fig. s](figs.png)" in text
    assert "| s | y grows | yes |" in text and "| s | y falls | **no** |" in text


RANKING = Figure(
    "r", "synthetic ranking", "ranking", ("a", "b"), ("y",), "a lowest",
    (Trend("a lowest", "lowest", "y", ("a", "b")),), scenarios=("tiny",),
    comparisons=(("a", "b"),), curves=("r",),
)  # fmt: skip
ABLATION = Figure(
    "v", "synthetic ablation", "ablation", ("a",), ("y",), "y falls",
    (Trend("y falls", "decreases", "y"),), scenarios=("tiny",),
    variants=(specs.Variant("first"), specs.Variant("second", env={"omega": 2.0})),
    curves=("r",),
)  # fmt: skip


def test_study_tables_checks_and_curves_on_synthetic_rows(tmp_path):
    """A ranking: each method's mean over seeds with its interval, and the difference of
    means with its bootstrap interval; an ablation: its rows (variants, named through the
    trial ids) as mean +- the seeds' spread, checked from the first row to the last."""
    rows = _synthetic_rows()
    df, cur = table.results_frame(rows), table.curves_frame(rows)
    base = figures.sweep_data(df, RANKING)  # x = 1: a scores 11 and 12, b 2 and 3
    assert set(base["trial_id"]) == {"a-1.0-s0", "a-1.0-s1", "b-1.0-s0", "b-1.0-s1"}
    assert checks.check(RANKING.trends[0], RANKING, df, cur) == (
        False, "means over seeds: a 11.5, b 2.5"
    )  # fmt: skip
    text = report.ranking_table(df, RANKING)
    assert "| a | 11.5 [11, 12] | 2 |" in text
    diff = next(line for line in text.splitlines() if line.startswith("| a − b |"))
    assert diff.startswith("| a − b | +9 [") and "tie" not in diff
    names = {f"a-{x}-s{s}": name for x, name in ((1.0, "first"), (2.0, "second")) for s in (0, 1)}
    ab, ab_cur = figures.of_figure(df, names), figures.of_figure(cur, names)
    assert report.ablation_table(ab, ABLATION).splitlines()[2:] == [
        "| 0 | first | 11.500 ± 0.500 |", "| 1 | second | 12.500 ± 0.500 |"
    ]  # fmt: skip
    assert checks.check(ABLATION.trends[0], ABLATION, ab, ab_cur) == (
        False, "a: 11.5 -> 12.5 (first failing step: first -> second)"
    )  # fmt: skip
    frames = {"r": (df, cur), "v": (ab, ab_cur)}
    images = {f.id: figures.draw(f, *frames[f.id], tmp_path, {}) for f in (RANKING, ABLATION)}
    assert all(p.stat().st_size > 5_000 for p in images.values())
    path = report.write_report([RANKING, ABLATION], df, cur, images, tmp_path, "s", frames)
    text = path.read_text()
    assert "## synthetic ablation" in text and "**Claim:** y falls" in text
    assert "| 0 | first | 11.500 ± 0.500 |" in text and "| a − b | +9 [" in text


# --------------------------------------------------------------------------- end to end

TINY = Figure(
    "t",
    "tiny end to end",
    "sweep",
    ("beta-mappo", "local-only"),
    ("weighted_energy_per_slot",),
    "-",
    (Trend("energy vs omega", "increases", "uav_energy_per_slot_J"),),
    scenarios=("tiny",),
    x="omega",
    points={"smoke": (0.001, 0.01)},
)


def _mtimes(out) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in (out / "trials").glob("*.json")}


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    trials = specs.plan([TINY], "smoke", 1)
    res = runner.execute(trials, out, "local", workers=1, log=lambda s: None)
    return out, trials, res


def test_local_backend_end_to_end(local_run):
    _, trials, res = local_run
    assert len(trials) == 4 and not res.failed and res.skipped == 0
    df = table.results_frame(res.rows)
    assert len(df) == 4 and set(df["method"]) == {"beta-mappo", "local-only"}
    learned = df[df["learned"]]
    assert (learned["env_steps"] == 80).all()  # the smoke budget: 2 updates x 2 envs x 20 slots
    # local-only computes nothing at the edge, so its UAV energy has no computing part.
    lo = df[df["method"] == "local-only"]
    assert (lo["uav_compute_energy_per_slot_J"] == 0).all()
    # omega only weights the objective; local-only's physics is unchanged by it.
    assert lo["mu_energy_per_slot_J"].nunique() == 1
    assert df["git_sha"].notna().all() and all(json.loads(v) for v in df["versions"])
    # the cost of a decision is measured once per learned method (seed 0, base point)
    assert df["decision_ms"].notna().sum() == 1
    base = learned[learned["env_overrides"] == "{}"]
    assert len(base) == 1 and base["decision_flops"].iloc[0] > 0


def test_rerun_skips_finished_trials_and_resumes_interrupted_ones(local_run):
    out, trials, _ = local_run
    before = _mtimes(out)
    res = runner.execute(trials, out, "local", workers=1, log=lambda s: None)
    assert res.skipped == 4 and _mtimes(out) == before
    # Interrupt one learned trial after its training checkpoint: only it reruns, and its
    # training resumes from the checkpoint (nothing left to train) with the same result.
    victim = next(t for t in trials if t.learned)
    path = runner.trial_path(out, victim)
    old = json.loads(path.read_text())
    os.remove(path)
    res = runner.execute(trials, out, "local", workers=1, log=lambda s: None)
    assert res.skipped == 3
    new = json.loads(path.read_text())
    assert new["resumed"] and new["weighted_energy_per_slot"] == old["weighted_energy_per_slot"]
    after = _mtimes(out)
    assert {k: v for k, v in after.items() if k != path.name} == {
        k: v for k, v in before.items() if k != path.name
    }


def _die_once_chunk(trials, out, retries):
    """A chunk runner whose first call ends its worker abruptly (`os._exit`, as the
    kernel's OOM killer would) and whose later calls return a row per trial."""
    marker = Path(out) / "died"
    if not marker.exists():
        marker.write_text("1")
        os._exit(1)
    return [(t.trial_id, {"trial_id": t.trial_id, "wall_s": 0.0}, "") for t in trials]


@pytest.mark.parametrize("retries", [1, 0])
def test_a_dead_worker_s_chunks_run_again_in_a_new_pool(tmp_path, retries):
    """A worker that dies breaks its pool (`BrokenProcessPool`) and every chunk in it.
    With a retry left, the chunks without records run again in a new pool and succeed;
    without one, each of their trials is reported failed with the pool's error."""
    trials = [t for t in specs.plan([TINY], "smoke", 1) if not t.learned]
    seen = []
    # Two workers: one would run the trials in this process (`_local`'s in-process path).
    res = runner._local(trials, tmp_path, 2, retries, lambda *a: seen.append(a), _die_once_chunk)
    assert sorted(res) == sorted(t.trial_id for t in trials) and len(seen) == len(trials)
    if retries:
        assert all(row == {"trial_id": tid, "wall_s": 0.0} for tid, (row, _) in res.items())
    else:
        assert all(
            row is None and err.startswith("BrokenProcessPool") for row, err in res.values()
        ), res


def test_ray_backend_gives_the_same_table(local_run, tmp_path):
    """A Ray worker runs the heuristic trials; their rows are the local backend's.
    (Training in another process is checked bit for bit by the signal tests of
    test_training.py; a learned trial here would add only a fresh worker's tracing. One
    worker, not two: both trials are submitted at once all the same, and a second worker
    process would only import and trace the same programs again.)"""
    pytest.importorskip("ray")
    _, trials, res_local = local_run
    some = [t for t in trials if not t.learned]
    res = runner.execute(some, tmp_path, "ray", workers=1, log=lambda s: None)
    assert not res.failed and len(res.rows) == len(some) == 2
    ids = {t.trial_id for t in some}
    a = table.comparable(table.results_frame([r for r in res_local.rows if r["trial_id"] in ids]))
    b = table.comparable(table.results_frame(res.rows))
    pd.testing.assert_frame_equal(a, b, check_exact=False, rtol=1e-6)


def test_reproduce_writes_table_figures_and_report(local_run, monkeypatch, capsys):
    from uav_iscc import experiments

    out, trials, _ = local_run
    monkeypatch.setitem(specs.FIGURES, "t", TINY)
    failed = experiments.reproduce("t", "smoke", 1, "local", "", out, workers=1)
    assert failed == 0
    df = pd.read_csv(out / "results.csv")
    assert sorted(df["trial_id"]) == sorted(t.trial_id for t in trials)
    assert (out / "figt.png").stat().st_size > 5_000
    text = (out / "report.md").read_text()
    assert "4 trials (4 done before)" in text and "energy vs omega" in text
    assert "report:" in capsys.readouterr().out
    calls = pd.read_csv(out / experiments.INVOCATIONS)
    assert list(calls["trials_run"]) == [0] and list(calls["trials_planned"]) == [4]
    assert "Wall time" in text and "over 1 call(s)" in text


def test_cost_summary_sums_every_call_by_hand(tmp_path):
    """Two calls of 1,800 s and 1,800 s on 2 cores (7,200 core-seconds) whose trials spent
    3,600 + 1,800 s of CPU: 1.00 h of wall time, 1.50 h of CPU, 75 % utilisation. The
    first call also left rows after its first two trials (600 s, 1,200 s), as `reproduce`
    does after each trial: only a call's last row counts."""
    from uav_iscc import experiments

    assert experiments.cost_summary(tmp_path, []) == ""
    calls = ((0.0, 600.0, 1, 1200.0), (0.0, 1200.0, 2, 2400.0), (0.0, 1800.0, 3, 3600.0),
             (7200.0, 1800.0, 1, 1800.0))  # fmt: skip
    for started, elapsed, ran, cpu in calls:
        experiments.record_invocation(tmp_path, started, elapsed, ran, 4, 2, cpu)
    calls = pd.read_csv(tmp_path / experiments.INVOCATIONS)
    assert list(calls["trials_run"]) == [1, 2, 3, 1] and set(calls["workers"]) == {2}
    calls.assign(cores=2).to_csv(tmp_path / experiments.INVOCATIONS, index=False)  # 2 cores
    rows = [{"cpu_s": 3600.0}, {"cpu_s": 1800.0}]
    assert experiments.cost_summary(tmp_path, rows) == (
        "Wall time 1.00 h over 2 call(s); trials' CPU 1.50 h; utilisation 75 % of 2 cores."
    )


def test_cost_summary_leaves_out_calls_recorded_without_their_trials_cpu(tmp_path):
    """A file from before the `trials_cpu_s` column (a 3,600 s call whose trials' CPU is
    unknown) gains the column on the next record, and the utilisation covers only the call
    that records it: 900 s of trial CPU over 900 s x 2 cores is 50 %. The wall time still
    sums both calls (1.25 h), and the trials' CPU sums every record (1.25 h)."""
    from uav_iscc import experiments

    old = "started_utc,elapsed_s,trials_run,trials_planned,workers,cores\n"
    old += "2026-01-01T00:00:00+00:00,3600.0,4,8,2,2\n"
    (tmp_path / experiments.INVOCATIONS).write_text(old)
    experiments.record_invocation(tmp_path, 7200.0, 900.0, 1, 8, 2, 900.0)
    calls = pd.read_csv(tmp_path / experiments.INVOCATIONS)
    assert list(calls.columns) == experiments._CALL_FIELDS and len(calls) == 2
    assert calls["trials_cpu_s"].isna().tolist() == [True, False]
    calls.assign(cores=2).to_csv(tmp_path / experiments.INVOCATIONS, index=False)
    rows = [{"cpu_s": 3600.0}, {"cpu_s": 900.0}]
    assert experiments.cost_summary(tmp_path, rows) == (
        "Wall time 1.25 h over 2 call(s); trials' CPU 1.25 h; utilisation 50 % of 2 cores "
        "(over the 1 call(s) that record their trials' CPU)."
    )


TINY_STUDY = Figure(
    "ta", "tiny ablation", "ablation", ("beta-mappo",),
    ("weighted_energy_per_slot", "latency_violation_pct"), "-",
    (Trend("energy falls", "decreases", "weighted_energy_per_slot"),), scenarios=("tiny",),
    variants=(specs.Variant("base"), specs.Variant("+ the mode", train={"deterministic": "mode"})),
    preset="paper", eval_split="validation", curves=("env/objective", "env/latency_violation"),
)  # fmt: skip


def test_a_study_runs_and_reports_through_the_reproduction(tmp_path, monkeypatch):
    """A study of `STUDIES` runs through the shared runner and report: its trials are
    evaluated on its episode set, the row that only evaluates differently (the mode) reuses
    the other's run, and the report holds its table, figure and check."""
    from uav_iscc import experiments

    monkeypatch.setitem(specs.STUDIES, "ta", TINY_STUDY)
    out = tmp_path / "study"
    assert experiments.reproduce("ta", "smoke", 1, "local", "", out, workers=1) == 0
    df = pd.read_csv(out / "results.csv")
    assert len(df) == 2 and set(df["eval_split"]) == {"validation"}
    assert len(list((out / "runs").iterdir())) == 1 and sorted(df["resumed"]) == [False, True]
    assert set(df["train_overrides"]) == {"{}", '{"deterministic": "mode"}'}
    text = (out / "report.md").read_text()
    assert "| 0 | base |" in text and "| 1 | + the mode |" in text
    assert "![Fig. ta](figta.png)" in text and "evaluated on the validation episodes" in text
    assert (out / "figta.png").stat().st_size > 5_000
    assert "env/latency_violation" in set(pd.read_csv(out / "curves.csv")["metric"])


def test_failed_trials_are_retried_and_reported(local_run, tmp_path, monkeypatch):
    _, trials, _ = local_run
    bad = Trial("no-such-policy", "tiny", (), 0, "smoke")
    attempts = []
    real = runner.run_trial

    def counting(trial, out):
        attempts.append(trial.trial_id)
        return real(trial, out)

    monkeypatch.setattr(runner, "run_trial", counting)
    calls = []
    res = runner.execute(
        [bad, *trials[:1]], tmp_path, "local", workers=1, retries=2, log=calls.append
    )
    assert set(res.failed) == {bad.trial_id} and "no-such-policy" in res.failed[bad.trial_id]
    assert len(res.rows) == 1  # the good trial still ran
    assert any("FAILED" in line for line in calls)
    assert attempts.count(bad.trial_id) == 3  # the first try and 2 retries


def _children(pid: int) -> list[int]:
    """PIDs whose parent is `pid` (from /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def test_trials_run_in_workers_under_their_budgets_xla_flags(tmp_path):
    """Trials under two flag sets, one of which this process was not started with (a
    quick heuristic: -O1; a smoke one: -O0, as the tests): with one worker, each set runs
    in a worker process started with it. Each row records its own flags, and this
    process's XLA_FLAGS are left as they were."""
    from uav_iscc import runtime

    quick = Trial("energy-min", "tiny", (), 0, "quick")
    smoke = Trial("energy-min", "tiny", (), 0, "smoke")
    assert quick.xla_flags != smoke.xla_flags and not runtime.xla_flags_set(quick.xla_flags)
    before = os.environ.get("XLA_FLAGS")
    res = runner.execute([quick, smoke], tmp_path, "local", workers=1, log=lambda s: None)
    assert not res.failed and len(res.rows) == 2
    for trial in (quick, smoke):
        row = next(r for r in res.rows if r["trial_id"] == trial.trial_id)
        flags = row["xla_flags"].split()
        assert set(trial.xla_flags) <= set(flags)
        assert "--xla_cpu_multi_thread_eigen=false" in flags
    assert os.environ.get("XLA_FLAGS") == before


def test_killed_worker_then_rerun_completes(local_run, tmp_path):
    """The process pool with 2 workers in a real process; once a trial is written, every
    worker is killed with SIGKILL mid-run. The pool breaks and the finished trials are
    kept; the unfinished ones run again in a new pool (`retries` 1) or, killed there too,
    are reported as failed; a rerun completes the rest and rewrites no finished trial."""
    _, trials, _ = local_run
    out = tmp_path / "out"
    script = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_experiments import TINY\n"
        "from uav_iscc.experiments import runner, specs\n"
        f"res = runner.execute(specs.plan([TINY], 'smoke', 1), {str(out)!r}, 'local', workers=2)\n"
        "print('FAILED', len(res.failed), 'ROWS', len(res.rows))\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )  # fmt: skip
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None:
        if len(list((out / "trials").glob("*.json"))) >= 1:
            break
        time.sleep(0.05)
    for pid in _children(proc.pid):
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr.decode()[-2000:]
    n_failed = int(stdout.split()[1])
    done_before = _mtimes(out)
    assert len(done_before) >= 1
    assert n_failed + len(done_before) == len(trials)
    res = runner.execute(trials, out, "local", workers=1, log=lambda s: None)
    assert not res.failed and len(res.rows) == len(trials)
    assert res.skipped == len(done_before)
    after = _mtimes(out)
    assert {k: after[k] for k in done_before} == done_before  # no finished trial redone


def test_written_reports_each_record_once(tmp_path):
    """The pool's look at a running chunk: a trial is reported when its record appears,
    once; one without a record, or one reported before, is not."""
    a, b, c = (Trial("local-only", "tiny", (), s, "smoke") for s in (0, 1, 2))
    runner.trial_path(tmp_path, a).parent.mkdir(parents=True)
    for t in (a, b):
        runner.trial_path(tmp_path, t).write_text(json.dumps({"trial_id": t.trial_id}))
    reported = {b.trial_id}
    got = runner.written([a, b, c], tmp_path, reported)
    assert got == [(a.trial_id, {"trial_id": a.trial_id})]
    assert reported == {a.trial_id, b.trial_id}
    assert runner.written([a, b, c], tmp_path, reported) == []
