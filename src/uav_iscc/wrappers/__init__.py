"""Interop wrappers: PettingZoo (parallel API) over the functional JAX environment."""

from uav_iscc.wrappers.pettingzoo import UavIsccParallelEnv

__all__ = ["UavIsccParallelEnv"]
