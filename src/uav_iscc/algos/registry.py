"""The trainable algorithms by name: MAPPO variants (mappo.py) and MADDPG (maddpg.py).

Every trainer has the `mappo.Trainer(config, params, nets, init, update)` interface, a
runner state with `.params` and `.update`, and a deterministic `greedy_policy`; the
functions here dispatch on the config's type.
"""

from __future__ import annotations

from typing import Any

from uav_iscc.algos import maddpg, mappo
from uav_iscc.algos.heuristics import Policy
from uav_iscc.params import EnvParams

ALGOS = (*mappo.ALGOS, *maddpg.ALGOS)  # atb-mappo, beta-mappo, pure-mappo, maddpg

Config = mappo.MAPPOConfig | maddpg.MADDPGConfig


def config_class(algo: str) -> type:
    """The config dataclass of `algo` (ValueError listing the names if unknown)."""
    if algo in mappo.ALGOS:
        return mappo.MAPPOConfig
    if algo in maddpg.ALGOS:
        return maddpg.MADDPGConfig
    raise ValueError(f"unknown algo {algo!r}; allowed: {', '.join(ALGOS)}")


def make_config(algo: str, **overrides: Any) -> Config:
    """`config_class(algo)(algo=algo, **overrides)`."""
    return config_class(algo)(algo=algo, **overrides)


def _module(cfg: Config):
    if isinstance(cfg, maddpg.MADDPGConfig):
        return maddpg
    if isinstance(cfg, mappo.MAPPOConfig):
        return mappo
    raise TypeError(f"not a trainer config: {type(cfg).__name__}")


def make_trainer(cfg: Config, params: EnvParams) -> mappo.Trainer:
    """The algorithm's `Trainer` (init / update); `params` may be traced."""
    return _module(cfg).make_trainer(cfg, params)


def make_train(cfg: Config, params: EnvParams):
    """`train(key) -> (final runner, metrics [num_updates])`, one jittable call."""
    return _module(cfg).make_train(cfg, params)


def greedy_policy(cfg: Config, params: EnvParams, p: dict) -> Policy:
    """The trained deterministic policy of `cfg`'s algorithm as a heuristics.Policy."""
    return _module(cfg).greedy_policy(cfg, params, p)


def sampling_policy(cfg: Config, params: EnvParams, p: dict) -> Policy:
    """The trained stochastic policy (MADDPG's actors are deterministic: its greedy one)."""
    return _module(cfg).sampling_policy(cfg, params, p)
