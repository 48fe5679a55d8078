"""Policies and trainers: heuristics, MAPPO variants, MADDPG.

The trainer registry (`registry.py`) is re-exported here: `ALGOS`, `config_class(algo)`,
`make_config(algo, **overrides)`, `make_trainer(cfg, params)`, `make_train(cfg, params)`,
`greedy_policy(cfg, params, p)` and `sampling_policy(cfg, params, p)` dispatch on the
algorithm name or the config's type.
"""

from uav_iscc.algos.registry import (
    ALGOS,
    Config,
    config_class,
    greedy_policy,
    make_config,
    make_train,
    make_trainer,
    sampling_policy,
)

__all__ = [
    "ALGOS",
    "Config",
    "config_class",
    "greedy_policy",
    "make_config",
    "make_train",
    "make_trainer",
    "sampling_policy",
]
