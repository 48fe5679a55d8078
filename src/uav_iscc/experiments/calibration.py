"""The radar calibration study of docs/model.md (item 8): who can meet R_min, and at what power.

`radar_feasibility(params, distance_m)` places every UAV at `distance_m` (horizontally, in a
random direction) from its own target, for many random target layouts, and solves the
env's radar power control (`radar.radar_power`, with the clutter of all the other UAVs).
It returns the share of UAVs that meet R_min and the power they need. The test suite
checks the calibration's two conditions with it, and

    python -m uav_iscc.experiments.calibration

prints the feasibility table of docs/model.md.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from uav_iscc import scenarios
from uav_iscc.design import EnvSpec
from uav_iscc.physics import radar


@functools.partial(jax.jit, static_argnums=(2,))
def _solve(key: jax.Array, distance_m: jax.Array, n: int, params: EnvSpec):
    M, X = params.num_uavs, params.area_side_m
    k_t, k_a = jax.random.split(key)
    tgt = (0.1 + 0.8 * jax.random.uniform(k_t, (n, M, 2))) * X  # as `env.reset` draws them
    ang = jax.random.uniform(k_a, (n, M)) * 2 * jnp.pi
    uav = tgt + distance_m * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)

    def one(u: jax.Array, t: jax.Array) -> tuple[jax.Array, jax.Array]:
        echo = radar.echo_signature(u, t, params)
        clutter = radar.clutter_signatures(u, radar.beam_direction(u, t, params), params)
        power = radar.radar_power(echo, clutter, params)
        sinr = radar.sensing_sinr(power, echo, clutter, params)
        return power, radar.estimation_rate(sinr, params)

    return jax.vmap(one)(uav, tgt)


def radar_feasibility(
    params: EnvSpec, distance_m: float, layouts: int = 500, seed: int = 0
) -> dict[str, float]:
    """Every UAV `distance_m` from its target, `layouts` random target layouts:
    {"meets_pct": share of UAV-slots with R_rad >= R_min (the env's tolerance),
    "power_median_w": median least power of those that meet it (nan if none),
    "capped_pct": share at P_rad^max}."""
    power, rate = _solve(jax.random.PRNGKey(seed), jnp.float32(distance_m), layouts, params)
    power, rate = np.asarray(power), np.asarray(rate)
    ok = rate >= params.r_rad_min_bps * (1 - 1e-3)
    return {
        "meets_pct": 100.0 * float(ok.mean()),
        "power_median_w": float(np.median(power[ok])) if ok.any() else float("nan"),
        "capped_pct": 100.0 * float((power >= params.radar_power_max_w * (1 - 1e-6)).mean()),
    }


SCENARIO_UAVS = (3, 5, 7, 10)  # M of the scenarios and of Fig. 6's sweep
DISTANCES_M = (0.0, 100.0, 200.0, 300.0, 350.0, 400.0, 500.0)


def table(supp_db: tuple[float, ...] = (0.0, -30.0, -40.0)) -> str:
    """The feasibility table (Markdown): by M, distance to target and suppression."""
    rows = ["| suppression | M | " + " | ".join(f"{d:.0f} m" for d in DISTANCES_M) + " |"]
    rows.append("|---|---|" + "---:|" * len(DISTANCES_M))
    for s in supp_db:
        for M in SCENARIO_UAVS:
            p = scenarios.get("default", num_uavs=M, clutter_suppression_db=s)
            cells = []
            for d in DISTANCES_M:
                r = radar_feasibility(p, d)
                w = r["power_median_w"]
                cells.append(f"{r['meets_pct']:.1f} % ({w:.2f} W)" if w == w else "0 %")
            rows.append(f"| {s:.0f} dB | {M} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(table())
