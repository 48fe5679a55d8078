"""The trainable algorithms by name: MAPPO variants (mappo.py) and MADDPG (maddpg.py).

Every trainer has the `common.Trainer(config, params, nets, init, update)` interface, a
runner state with `.weights`, `.hyper` and `.update`, a `deterministic_policy` and a
`sampling_policy`; the functions here dispatch on the config's type.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from uav_iscc import observations
from uav_iscc.algos import common, lagrangian, maddpg, mappo, mappo_config
from uav_iscc.algos.common import Trainer
from uav_iscc.algos.policy import Policy
from uav_iscc.design import EnvSpec

ALGOS = (*mappo_config.ALGOS, *maddpg.ALGOS)  # atb-mappo, beta-mappo, pure-mappo, maddpg

Config = mappo.MAPPOConfig | maddpg.MADDPGConfig


# Trainer fields that change only the evaluation: training never reads them, so runs that
# differ only in them train the same weights bit for bit (MAPPO's deterministic point).
EVAL_ONLY = ("deterministic",)


def config_class(algo: str) -> type:
    """The config dataclass of `algo` (ValueError listing the names if unknown)."""
    if algo in mappo_config.ALGOS:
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


def training_config(cfg: Config) -> Config:
    """`cfg` with its evaluation-only fields (`EVAL_ONLY`) at their defaults: the part of
    it that decides the trained weights."""
    fields = {f.name: f.default for f in dataclasses.fields(cfg) if f.name in EVAL_ONLY}
    return dataclasses.replace(cfg, **fields)


def check_params(cfg: Config, params: EnvSpec) -> None:
    """ValueError if `cfg` cannot train under `params` (MAPPO's "lagrangian" constraints
    need the tuned reward, `lagrangian.training_params`); nothing is built or traced."""
    if isinstance(cfg, mappo.MAPPOConfig):
        lagrangian.training_params(cfg, params)


def make_trainer(cfg: Config, params: EnvSpec) -> Trainer:
    """The algorithm's `Trainer` (init / update); `params` may be traced."""
    return _module(cfg).make_trainer(cfg, params)


def make_train(cfg: Config, params: EnvSpec):
    """`train(key) -> (final runner, metrics [num_updates])`, one jittable call; vmap it
    over keys for several seeds (`common.make_train`: the pure form of the training that
    `training.train_run` runs resumably)."""
    return common.make_train(make_trainer(cfg, params), cfg.num_updates)


def deterministic_policy(cfg: Config, params: EnvSpec, weights: dict) -> Policy:
    """The trained deterministic policy of `cfg`'s algorithm (a checkpoint's mean or mode)."""
    return _module(cfg).deterministic_policy(cfg, params, weights)


def sampling_policy(cfg: Config, params: EnvSpec, weights: dict) -> Policy:
    """The trained stochastic policy (MADDPG's actors are deterministic: its deterministic one)."""
    return _module(cfg).sampling_policy(cfg, params, weights)


def actor_inputs(cfg: Config, obs: observations.Observations) -> tuple[tuple, tuple]:
    """What `cfg`'s MU and UAV actors are applied to at observations obs (their `apply`'s
    positional arguments after the weights)."""
    return _module(cfg).actor_inputs(cfg, obs)


def is_learned(method: str) -> bool:
    """Whether `method` names a trainable algorithm (else a heuristic policy)."""
    return method in ALGOS


def uses_replay(algo: str) -> bool:
    """Whether `algo` is an off-policy trainer with a replay buffer (its budget differs)."""
    return algo in maddpg.ALGOS
