"""The rows of docs/learning.md's ablation: from the `paper` preset to `tuned`, one change
at a time.

Each row is the previous one plus one group of the `tuned` preset's fields
(`presets.TUNED_DESIGN`, `presets.TUNED_MAPPO`); the last row is `tuned`. `specs.STUDIES`
declares the study around them (ATB-MAPPO on `default`, evaluated on validation episodes),
and the reproduction runs and reports it:

    uav-iscc reproduce --figure ablation --budget paper --seeds 3 --out runs/ablation
"""

from __future__ import annotations

from typing import Any

from uav_iscc import presets
from uav_iscc.algos.kickstart import KICKSTART

# Trainer fields of `tuned` that have a row of their own below.
_OWN_ROWS = (
    "arch", "uav_motion", "assoc", "deterministic", "compress", "compress_head", "constraints",
    *KICKSTART,
)  # fmt: skip
# (name, Design overrides, trainer overrides): cumulative, in this order.
STEPS: tuple[tuple[str, dict[str, Any], dict[str, Any]], ...] = (
    ("paper", {}, {}),
    ("+ tuned reward", {"reward": "tuned"}, {}),
    ("+ least-energy CPU shares", {"cpu_shares": "least_energy"}, {}),
    ("+ relative geometry and load", {"obs_relative": True, "obs_load": True}, {}),
    ("+ structured actors", {}, {"arch": "structured"}),
    ("+ velocity command", {}, {"uav_motion": "velocity"}),
    ("+ sequential association", {}, {"assoc": "sequential"}),
    (
        "+ trainer settings",
        {},
        {k: v for k, v in presets.TUNED_MAPPO.items() if k not in _OWN_ROWS},
    ),
    ("+ mode as the deterministic action", {}, {"deterministic": "mode"}),
    (
        "+ kickstart from energy-min",
        {},
        {k: presets.TUNED_MAPPO[k] for k in KICKSTART if k in presets.TUNED_MAPPO}
        | {"bc_steps": 0},
    ),
    ("+ no compression action", {}, {"compress": False}),
    ("+ the other late MUs in the MU reward", {"late_peer_weight": 1.0}, {}),
    ("+ expected upload time in the MU observations", {"obs_uplink": True}, {}),
    ("+ c_T = 2 J per late task", {"penalty_latency_j": 2.0}, {}),
    ("+ the median as the deterministic action", {}, {"deterministic": "median"}),
    ("+ compression on energy-min's levels", {}, {"compress": True, "compress_head": "levels"}),
    ("+ the uplink part from the UAVs' broadcasts", {"obs_uplink_source": "broadcast"}, {}),
    ("+ constraints by multipliers", {}, {"constraints": "lagrangian"}),
    (
        "+ the kickstart weight falling to 0 over training",
        {},
        {"bc_steps": presets.TUNED_MAPPO["bc_steps"]},
    ),
    ("+ only the late peers its load makes late (= tuned)", {"late_credit": "caused"}, {}),
)


def rows() -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """(name, env overrides, trainer overrides) of every row: `STEPS` accumulated."""
    env: dict[str, Any] = {}
    train: dict[str, Any] = {}
    out = []
    for name, e, t in STEPS:
        env, train = {**env, **e}, {**train, **t}
        out.append((name, dict(env), dict(train)))
    return out
