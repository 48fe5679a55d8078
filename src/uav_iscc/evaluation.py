"""Roll out a policy for whole episodes and summarise the paper's metrics."""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from uav_iscc import env
from uav_iscc.algos.heuristics import Policy
from uav_iscc.params import EnvParams


def _rollout(key: Array, params: EnvParams, policy: Policy) -> tuple[env.EnvState, dict]:
    """The episode loop (two phases per slot): (initial state, per-slot record [T, ...]).

    A slot's record holds its info, the state it started from, the MU action, the UAV
    accelerations, the key `env.step_env` got and the positions after the slot. Under jit
    the parts a caller does not use are dropped.
    """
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
    return state, out


def run_episode(key: Array, params: EnvParams, policy: Policy) -> tuple[dict, dict]:
    """One episode under `policy` (two phases per slot). Returns (per-slot info, trajectory).

    Every info entry gets a leading time axis T; the trajectory holds positions [T+1, ...].
    """
    start, out = _rollout(key, params, policy)
    traj = {k: jnp.concatenate([getattr(start, k)[None], out[k]]) for k in ("uav_pos", "mu_pos")}
    traj["target_pos"] = start.target_pos
    return out["info"], traj


# One jitted runner for the module: compiled once per (policy, shapes), reused across calls.
_run_episodes = jax.jit(jax.vmap(run_episode, in_axes=(0, None, None)), static_argnums=2)


def summarize(infos: dict[str, Any], params: EnvParams) -> dict[str, float]:
    """Per-slot averages of the objective and its parts, and violation rates (in %)."""
    i = {k: np.asarray(v) for k, v in infos.items()}
    return {
        "weighted_energy_per_slot": float(i["objective"].mean()),
        "mu_energy_per_slot_J": float(i["e_mu"].sum(-1).mean()),
        "uav_energy_per_slot_J": float(i["e_uav"].sum(-1).mean()),
        "uav_flight_energy_per_slot_J": float(i["e_fly"].sum(-1).mean()),
        "uav_compute_energy_per_slot_J": float((i["e_con"] + i["e_dd"]).sum(-1).mean()),
        "uav_radar_energy_per_slot_J": float(i["e_rad"].sum(-1).mean()),
        "mean_latency_s": float(i["latency"].mean()),
        "latency_violation_pct": 100.0 * float(i["latency_violation"].mean()),
        "radar_violation_pct": 100.0 * float(i["radar_violation"].mean()),
        "collisions": int(i["collision"].any(-1).sum()),
        "boundary_exits": int(i["boundary_violation"].sum()),
        "total_radar_rate_bps": float(i["r_rad"].sum(-1).mean()),
        "mean_uplink_rate_Mbps": float((i["rate"].sum() / max(i["offloads"].sum(), 1)) / 1e6),
        "offload_share_pct": 100.0 * float(i["offloads"].mean()),
        "mu_reward_per_slot": float(i["reward_mu"].mean()),
        "uav_reward_per_slot": float(i["reward_uav"].mean()),
    }


def evaluate(policy: Policy, params: EnvParams, episodes: int, seed: int) -> tuple[dict, dict]:
    """`episodes` seeded episodes at once (vmapped). Returns (summary, first trajectory).

    The same seed gives every policy the same initial states, targets and task draws
    up to the policies' own influence on the environment.
    """
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    infos, traj = _run_episodes(keys, params, policy)
    first = jax.tree_util.tree_map(lambda x: x[0], traj)
    return summarize(infos, params), first


def format_table(rows: dict[str, dict[str, float]], columns: list[str] | None = None) -> str:
    """A fixed-width text table: one row per policy, one column per metric."""
    columns = columns or list(next(iter(rows.values())))
    w0 = max(len("policy"), *map(len, rows))
    widths = [max(len(c), 10) for c in columns]
    head = (
        "policy".ljust(w0)
        + "  "
        + "  ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True))
    )
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        cells = [f"{r[c]:.4g}".rjust(w) for c, w in zip(columns, widths, strict=True)]
        lines.append(name.ljust(w0) + "  " + "  ".join(cells))
    return "\n".join(lines)


@functools.cache
def _learned_runner(cfg: Any, stochastic: bool = False) -> Any:
    """Episodes of a trained policy with its weights as an argument: one compile per config."""
    from uav_iscc import algos

    make = algos.sampling_policy if stochastic else algos.greedy_policy

    def run(keys: Array, params: EnvParams, weights: dict) -> tuple[dict, dict]:
        policy = make(cfg, params, weights)
        return jax.vmap(lambda k: run_episode(k, params, policy))(keys)

    return jax.jit(run)


def evaluate_learned(
    cfg: Any, params: EnvParams, weights: dict, episodes: int, seed: int, stochastic: bool = False
) -> tuple[dict, dict]:
    """`evaluate` for a trained policy: the deterministic actor of `cfg` with `weights`
    (Beta mean, most likely association), or with `stochastic` its sampled actions.

    Unlike `evaluate(algos.greedy_policy(...))`, checkpoints of one config and params of
    one shape share a single compilation.
    """
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    infos, traj = _learned_runner(cfg, stochastic)(keys, params, weights)
    first = jax.tree_util.tree_map(lambda x: x[0], traj)
    return summarize(infos, params), first


def decision_cost(cfg: Any, params: EnvParams, weights: dict, reps: int = 30) -> dict[str, float]:
    """Wall time and XLA's FLOP count of one slot's decentralised decisions of a trained
    policy: the MU actor on all K observations, then the UAV actor on all M.

    Median of `reps` jitted calls after compilation (Table I's per-decision cost).
    """
    import time

    from uav_iscc import algos

    nets = algos.make_trainer(cfg, params).nets
    _, state = env.reset(jax.random.PRNGKey(0), params)
    mu_obs = env.mu_observation(state, params)
    uav_obs = env.uav_observation(state, state.last_mu_action, params)

    def decide(w: dict, mu_obs: Array, uav_obs: Array) -> tuple:
        return nets.actor_mu.apply(w["actor_mu"], mu_obs), nets.actor_uav.apply(
            w["actor_uav"], uav_obs
        )

    compiled = jax.jit(decide).lower(weights, mu_obs, uav_obs).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    jax.block_until_ready(compiled(weights, mu_obs, uav_obs))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(weights, mu_obs, uav_obs))
        times.append(time.perf_counter() - t0)
    return {
        "decision_ms": 1e3 * float(np.median(times)),
        "decision_flops": float((cost or {}).get("flops", float("nan"))),
    }


# --------------------------------------------------------------------------- oracle gap


def run_episode_states(key: Array, params: EnvParams, policy: Policy) -> dict[str, Any]:
    """`run_episode` (same keys, same slots) that also returns what each slot started from:
    {"info": per-slot info, "state": the slot's EnvState, "mu": its MUAction, "accel": the
    UAV accelerations, "k_env": the key `env.step_env` got}, each with a leading axis T."""
    _, out = _rollout(key, params, policy)
    return {k: out[k] for k in ("info", "state", "mu", "accel", "k_env")}


_run_episodes_states = jax.jit(
    jax.vmap(run_episode_states, in_axes=(0, None, None)), static_argnums=2
)


def oracle_gap(
    policy: Policy,
    params: EnvParams,
    episodes: int,
    seed: int,
    every: int = 10,
    offset: int = 0,
    polish: bool = True,
) -> dict[str, float]:
    """Gap of `policy` to the optimisation reference (`algos.oracle`), per slot.

    Runs the policy's episodes with `evaluate`'s seeds; at every `every`-th slot (from
    `offset`) it solves `oracle.solve_slot` with the policy's own association (rho = 0 MUs
    as local), positions, UAV accelerations and the same fading key, and compares the
    env objective (`info["objective"]`, the weighted energy (37a) incl. flight and radar)
    of both. Flight and radar energy are the same for both, so the gap is the allocation
    part. Evaluate a scheme under `heuristics.policy_params(name, params)`.

    Returns the means over the visited slots: policy and oracle objective, the gap
    (absolute, J/slot, and in % of the oracle), the allocation-only parts (objective
    minus omega (e_fly + e_rad)), both latency-violation rates (% of MU-slots), the gap
    over the slots where the policy met every deadline (there the oracle is a lower
    bound on the policy up to solver accuracy), and the oracle's median solve time.
    """
    from uav_iscc.algos import oracle

    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    out = jax.device_get(_run_episodes_states(keys, params, policy))
    T = params.episode_length
    rows = []
    for e in range(episodes):
        for t in range(offset, T, every):
            info, state, mu, accel, k_env = (
                jax.tree_util.tree_map(lambda a, e=e, t=t: a[e, t], out[name])
                for name in ("info", "state", "mu", "accel", "k_env")
            )
            _, _, sol = oracle.solve_slot(
                state, mu, params, oracle.slot_key(k_env), accel, polish=polish
            )
            fixed = params.omega * float(np.sum(info["e_fly"] + info["e_rad"]))
            om = sol["metrics"]
            rows.append(
                (
                    float(info["objective"]),
                    sol["objective"],
                    fixed,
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
    gap_on = float(pol[on_time].mean() - orc[on_time].mean()) if on_time.any() else float("nan")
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
