"""The interface every policy implements: two pure functions, one per phase of a slot.

`mu(key, state, params) -> MUAction` and `uav(key, state, mu_action, params) -> UAVAction`.
Heuristics (`heuristics.py`), trained checkpoints (`deterministic_policy`,
`sampling_policy` of each trainer) and the evaluation loop all speak it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

from jax import Array

from uav_iscc import env
from uav_iscc.design import EnvSpec


class Policy(NamedTuple):
    mu: Callable[[Array, env.EnvState, EnvSpec], env.MUAction]
    uav: Callable[[Array, env.EnvState, env.MUAction, EnvSpec], env.UAVAction]
