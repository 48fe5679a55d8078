"""The named scenarios (networks): the default one and the four trajectory scenarios of Fig. 11.

A scenario is a set of `EnvParams` values (the network: M, K, layouts, starts); a preset
(`presets.py`) is a set of design choices (`design.Design`) and trainer settings on top
of it."""

from __future__ import annotations

from typing import Any

from uav_iscc.design import EnvSpec, spec

_SCENARIOS: dict[str, dict[str, Any]] = {
    # Sec. IV: M = 5 UAVs, K = 25 MUs spread over the area.
    "default": {"num_uavs": 5, "num_mus": 25},
    # Fig. 11(a): random UAV starts, MUs densely clustered.
    "s1-random": {
        "num_uavs": 3,
        "num_mus": 15,
        "uav_start": "random",
        "mu_layout": "clustered",
        "num_clusters": 1,
        "cluster_std_m": 80.0,
    },
    # Fig. 11(b): UAVs start in the lower-left corner, MUs spread out.
    "s2-fixed": {"num_uavs": 3, "num_mus": 15, "uav_start": "fixed", "mu_layout": "uniform"},
    # Fig. 11(c)-(d): large scale; MUs in regions of higher concentration.
    "s3-random": {
        "num_uavs": 10,
        "num_mus": 60,
        "uav_start": "random",
        "mu_layout": "clustered",
        "num_clusters": 4,
        "cluster_std_m": 100.0,
    },
    "s4-fixed": {
        "num_uavs": 10,
        "num_mus": 60,
        "uav_start": "fixed",
        "mu_layout": "clustered",
        "num_clusters": 4,
        "cluster_std_m": 100.0,
    },
    # Tiny network for tests and smoke runs.
    "tiny": {"num_uavs": 2, "num_mus": 4, "episode_length": 20},
}


def names() -> list[str]:
    """The scenario names."""
    return list(_SCENARIOS)


def get(name: str, **overrides: Any) -> EnvSpec:
    """Scenario `name` under the paper's design, with `overrides` (model or design fields,
    routed by name, `design.spec`) applied and validated."""
    if name not in _SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; allowed: {', '.join(_SCENARIOS)}")
    return spec(**{**_SCENARIOS[name], **overrides})
