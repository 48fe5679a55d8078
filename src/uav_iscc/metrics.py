"""The paper's evaluation metrics of a run of slots, and the text table they print in."""

from __future__ import annotations

from typing import Any

import numpy as np


def summarize(infos: dict[str, Any], params: Any = None) -> dict[str, float]:
    """Per-slot averages of the objective and its parts, and violation rates (in %), of
    per-slot infos with leading (episode, slot) axes (`env.step`'s info, stacked)."""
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


def _cell(row: dict[str, Any], col: str) -> str:
    """`value`, or `value [low, high]` where the row has the column's interval."""
    v = row.get(col, float("nan"))
    if f"{col}_lo" in row:
        return f"{v:.4g} [{row[f'{col}_lo']:.4g}, {row[f'{col}_hi']:.4g}]"
    return f"{v:.4g}"


def format_table(rows: dict[str, dict[str, float]], columns: list[str] | None = None) -> str:
    """A fixed-width text table: one row per policy, one column per metric; a value with
    a 95 % interval (`<col>_lo`, `<col>_hi` in its row) prints as `value [low, high]`."""
    columns = columns or list(next(iter(rows.values())))
    w0 = max(len("policy"), *map(len, rows))
    widths = [max(len(c), 10, *(len(_cell(r, c)) for r in rows.values())) for c in columns]
    head = (
        "policy".ljust(w0)
        + "  "
        + "  ".join(c.rjust(w) for c, w in zip(columns, widths, strict=True))
    )
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        cells = [_cell(r, c).rjust(w) for c, w in zip(columns, widths, strict=True)]
        lines.append(name.ljust(w0) + "  " + "  ".join(cells))
    return "\n".join(lines)
