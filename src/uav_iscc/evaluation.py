"""Roll out policies for whole episodes and summarise the paper's metrics.

Every policy is played on the same seeded episodes by one compiled program per (policy,
shapes): `episodes` for a heuristic `Policy`, `learned_episodes` for a trained config with
its weights as an argument (every checkpoint of a config shares the compilation). The
record it returns holds each slot's info and what the slot started from, so the summary
(`metrics.summarize`) and the gap to the optimisation reference (`oracle_gap`) come from
the same rollout. `evaluate_table` is the whole `uav-iscc evaluate`.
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

from uav_iscc import env
from uav_iscc.algos.policy import Policy
from uav_iscc.metrics import format_table, summarize
from uav_iscc.params import EnvParams


def _rollout(key: Array, params: EnvParams, policy: Policy) -> dict[str, Any]:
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


def run_episode(key: Array, params: EnvParams, policy: Policy) -> tuple[dict, dict]:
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

    def run(keys: Array, params: EnvParams, weights: dict) -> dict[str, Any]:
        return jax.vmap(lambda k: _rollout(k, params, make(cfg, params, weights)))(keys)

    return jax.jit(run)


def episodes(policy: Policy, params: EnvParams, n: int, seed: int) -> dict[str, Any]:
    """The numpy record of `n` seeded episodes (leading axes: episode, slot)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return jax.device_get(_episodes(keys, params, policy))


def learned_episodes(
    cfg: Any, params: EnvParams, weights: dict, n: int, seed: int, stochastic: bool = False
) -> dict[str, Any]:
    """`episodes` for a trained config's deterministic (or sampled) policy and `weights`."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    return jax.device_get(_learned_episodes(cfg, stochastic)(keys, params, weights))


def _first(record: dict[str, Any]) -> dict[str, Any]:
    return trajectory(jax.tree_util.tree_map(lambda x: x[0], record))


def evaluate(policy: Policy, params: EnvParams, n: int, seed: int) -> tuple[dict, dict]:
    """`n` seeded episodes at once (vmapped). Returns (summary, first trajectory).

    The same seed gives every policy the same initial states, targets and task draws
    up to the policies' own influence on the environment.
    """
    record = episodes(policy, params, n, seed)
    return summarize(record["info"]), _first(record)


def evaluate_learned(
    cfg: Any, params: EnvParams, weights: dict, n: int, seed: int, stochastic: bool = False
) -> tuple[dict, dict]:
    """`evaluate` for a trained policy: the deterministic actor of `cfg` with `weights`
    (Beta mean, most likely association), or with `stochastic` its sampled actions."""
    record = learned_episodes(cfg, params, weights, n, seed, stochastic)
    return summarize(record["info"]), _first(record)


def decision_cost(cfg: Any, params: EnvParams, weights: dict, reps: int = 30) -> dict[str, float]:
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


# --------------------------------------------------------------------------- oracle gap


def oracle_gap(
    record: dict[str, Any], params: EnvParams, every: int = 10, offset: int = 0
) -> dict[str, float]:
    """Gap of a policy's episodes (`episodes` / `learned_episodes` record) to the
    optimisation reference (`algos.oracle`), per slot.

    At every `every`-th slot (from `offset`) it solves `oracle.solve_slot` with the policy's
    own association (rho = 0 MUs as local), positions, UAV accelerations and the same fading
    key, and compares the env objective (`info["objective"]`, the weighted energy (37a)
    incl. flight and radar) of both. Flight and radar energy are the same for both, so the
    gap is the allocation part. Evaluate a scheme under `heuristics.policy_params`.

    Returns the means over the visited slots: policy and oracle objective, the gap
    (absolute, J/slot, and in % of the oracle), the allocation-only parts (objective
    minus omega (e_fly + e_rad)), both latency-violation rates (% of MU-slots), the gap
    over the slots where the policy met every deadline (there the oracle is a lower
    bound on the policy up to solver accuracy), and the oracle's median solve time.
    """
    from uav_iscc.algos import oracle

    if every < 1:
        raise ValueError(f"oracle_gap: every = {every!r}; allowed: an integer >= 1")
    n_ep, T = record["info"]["objective"].shape[:2]
    rows = []
    for e in range(n_ep):
        for t in range(offset, T, every):
            info, state, mu, accel, k_env = (
                jax.tree_util.tree_map(lambda a, e=e, t=t: a[e, t], record[name])
                for name in ("info", "state", "mu", "accel", "k_env")
            )
            _, _, sol = oracle.solve_slot(state, mu, params, oracle.slot_key(k_env), accel)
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
                )
            )
    r = np.asarray(rows)
    pol, orc, fixed = r[:, 0], r[:, 1], r[:, 2]
    on_time = r[:, 3] == 0
    gap = pol.mean() - orc.mean()
    gap_on = pol[on_time].mean() - orc[on_time].mean() if on_time.any() else float("nan")
    return {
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
    }


# --------------------------------------------------------------------------- the table

TABLE_COLUMNS = [
    "weighted_energy_per_slot",
    "mu_energy_per_slot_J",
    "uav_energy_per_slot_J",
    "latency_violation_pct",
    "radar_violation_pct",
    "collisions",
    "boundary_exits",
    "total_radar_rate_bps",
    "mu_reward_per_slot",
    "uav_reward_per_slot",
    "gap_to_oracle_pct",
]


def _with_gap(row: dict, record: dict, params: EnvParams, every: int) -> dict:
    gap = oracle_gap(record, params, every) if every else {}
    row["gap_to_oracle_pct"] = gap.get("gap_pct", float("nan"))
    row["gap_to_oracle_on_time_slots_pct"] = gap.get("gap_pct_on_time_slots", float("nan"))
    row["oracle_objective_same_slots"] = gap.get("oracle_objective", float("nan"))
    return row


# The most episodes of one evaluation: the largest power of two at which its record
# (`memory.estimate`) on the default network stays under 1 TiB (docs/reliability.md).
MAX_EPISODES = 2**19


def policy_names(policies: list[str]) -> list[str]:
    """The schemes `policies` name, in order without repeats, "all" for every heuristic
    and the oracle; ValueError naming the allowed schemes for an unknown one."""
    from uav_iscc.algos import heuristics

    names = list(dict.fromkeys(policies))
    if "all" in names:
        names = [*[n for n in names if n != "all"], *heuristics.POLICIES, "oracle"]
    for name in names:
        if name != "oracle":
            heuristics.get(name)
    return names


def evaluate_table(
    run_dirs: list[Path],
    policies: list[str],
    params: EnvParams | None,
    episodes_n: int,
    seed: int,
    out: Path,
    oracle_every: int = 20,
    stochastic: bool = False,
    log: Any = print,
) -> dict[str, dict[str, float]]:
    """The whole `uav-iscc evaluate`: one row per trained run's deterministic policy (row
    `<algo>:<run dir name>`, and `:sampled` with `stochastic`), per named scheme, and for
    "oracle"; every row on the same seeded episodes, with its gap to the oracle on its own
    association and positions (`oracle_every`, 0 = off). `params` are taken from the runs
    (all must agree) or given. Writes evaluation.csv/json and each run's trajectory plot
    into `out`. Checkpoints and names are checked before anything is computed."""
    from uav_iscc import plots, training
    from uav_iscc.algos import heuristics, oracle

    names = policy_names(policies)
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
    rows: dict[str, dict[str, float]] = {}
    for d, (cfg, _, runner, _, scenario) in zip(run_dirs, loaded, strict=True):
        name = f"{cfg.algo}:{d.name}"
        for sampled in (False, True) if stochastic else (False,):
            rec = learned_episodes(cfg, params, runner.weights, episodes_n, seed, sampled)
            row = name + (":sampled" if sampled else "")
            rows[row] = _with_gap(summarize(rec["info"]), rec, params, oracle_every)
            if not sampled:
                plots.trajectory_plot(
                    _first(rec), params, d / "eval_trajectory.png",
                    f"{scenario}: {cfg.algo} (deterministic), seed {seed}",
                )  # fmt: skip
    for name in names:
        if name == "oracle":  # host-side solver, slot by slot (docs/baselines.md)
            log(f"oracle: {episodes_n} episodes, about 0.05 s per slot ...")
            rows[name], _ = oracle.evaluate_oracle(params, episodes_n, seed)
            rows[name]["gap_to_oracle_pct"] = 0.0
            continue
        scheme_params = heuristics.policy_params(name, params)  # e.g. accuracy-max's radar
        rec = episodes(heuristics.get(name), scheme_params, episodes_n, seed)
        rows[name] = _with_gap(summarize(rec["info"]), rec, scheme_params, oracle_every)
    with open(out / "evaluation.csv", "w", newline="") as fh:
        cols = list(dict.fromkeys(c for r in rows.values() for c in r))
        w = csv.writer(fh)
        w.writerow(["policy", *cols])
        for name, r in rows.items():
            w.writerow([name, *[r.get(c, "") for c in cols]])
    (out / "evaluation.json").write_text(json.dumps(rows, indent=2))
    return rows


__all__ = [
    "decision_cost",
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
