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
from uav_iscc.params import EnvParams


class Policy(NamedTuple):
    mu: Callable[[Array, env.EnvState, EnvParams], env.MUAction]
    uav: Callable[[Array, env.EnvState, env.MUAction, EnvParams], env.UAVAction]
