"""Observation and action spaces for the functional API, in the style of Gymnax's `spaces`.

`observations.observation_space(params)` and `mdp.action_space(params)` build these. A space has
`sample(key)` (jittable) and `contains(x)`; the PettingZoo wrapper turns them into
Gymnasium spaces (`to_gymnasium`), so bounds live in one place. A `Tuple` holds named
parts as a NamedTuple of spaces, sampled into the same NamedTuple of arrays.

Why not gymnax itself: its spaces are 150 lines, and the package would pull in its own
environments, chex and seaborn for them.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array


class Box(NamedTuple):
    """Values in [low, high] (broadcast to `shape`), float32."""

    low: np.ndarray
    high: np.ndarray
    shape: tuple[int, ...]

    @staticmethod
    def of(low: Any, high: Any, shape: tuple[int, ...] | None = None) -> Box:
        lo, hi = np.asarray(low, np.float32), np.asarray(high, np.float32)
        shape = tuple(np.broadcast_shapes(lo.shape, hi.shape)) if shape is None else shape
        return Box(np.broadcast_to(lo, shape).copy(), np.broadcast_to(hi, shape).copy(), shape)

    def sample(self, key: Array) -> Array:
        """Uniform in the box, bounds included."""
        return jax.random.uniform(key, self.shape, minval=self.low, maxval=self.high)

    def contains(self, x: Any) -> bool:
        x = np.asarray(x)
        return bool(
            x.shape == self.shape
            and np.all(np.isfinite(x))
            and np.all(x >= self.low)
            and np.all(x <= self.high)
        )


class Discrete(NamedTuple):
    """Integers 0..n-1 (int32), `shape` of them."""

    n: int
    shape: tuple[int, ...] = ()

    def sample(self, key: Array) -> Array:
        return jax.random.randint(key, self.shape, 0, self.n)

    def contains(self, x: Any) -> bool:
        x = np.asarray(x)
        return bool(
            x.shape == self.shape
            and np.issubdtype(x.dtype, np.integer)
            and np.all((x >= 0) & (x < self.n))
        )


class Tuple(NamedTuple):
    """Named parts: `spaces` is a NamedTuple of spaces; samples are the same NamedTuple
    type (`cls`) of arrays."""

    spaces: Any
    cls: type

    def sample(self, key: Array) -> Any:
        keys = jax.random.split(key, len(self.spaces))
        return self.cls(*(s.sample(k) for s, k in zip(self.spaces, keys, strict=True)))

    def contains(self, x: Any) -> bool:
        return isinstance(x, tuple) and all(
            s.contains(v) for s, v in zip(self.spaces, x, strict=True)
        )


def to_gymnasium(space: Box | Discrete | Tuple, rows: slice | int | None = None) -> Any:
    """The Gymnasium space of one agent: `rows` picks the agent's row of a per-agent space
    (its leading axis), a Tuple becomes a `gymnasium.spaces.Dict` keyed by field name."""
    if isinstance(space, Tuple):
        names = space.cls._fields
        return gymnasium.spaces.Dict(
            {n: to_gymnasium(s, rows) for n, s in zip(names, space.spaces, strict=True)}
        )
    if isinstance(space, Discrete):
        return gymnasium.spaces.Discrete(space.n)
    lo, hi = (space.low, space.high) if rows is None else (space.low[rows], space.high[rows])
    lo, hi = np.atleast_1d(lo), np.atleast_1d(hi)
    return gymnasium.spaces.Box(lo, hi, dtype=np.float32)


def clip(space: Box, x: Array) -> Array:
    """x clipped into the box (for float32 rounding at its edges)."""
    return jnp.clip(x, space.low, space.high)
