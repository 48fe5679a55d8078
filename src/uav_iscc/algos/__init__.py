"""Policies and trainers: heuristics, MAPPO variants, MADDPG.

The trainer registry (`registry.py`) is re-exported here: `ALGOS`, `config_class(algo)`,
`make_config(algo, **overrides)`, `check_params(cfg, params)`, `make_trainer(cfg, params)`,
`make_train(cfg, params)`, `deterministic_policy(cfg, params, weights)`,
`sampling_policy(cfg, params, weights)` and `actor_inputs(cfg, obs)` dispatch on the
algorithm name or the config's type.
"""

from uav_iscc.algos.registry import (
    ALGOS,
    Config,
    actor_inputs,
    check_params,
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
    "actor_inputs",
    "check_params",
    "config_class",
    "deterministic_policy",
    "make_config",
    "make_train",
    "make_trainer",
    "sampling_policy",
]
