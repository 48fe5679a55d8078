"""Roll out policies for whole episodes and summarise the paper's metrics.

Every policy is played on the same episodes of an episode set (`seeds`: "validation" for
design choices, "test" for results) by one compiled program per (policy, shapes):
`episodes` for a heuristic `Policy`, `learned_episodes` for a trained config with its
weights as an argument (every checkpoint of a config shares the compilation). The record
it returns holds each slot's info and what the slot started from, so the summary
(`metrics.summarize`) and the gaps to the optimisation references (`oracle_gap`: the
allocation oracle on the policy's own association, or the association oracle) come from
the same rollout. `evaluate_table` is the whole `uav-iscc evaluate`: the protocol of
docs/reproduction.md, "Evaluation protocol".
"""

from __future__ import annotations

import csv
import functools
import json
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from uav_iscc import design, env, seeds, stats
from uav_iscc.algos.policy import Policy
from uav_iscc.design import EnvSpec
from uav_iscc.metrics import format_table, summarize


def _rollout(key: Array, params: EnvSpec, policy: Policy) -> dict[str, Any]:
    """The episode loop (two phases per slot). Returns the per-slot record [T, ...]: its
    info, the state it started from, the MU action, the UAV accelerations, the key
    `env.step_env` got and the positions after the slot; plus "start" (the reset state)."""
    k_reset, k_run = jax.random.split(key)
    _, state = env.reset(k_reset, params)

    def slot(state: env.EnvState, k: Array) -> tuple[env.EnvState, dict]:
        k_mu, k_uav, k_env = jax.random.split(k, 3)
        mu = policy.mu(k_mu, state, params)
        uav = policy.uav(k_uav, state, mu, params)
        _, nxt, _, _, info = env.step_env(k_env, state, env.Actions(mu, uav), params)
        return nxt, {
            "info": info,
            "state": state,
            "mu": mu,
            "accel": uav.accel,
            "k_env": k_env,
            "uav_pos": nxt.uav_pos,
            "mu_pos": nxt.mu_pos,
        }

    _, out = jax.lax.scan(slot, state, jax.random.split(k_run, params.episode_length))
    out["start"] = state
    return out


def run_episode(key: Array, params: EnvSpec, policy: Policy) -> tuple[dict, dict]:
    """One episode under `policy` (two phases per slot). Returns (per-slot info, trajectory).

    Every info entry gets a leading time axis T; the trajectory holds positions [T+1, ...].
    """
    out = _rollout(key, params, policy)
    return out["info"], trajectory(out)


def trajectory(out: dict[str, Any]) -> dict[str, Any]:
    """Positions [T+1, ...] (start included) and the targets of one episode's record."""
    start = out["start"]
    traj = {k: jnp.concatenate([getattr(start, k)[None], out[k]]) for k in ("uav_pos", "mu_pos")}
    traj["target_pos"] = start.target_pos
    return traj


# One jitted runner for the module: compiled once per (policy, shapes), reused across calls.
_episodes = jax.jit(jax.vmap(_rollout, in_axes=(0, None, None)), static_argnums=2)


@functools.cache
def _learned_episodes(cfg: Any, stochastic: bool) -> Any:
    """Episodes of a trained policy with its weights as an argument: one compile per config."""
    from uav_iscc import algos

    make = algos.sampling_policy if stochastic else algos.deterministic_policy

    def run(keys: Array, params: EnvSpec, weights: dict) -> dict[str, Any]:
        return jax.vmap(lambda k: _rollout(k, params, make(cfg, params, weights)))(keys)

    return jax.jit(run)


def episodes(policy: Policy, params: EnvSpec, n: int, split: str = "test") -> dict[str, Any]:
    """The numpy record of the first `n` episodes of episode set `split` (`seeds`;
    leading axes: episode, slot)."""
    return jax.device_get(_episodes(seeds.episode_keys(split, n), params, policy))


def learned_episodes(
    cfg: Any,
    params: EnvSpec,
    weights: dict,
    n: int,
    split: str = "test",
    stochastic: bool = False,
) -> dict[str, Any]:
    """`episodes` for a trained config's deterministic (or sampled) policy and `weights`."""
    keys = seeds.episode_keys(split, n)
    return jax.device_get(_learned_episodes(cfg, stochastic)(keys, params, weights))


def _first(record: dict[str, Any]) -> dict[str, Any]:
    return trajectory(jax.tree_util.tree_map(lambda x: x[0], record))


def evaluate(policy: Policy, params: EnvSpec, n: int, split: str = "test") -> tuple[dict, dict]:
    """`n` episodes of set `split` at once (vmapped). Returns (summary, first trajectory).

    Every policy meets the same initial states, targets and task draws up to its own
    influence on the environment.
    """
    record = episodes(policy, params, n, split)
    return summarize(record["info"]), _first(record)


def evaluate_learned(
    cfg: Any,
    params: EnvSpec,
    weights: dict,
    n: int,
    split: str = "test",
    stochastic: bool = False,
) -> tuple[dict, dict]:
    """`evaluate` for a trained policy: the deterministic actor of `cfg` with `weights`
    (Beta mean, most likely association), or with `stochastic` its sampled actions."""
    record = learned_episodes(cfg, params, weights, n, split, stochastic)
    return summarize(record["info"]), _first(record)


def decision_cost(cfg: Any, params: EnvSpec, weights: dict, reps: int = 30) -> dict[str, float]:
    """Wall time and XLA's FLOP count of one slot's decentralised decisions of a trained
    policy: the MU actor on all K observations, then the UAV actor on all M.

    Median of `reps` jitted calls after compilation (Table I's per-decision cost).
    """
    from uav_iscc import algos

    nets = algos.make_trainer(cfg, params).nets
    obs, _ = env.reset(jax.random.PRNGKey(0), params)  # one program (`runtime.traced_once`)
    mu_in, uav_in = algos.actor_inputs(cfg, obs)

    def decide(w: dict, mu_in: tuple, uav_in: tuple) -> tuple:
        return nets.actor_mu.apply(w["actor_mu"], *mu_in), nets.actor_uav.apply(
            w["actor_uav"], *uav_in
        )

    compiled = jax.jit(decide).lower(weights, mu_in, uav_in).compile()
    return {
        "decision_ms": 1e3 * median_wall_s(compiled, weights, mu_in, uav_in, reps=reps),
        "decision_flops": xla_flops(compiled),
    }


def xla_flops(compiled: Any) -> float:
    """XLA's FLOP count of a compiled program (`jax.jit(f).lower(...).compile()`); a loop's
    body is counted once, whatever its trip count. NaN where XLA gives none."""
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list | tuple) else cost
    return float((cost or {}).get("flops", float("nan")))


def median_wall_s(f: Any, *args: Any, reps: int) -> float:
    """Median wall time of `reps` calls of `f(*args)` (results ready), after one untimed
    call that compiles it if needed."""
    jax.block_until_ready(f(*args))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(f(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


# --------------------------------------------------------------------------- oracle gaps

ORACLES: tuple[str, ...] = ("oracle", "assoc-oracle")


@functools.cache
def _energy_min_mu() -> Any:
    from uav_iscc.algos import heuristics

    return jax.jit(heuristics.get("energy-min").mu)


def _solver(which: str, params: EnvSpec) -> Any:
    """`solve(state, mu, key, accel) -> (mu, cpu, info)` of reference `which`: "oracle"
    (`oracle.solve_slot` on the policy's own association) or "assoc-oracle"
    (`assoc_oracle.solve_association`, started from the policy's own association and
    energy-min's at the same state)."""
    from uav_iscc.algos import assoc_oracle, oracle

    if which == "oracle":
        return lambda state, mu, key, accel: oracle.solve_slot(state, mu, params, key, accel)
    if which == "assoc-oracle":

        def solve(state: env.EnvState, mu: env.MUAction, key: Array, accel: Array) -> Any:
            base = _energy_min_mu()(jax.random.PRNGKey(0), state, params)
            return assoc_oracle.solve_association(state, params, key, accel, starts=[mu, base])

        return solve
    raise ValueError(f"unknown reference {which!r}; allowed: {', '.join(ORACLES)}")


def oracle_gap(
    record: dict[str, Any],
    params: EnvSpec,
    every: int = 10,
    offset: int = 0,
    reference: str = "oracle",
) -> dict[str, Any]:
    """Gap of a policy's episodes (`episodes` / `learned_episodes` record) to an
    optimisation reference, per slot.

    At every `every`-th slot (from `offset`) it solves the reference with the policy's
    own positions, UAV accelerations and the same fading key: `reference = "oracle"`, the
    allocation oracle on the policy's own association (rho = 0 MUs as local,
    `algos.oracle`); "assoc-oracle", the association oracle (`algos.assoc_oracle`). Both
    choose the edge frequencies freely (CPU requests), a superset of what the
    least-energy rule lets a policy reach, so they are references for either rule. It
    compares the env objective (`info["objective"]`, the weighted energy (37a) incl.
    flight and radar) of both. Flight and radar energy are the same for both, so the gap
    is the allocation part (and with "assoc-oracle" the association).

    Returns the means over the visited slots: policy and reference objective, the gap
    (absolute, J/slot, and in % of the reference), the allocation-only parts (objective
    minus omega (e_fly + e_rad)), both latency-violation rates (% of MU-slots), the gap
    over the slots where the policy met every deadline, the reference's median solve
    time, and per episode ("episode_policy", "episode_oracle", "episode_oracle_late_pct":
    lists over the episodes) for intervals.
    """
    from uav_iscc.algos import oracle

    if every < 1:
        raise ValueError(f"oracle_gap: every = {every!r}; allowed: an integer >= 1")
    solve = _solver(reference, params)
    n_ep, T = record["info"]["objective"].shape[:2]
    if offset >= T:
        raise ValueError(f"oracle_gap: offset = {offset!r}; allowed: 0 <= offset < {T}")
    rows = []
    for e in range(n_ep):
        for t in range(offset, T, every):
            info, state, mu, accel, k_env = (
                jax.tree_util.tree_map(lambda a, e=e, t=t: a[e, t], record[name])
                for name in ("info", "state", "mu", "accel", "k_env")
            )
            _, _, sol = solve(state, mu, oracle.slot_key(k_env), accel)
            om = sol["metrics"]
            rows.append(
                (
                    float(info["objective"]),
                    sol["objective"],
                    params.omega * float(np.sum(info["e_fly"] + info["e_rad"])),
                    float(np.mean(info["latency_violation"])),
                    float(np.mean(om["latency_violation"])),
                    sol["solve_s"],
                    params.omega * float(np.sum(om["e_fly"] + om["e_rad"])),
                    e,
                )
            )
    r = np.asarray(rows)
    pol, orc, fixed = r[:, 0], r[:, 1], r[:, 2]
    on_time = r[:, 3] == 0
    gap = pol.mean() - orc.mean()
    gap_on = pol[on_time].mean() - orc[on_time].mean() if on_time.any() else float("nan")
    by_ep = [r[r[:, 7] == e] for e in range(n_ep)]
    return {
        "reference": reference,
        "slots": len(r),
        "policy_objective": float(pol.mean()),
        "oracle_objective": float(orc.mean()),
        "gap_abs": float(gap),
        "gap_pct": float(100.0 * gap / orc.mean()),
        "policy_allocation": float((pol - fixed).mean()),
        "oracle_allocation": float((orc - r[:, 6]).mean()),
        "allocation_gap_pct": float(100.0 * gap / (orc - r[:, 6]).mean()),
        "policy_latency_violation_pct": 100.0 * float(r[:, 3].mean()),
        "oracle_latency_violation_pct": 100.0 * float(r[:, 4].mean()),
        "on_time_slots": int(on_time.sum()),
        "gap_pct_on_time_slots": float(100.0 * gap_on / orc[on_time].mean())
        if on_time.any()
        else float("nan"),
        "oracle_solve_s_median": float(np.median(r[:, 5])),
        "episode_policy": [float(b[:, 0].mean()) for b in by_ep],
        "episode_oracle": [float(b[:, 1].mean()) for b in by_ep],
        "episode_oracle_late_pct": [100.0 * float(b[:, 4].mean()) for b in by_ep],
    }


# --------------------------------------------------------------------------- the table

# The printed columns (evaluation.csv and .json hold every metric).
TABLE_COLUMNS = [
    "weighted_energy_per_slot",
    "latency_violation_pct",
    "radar_violation_pct",
    "gap_to_oracle_pct",
    "gap_to_assoc_oracle_pct",
    "p_improvement",
]
# Columns with a 95 % interval (`<col>_lo`, `<col>_hi` in each row).
INTERVAL_COLUMNS = (
    "weighted_energy_per_slot",
    "latency_violation_pct",
    "radar_violation_pct",
    "mu_energy_per_slot_J",
    "uav_energy_per_slot_J",
)
_GAPS = {"oracle": "gap_to_oracle_pct", "assoc-oracle": "gap_to_assoc_oracle_pct"}


def episode_scores(infos: dict[str, Any]) -> dict[str, list[float]]:
    """`metrics.summarize`'s metrics of each episode (infos with leading episode and slot
    axes): {metric: [one value per episode]}."""
    n = np.asarray(infos["objective"]).shape[0]
    per = [summarize(jax.tree_util.tree_map(lambda x, e=e: x[e : e + 1], infos)) for e in range(n)]
    return {k: [float(p[k]) for p in per] for k in per[0]}


def _scored_row(
    summaries: list[dict[str, float]], runs: list[dict[str, list[float]]]
) -> dict[str, Any]:
    """A table row from one or more runs: each metric the mean over runs of the run's
    `summarize` (so counts such as collisions stay totals over the episodes), and each of
    `INTERVAL_COLUMNS` its 95 % interval over runs (two or more runs) or over the run's
    per-episode scores (one run)."""
    row: dict[str, Any] = {"runs": len(runs)}
    for k in summaries[0]:
        row[k] = float(np.mean([s[k] for s in summaries]))
    for k in INTERVAL_COLUMNS:
        vals = [np.mean(r[k]) for r in runs] if len(runs) > 1 else runs[0][k]
        _, row[f"{k}_lo"], row[f"{k}_hi"] = stats.interval(vals)
    row["interval_over"] = "runs" if len(runs) > 1 else "episodes"
    return row


def _add_gap(row: dict, gap: dict, column: str) -> None:
    row[column] = gap["gap_pct"]
    row[f"{column}_slots"] = gap["slots"]
    row[f"{column}_on_time_slots"] = gap["gap_pct_on_time_slots"]
    row[f"{column}_reference_objective"] = gap["oracle_objective"]
    row[f"{column}_policy_objective"] = gap["policy_objective"]


def _gaps(record: dict, params: EnvSpec, every: dict[str, int]) -> dict[str, dict]:
    return {ref: oracle_gap(record, params, n, reference=ref) for ref, n in every.items() if n}


def _group_gaps(row: dict, gaps: list[dict[str, dict]]) -> None:
    """Gap columns of a row of one or more runs: the mean of the runs' gaps, with its
    interval over runs (several) or the paired interval over episodes (one run)."""
    for ref, column in _GAPS.items():
        if not all(ref in g for g in gaps):
            continue
        if len(gaps) == 1:
            g = gaps[0][ref]
            _add_gap(row, g, column)
            _, row[f"{column}_lo"], row[f"{column}_hi"] = stats.gap_interval(
                g["episode_policy"], g["episode_oracle"]
            )
        else:
            row[column], row[f"{column}_lo"], row[f"{column}_hi"] = stats.interval(
                [g[ref]["gap_pct"] for g in gaps]
            )
            row[f"{column}_slots"] = sum(g[ref]["slots"] for g in gaps)


def _reference_row(gap: dict, base: float) -> dict[str, Any]:
    """The row of a reference from `oracle_gap` on energy-min's episodes, whose weighted
    energy over all slots is `base`. The reference is solved on the visited slots only, so
    its weighted energy is the ratio estimate base x (reference / energy-min on the visited
    slots), with the paired interval of that ratio over episodes; its lateness is that of
    the visited slots."""
    row: dict[str, Any] = {"runs": 1, "interval_over": "episodes", "slots": gap["slots"]}
    g, g_lo, g_hi = stats.gap_interval(gap["episode_policy"], gap["episode_oracle"])
    col = "weighted_energy_per_slot"
    row[col], row[f"{col}_lo"], row[f"{col}_hi"] = (base / (1 + x / 100) for x in (g, g_hi, g_lo))
    col = "latency_violation_pct"
    row[col], row[f"{col}_lo"], row[f"{col}_hi"] = stats.interval(gap["episode_oracle_late_pct"])
    row["visited_slots_objective"] = gap["oracle_objective"]
    row["visited_slots_energy_min_objective"] = gap["policy_objective"]
    row["oracle_solve_s_median"] = gap["oracle_solve_s_median"]
    return row


# The most episodes of one evaluation: the largest power of two at which its record
# (`memory.estimate`) on the default network stays under 1 TiB (docs/reliability.md).
MAX_EPISODES = 2**19


def policy_names(policies: list[str]) -> list[str]:
    """The schemes `policies` name, in order without repeats, "all" for every heuristic
    and both references (`ORACLES`); ValueError naming the allowed schemes for an unknown
    one."""
    from uav_iscc.algos import heuristics

    names = list(dict.fromkeys(policies))
    if "all" in names:
        names = [*[n for n in names if n != "all"], *heuristics.POLICIES, *ORACLES]
    names = list(dict.fromkeys(names))
    for name in names:
        if name not in ORACLES:
            heuristics.get(name)
    return names


def _improvement(rows: dict, scores: dict, learned: list[str], schemes: list[str]) -> None:
    """Each learned row's probability of improvement over the scheme of least weighted
    energy: over runs (`stats.probability_of_improvement`) and over (run, episode) pairs."""
    if not schemes:
        return
    best = min(schemes, key=lambda n: rows[n]["weighted_energy_per_slot"])
    y = scores[best][0]["weighted_energy_per_slot"]
    for row in learned:
        runs = scores[row]
        x = [np.mean(r["weighted_energy_per_slot"]) for r in runs]
        rows[row]["p_improvement"] = stats.probability_of_improvement(x, [np.mean(y)])
        rows[row]["p_improvement_episodes"] = float(
            np.mean([np.asarray(r["weighted_energy_per_slot"]) < y for r in runs])
        )
        rows[row]["p_improvement_over"] = best


def _write(out: Path, rows: dict, scores: dict, protocol: dict, marl: dict) -> None:
    """evaluation.csv (scalars), evaluation.json (protocol, rows with their runs'
    per-episode scores) and marl_eval.json into `out`."""
    with open(out / "evaluation.csv", "w", newline="") as fh:
        flat = {n: {k: v for k, v in r.items() if not isinstance(v, list)} for n, r in rows.items()}
        cols = list(dict.fromkeys(c for r in flat.values() for c in r))
        w = csv.writer(fh)
        w.writerow(["policy", *cols])
        for name, r in flat.items():
            w.writerow([name, *[r.get(c, "") for c in cols]])
    doc = {
        "protocol": protocol,
        "rows": {n: r | {"episode_scores": scores.get(n)} for n, r in rows.items()},
    }
    (out / "evaluation.json").write_text(json.dumps(doc, indent=1, default=str))
    (out / "marl_eval.json").write_text(json.dumps(marl, indent=1))


def evaluate_table(
    run_dirs: list[Path],
    policies: list[str],
    params: EnvSpec | None,
    episodes_n: int,
    split: str,
    out: Path,
    oracle_every: int = 20,
    assoc_oracle_every: int = 0,
    stochastic: bool = False,
    log: Any = print,
) -> dict[str, dict[str, Any]]:
    """The whole `uav-iscc evaluate`, under one environment: the runs' `EnvSpec` (all
    must agree) or the given `params`. Every policy plays the first `episodes_n` episodes
    of set `split` (`seeds`).

    Rows: one per trained run's deterministic policy (`<algo>:<run dir name>`, and
    `:sampled` with `stochastic`); one per group of runs of the same config and
    environment, `<algo> (<n> runs)`, when a group has several; one per named scheme
    (run under the same rules: `heuristics.policy_params`, `heuristics.cpu_action`); and
    one per named reference, "oracle" (energy-min's association and flight, the
    allocation oracle) and "assoc-oracle" (energy-min's flight, the association oracle),
    each solved on the visited slots of energy-min's episodes (`_reference_row`). Each
    value has a 95 % interval (`stats`): over runs where a row has several, else over
    episodes. Every policy row carries its gap
    to the allocation oracle on its own association and flight (`oracle_every`, 0 =
    off); learned rows and energy-min also to the association oracle on their own flight
    (`assoc_oracle_every`, 0 = off, the costlier search). Learned rows carry the
    probability of improvement over the best scheme in the table (least weighted energy;
    random excluded).

    Writes evaluation.csv, evaluation.json ({"protocol", "rows"}, with every run's
    per-episode scores), marl_eval.json (`stats.marl_eval`) and each run's trajectory
    plot into `out`. Checkpoints and names are checked before anything is computed.
    """
    from uav_iscc import plots, training
    from uav_iscc.algos import heuristics

    seeds.check_split(split)
    names = policy_names(policies)
    every = {"oracle": oracle_every, "assoc-oracle": assoc_oracle_every}
    for ref in ORACLES:
        if ref in names and not every[ref]:
            flag = "--oracle-every" if ref == "oracle" else "--assoc-oracle-every"
            raise ValueError(f"the {ref} row needs {flag} >= 1 (got 0)")
    loaded = [training.load_run(d) for d in run_dirs]
    for d, (_, run_params, *_rest) in zip(run_dirs, loaded, strict=True):
        if params is not None and run_params != params:
            raise ValueError(
                f"{d} was trained on other environment params than {run_dirs[0]}; "
                "evaluate them separately"
            )
        params = run_params
    if params is None:
        raise ValueError("nothing to evaluate: give run directories and/or policy names")
    out.mkdir(parents=True, exist_ok=True)
    rows: dict[str, dict[str, Any]] = {}
    scores: dict[str, list[dict[str, list[float]]]] = {}  # row -> per-run episode scores
    summaries: dict[str, list[dict[str, float]]] = {}  # row -> per-run `summarize`
    groups: dict[Any, list[str]] = {}
    gaps: dict[str, dict[str, dict]] = {}
    marl: dict[str, list[dict[str, Any]]] = {}
    scenario = "custom"
    for d, (cfg, _, runner, seed, scenario) in zip(run_dirs, loaded, strict=True):
        name = f"{cfg.algo}:{d.name}"
        for sampled in (False, True) if stochastic else (False,):
            rec = learned_episodes(cfg, params, runner.weights, episodes_n, split, sampled)
            row = name + (":sampled" if sampled else "")
            scores[row] = [episode_scores(rec["info"])]
            summaries[row] = [summarize(rec["info"])]
            rows[row] = _scored_row(summaries[row], scores[row])
            rows[row] |= {"seed": seed, "run_dir": str(d)}
            gaps[row] = _gaps(rec, params, every)
            _group_gaps(rows[row], [gaps[row]])
            groups.setdefault((cfg, sampled), []).append(row)
            steps = int(runner.update) * int(cfg.num_envs * cfg.rollout_steps)
            marl.setdefault(cfg.algo + (":sampled" if sampled else ""), []).append(
                {"step_count": steps, "metrics": scores[row][0]}
            )
            if not sampled:
                plots.trajectory_plot(
                    _first(rec), params, d / "eval_trajectory.png",
                    f"{scenario}: {cfg.algo} (deterministic), {split} episode 0",
                )  # fmt: skip
    learned = [r for g in groups.values() for r in g]
    for (cfg, sampled), members in groups.items():
        if len(members) > 1:
            row = f"{cfg.algo}{':sampled' if sampled else ''} ({len(members)} runs)"
            scores[row] = [scores[m][0] for m in members]
            summaries[row] = [summaries[m][0] for m in members]
            rows[row] = _scored_row(summaries[row], scores[row])
            _group_gaps(rows[row], [gaps[m] for m in members])
            learned.append(row)
    refs = [n for n in names if n in ORACLES]
    schemes = [n for n in names if n not in ORACLES]
    records: dict[str, dict] = {}
    for name in schemes + (["energy-min"] if refs and "energy-min" not in schemes else []):
        scheme_params = heuristics.policy_params(name, params)  # e.g. accuracy-max's radar
        records[name] = episodes(heuristics.get(name), scheme_params, episodes_n, split)
        if name not in schemes:
            continue
        scores[name] = [episode_scores(records[name]["info"])]
        summaries[name] = [summarize(records[name]["info"])]
        rows[name] = _scored_row(summaries[name], scores[name])
        # The association oracle's gap on energy-min only among the schemes (its row's
        # episodes); on every learned row.
        own = every if name == "energy-min" else {"oracle": oracle_every}
        gaps[name] = _gaps(records[name], scheme_params, own)
        _group_gaps(rows[name], [gaps[name]])
        marl[name] = [{"step_count": 0, "metrics": scores[name][0]}]
    for ref in refs:
        log(f"{ref}: every {every[ref]}-th slot of {episodes_n} episodes of energy-min ...")
        g = gaps.get("energy-min", {}).get(ref) or oracle_gap(
            records["energy-min"], params, every[ref], reference=ref
        )
        base = summaries.get("energy-min", [summarize(records["energy-min"]["info"])])[0]
        rows[ref] = _reference_row(g, base["weighted_energy_per_slot"])
    _improvement(rows, scores, learned, [n for n in schemes if n != "random"])
    model, design_fields = design.to_dicts(params)
    protocol = {
        "split": split,
        "episodes": episodes_n,
        "episode_set_base_seed": seeds.EPISODE_SETS[split],
        "environment": model,
        "design": design_fields,
        "oracle_every": oracle_every,
        "assoc_oracle_every": assoc_oracle_every,
        "interval": f"{stats.CONFIDENCE:.0%} percentile bootstrap, over runs (several) "
        "or episodes (one run)",
    }
    _write(out, rows, scores, protocol, stats.marl_eval({scenario: marl}))
    return rows


# The design fields that set the rules every row runs under, named in the table's header.
RULE_FIELDS = ("cpu_shares", "reward", "penalty_latency_j", "late_peer_weight", "late_credit")


__all__ = [
    "ORACLES",
    "RULE_FIELDS",
    "TABLE_COLUMNS",
    "decision_cost",
    "episode_scores",
    "episodes",
    "evaluate",
    "evaluate_learned",
    "evaluate_table",
    "format_table",
    "learned_episodes",
    "median_wall_s",
    "oracle_gap",
    "policy_names",
    "run_episode",
    "summarize",
    "trajectory",
    "xla_flops",
]
