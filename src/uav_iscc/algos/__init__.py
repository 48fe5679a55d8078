"""Policies and trainers: heuristics, MAPPO variants, MADDPG.

The trainer registry (`registry.py`) is re-exported here: `ALGOS`, `config_class(algo)`,
`make_config(algo, **overrides)`, `make_trainer(cfg, params)`, `make_train(cfg, params)`,
`deterministic_policy(cfg, params, weights)` and `sampling_policy(cfg, params, weights)`
dispatch on the algorithm name or the config's type.
"""

from uav_iscc.algos.registry import (
    ALGOS,
    Config,
    config_class,
    deterministic_policy,
    make_config,
    make_train,
    make_trainer,
    sampling_policy,
)

__all__ = [
    "ALGOS",
    "Config",
    "config_class",
    "deterministic_policy",
    "make_config",
    "make_train",
    "make_trainer",
    "sampling_policy",
]
