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


def run_episode(key: Array, params: EnvParams, policy: Policy) -> tuple[dict, dict]:
    """One episode under `policy` (two phases per slot). Returns (per-slot info, trajectory).

    Every info entry gets a leading time axis T; the trajectory holds positions [T+1, ...].
    """
    k_reset, k_run = jax.random.split(key)
    _, state = env.reset(k_reset, params)

    def slot(state: env.EnvState, k: Array) -> tuple[env.EnvState, tuple[dict, dict]]:
        k_mu, k_uav, k_env = jax.random.split(k, 3)
        mu = policy.mu(k_mu, state, params)
        uav = policy.uav(k_uav, state, mu, params)
        _, nxt, _, _, info = env.step_env(k_env, state, env.Actions(mu, uav), params)
        return nxt, (info, {"uav_pos": nxt.uav_pos, "mu_pos": nxt.mu_pos})

    _, (infos, traj) = jax.lax.scan(slot, state, jax.random.split(k_run, params.episode_length))
    start = {"uav_pos": state.uav_pos[None], "mu_pos": state.mu_pos[None]}
    traj = {k: jnp.concatenate([start[k], v]) for k, v in traj.items()}
    traj["target_pos"] = state.target_pos
    return infos, traj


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
def _learned_runner(cfg: Any) -> Any:
    """Episodes of a trained policy with its weights as an argument: one compile per config."""
    from uav_iscc import algos

    def run(keys: Array, params: EnvParams, weights: dict) -> tuple[dict, dict]:
        policy = algos.greedy_policy(cfg, params, weights)
        return jax.vmap(lambda k: run_episode(k, params, policy))(keys)

    return jax.jit(run)


def evaluate_learned(
    cfg: Any, params: EnvParams, weights: dict, episodes: int, seed: int
) -> tuple[dict, dict]:
    """`evaluate` for a trained policy (the deterministic actor of `cfg` with `weights`).

    Unlike `evaluate(algos.greedy_policy(...))`, checkpoints of one config and params of
    one shape share a single compilation.
    """
    keys = jax.random.split(jax.random.PRNGKey(seed), episodes)
    infos, traj = _learned_runner(cfg)(keys, params, weights)
    first = jax.tree_util.tree_map(lambda x: x[0], traj)
    return summarize(infos, params), first


def decision_cost(policy: Policy, params: EnvParams, reps: int = 30) -> dict[str, float]:
    """Wall time and XLA's FLOP count of one slot's decisions (all MUs, then all UAVs).

    Median of `reps` jitted calls on one environment, after compilation.
    """
    import time

    _, state = env.reset(jax.random.PRNGKey(0), params)

    def decide(key: Array, state: env.EnvState) -> tuple:
        k_mu, k_uav = jax.random.split(key)
        mu = policy.mu(k_mu, state, params)
        return mu, policy.uav(k_uav, state, mu, params)

    key = jax.random.PRNGKey(1)
    compiled = jax.jit(decide).lower(key, state).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    jax.block_until_ready(compiled(key, state))
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(key, state))
        times.append(time.perf_counter() - t0)
    return {
        "decision_ms": 1e3 * float(np.median(times)),
        "decision_flops": float((cost or {}).get("flops", float("nan"))),
    }
