"""Association oracle: the per-slot reference that also chooses which UAV serves each MU.

`oracle.solve_slot` optimises a slot's allocation (rho, eta, edge frequencies) for a
given association. This module searches over the associations too: given the slot's
state (the UAV positions included), its fading key and the UAV accelerations, it looks
for the association a in {0, ..., M}^K (0 = local) with the fewest late MUs, then the
least weighted energy (37a), under that allocation solver.

It is a local search, not a relaxation: its value is achievable (the env's own objective
at the actions it returns), so it bounds the optimum from above, and it is at least as
good as `oracle.solve_slot` on each association it starts from. docs/baselines.md,
"Association oracle", gives the method and the brute-force check on `tiny`.

The search:

1. Each start association (e.g. the policy's own and energy-min's) is scored.
2. Gauss-Seidel passes over the MUs: MU k tries local and its `NEIGHBOURS` horizontally
   nearest UAVs, the others fixed, and takes the best move if it lowers the score; a
   pass without such a move tries swapping the UAVs of two MUs instead. The
   slot's rates of all the candidate associations of one MU come from one vmapped call of
   `slot.slot_metrics` (the rates depend on the association through the SIC sets and the
   MUs' transmit beams, `comm.effective_channels`); each UAV's allocation is
   `oracle._solve_uav` on the coarse `SEARCH_GRID`.
3. The best association found and every start are solved again by `oracle.solve_slot`
   on its full grid, and the best of these (fewest deadline violations in the env, then
   least objective) is returned.
"""

from __future__ import annotations

import itertools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from uav_iscc import env, slot
from uav_iscc.algos import oracle
from uav_iscc.design import EnvSpec

SEARCH_GRID: tuple[int, int] = (20, 6)  # (rho, eta) grid of the search: rho 0.05 ... 1, eta 0 ... 1
NEIGHBOURS: int = 2  # UAVs an MU tries besides local: the nearest ones
PASSES: int = 3  # Gauss-Seidel passes over the MUs (and the swaps)
_TOL = 1e-9  # relative improvement a move must bring
_BATCH = 4  # rows of a rate batch are padded to a multiple of this


@jax.jit
def _rate_batch(key: Array, state: env.EnvState, assocs: Array, params: EnvSpec) -> Array:
    """The slot's uplink rates [C, K] of C associations [C, K] (every associated MU sends)."""
    K, M = params.num_mus, params.num_uavs

    def rates(a: Array) -> Array:
        mu = env.MUAction(a, (a > 0).astype(jnp.float32), jnp.zeros(K))
        uav = env.UAVAction(jnp.zeros((M, 2)), jnp.zeros((M, K)))
        return slot.slot_metrics(key, state, env.Actions(mu, uav), params)[0]["rate"]

    return jax.vmap(rates)(assocs)


def association_costs(
    state: env.EnvState,
    assocs: np.ndarray,
    params: EnvSpec,
    key: Array,
    grid: tuple[int, int] = SEARCH_GRID,
) -> tuple[np.ndarray, np.ndarray]:
    """The search's score of each association [C, K] (ints in 0..M, 0 = local):
    (late MUs [C], allocation energy [C] in J).

    The energy is sum_k e_k + omega kappa_2 f_k^2 L_k over all MUs (eqs. (25)-(30)) at each
    UAV's `oracle._solve_uav` allocation on `grid`, local MUs at their DVFS frequency;
    flight and radar energy do not depend on the association and are left out.
    """
    params = params.replace(cpu_shares="request")
    assocs = np.atleast_2d(np.asarray(assocs, np.int32))
    # Batches of exactly _BATCH rows: one compiled shape, and an association's rates do
    # not depend on the size of the batch it came in (XLA's float32 bits would).
    pad = np.repeat(assocs[-1:], -len(assocs) % _BATCH, axis=0)
    padded = np.concatenate([assocs, pad]).reshape(-1, _BATCH, assocs.shape[1])
    rates = np.concatenate(
        [np.asarray(_rate_batch(key, state, jnp.asarray(b), params)) for b in padded]
    ).astype(np.float64)[: len(assocs)]
    late = np.zeros(len(assocs), np.int64)
    cost = np.zeros(len(assocs))
    for c, (a, rate) in enumerate(zip(assocs, rates, strict=True)):
        serving = np.clip(a - 1, 0, params.num_uavs - 1)
        local = np.flatnonzero(a == 0)
        if local.size:
            u = oracle._MU(state, local, np.ones_like(rate), serving, params)
            z = np.zeros((local.size, 1))
            m = oracle._model(u, z, z, z)
            late[c] += int(np.sum(m["latency"] > u.task.deadline * (1.0 + 1e-6)))
            cost[c] += float(np.sum(m["e_mu"]))
        for j in range(params.num_uavs):
            idx = np.flatnonzero(a == j + 1)
            if idx.size == 0:
                continue
            u = oracle._MU(state, idx, rate, serving, params)
            sol = oracle._solve_uav(u, False, grid)
            m = oracle._model(u, sol["rho"][:, None], sol["eta"][:, None], sol["f"][:, None])
            late[c] += int(sol["late"].sum())
            cost[c] += float(np.sum(m["e_mu"] + u.omega * m["e_edge"]))
    return late, cost


def _better(a: tuple[float, float], b: tuple[float, float]) -> bool:
    """(late, energy) a beats b: fewer late MUs, or as many and less energy."""
    return a[0] < b[0] or (a[0] == b[0] and a[1] < b[1] * (1.0 - _TOL))


def _candidates(state: env.EnvState, params: EnvSpec, neighbours: int) -> np.ndarray:
    """Options of each MU [K, 1 + n]: local (0) and its `neighbours` nearest UAVs (1..M)."""
    d = np.linalg.norm(
        np.asarray(state.mu_pos)[:, None, :] - np.asarray(state.uav_pos)[None, :, :], axis=-1
    )
    near = np.argsort(d, axis=1, kind="stable")[:, : min(neighbours, params.num_uavs)] + 1
    return np.concatenate([np.zeros((params.num_mus, 1), np.int64), near], axis=1)


def _swaps(a: np.ndarray, options: np.ndarray) -> np.ndarray:
    """Associations [S, K] that swap the UAVs of two offloading MUs k < l on different UAVs
    where each one's new UAV is among its options."""
    out = []
    for k, l in itertools.combinations(np.flatnonzero(a > 0), 2):
        if a[k] != a[l] and a[l] in options[k] and a[k] in options[l]:
            b = a.copy()
            b[k], b[l] = a[l], a[k]
            out.append(b)
    return np.asarray(out, np.int32).reshape(-1, a.size)


def search(
    state: env.EnvState,
    params: EnvSpec,
    key: Array,
    starts: list[np.ndarray],
    *,
    passes: int = PASSES,
    neighbours: int = NEIGHBOURS,
    grid: tuple[int, int] = SEARCH_GRID,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The local search (steps 1-2 of the module's docstring) from `starts` (associations
    [K]): (best association [K], {"late", "energy", "moves", "scored"}). A pass in which
    no MU's move helps tries the swaps of two MUs' UAVs (`_swaps`) before it stops."""
    starts = [np.asarray(s, np.int32) for s in starts]
    late, cost = association_costs(state, np.stack(starts), params, key, grid)
    i = min(range(len(starts)), key=lambda c: (late[c], cost[c]))
    a, best = starts[i].copy(), (late[i], cost[i])
    options = _candidates(state, params, neighbours)
    moves, scored = 0, len(starts)

    def take(cands: np.ndarray) -> bool:
        nonlocal a, best, moves, scored
        if not len(cands):
            return False
        late, cost = association_costs(state, cands, params, key, grid)
        scored += len(cands)
        j = min(range(len(cands)), key=lambda c: (late[c], cost[c]))
        if _better((late[j], cost[j]), best):
            a, best, moves = cands[j], (late[j], cost[j]), moves + 1
            return True
        return False

    for _ in range(passes):
        moved = False
        for k in range(params.num_mus):
            opts = [o for o in dict.fromkeys(options[k].tolist()) if o != a[k]]
            cands = np.repeat(a[None], len(opts), axis=0)
            cands[:, k] = opts
            moved |= take(cands)
        if not moved and not take(_swaps(a, options)):
            break
    return a, {"late": int(best[0]), "energy": float(best[1]), "moves": moves, "scored": scored}


def solve_association(
    state: env.EnvState,
    params: EnvSpec,
    key: Array,
    accel: Array | None = None,
    starts: list[Any] | None = None,
    **search_options: Any,
) -> tuple[env.MUAction, Array, dict[str, Any]]:
    """The association oracle of one slot: `oracle.solve_slot` at the association that
    `search` finds from `starts` (associations [K] in 0..M or `MUAction`s, whose rho = 0
    MUs count as local; default all-local), or at a start if that is better in the env.

    Returns (mu_action, cpu [M, K], info) as `oracle.solve_slot`, and info["assoc"] [K],
    info["search"] (the search's own summary), info["solve_s"] (all of it).
    """
    t0 = time.perf_counter()
    K = params.num_mus
    starts = (
        [np.zeros(K, np.int32)] if not starts else [oracle._as_assoc(s, params) for s in starts]
    )
    found, summary = search(state, params, key, starts, **search_options)
    best = None
    for a in [found, *starts]:
        sol = oracle.solve_slot(state, a, params, key, accel)
        score = (int(np.sum(sol[2]["metrics"]["latency_violation"])), sol[2]["objective"])
        if best is None or _better(score, best[0]):
            best = (score, a, sol)
    _, a, (mu, cpu, info) = best
    info = {**info, "assoc": a, "search": summary, "solve_s": time.perf_counter() - t0}
    return mu, cpu, info
