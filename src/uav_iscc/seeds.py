"""Which seeds train, which ones design, and which ones test: the evaluation protocol's
seed convention (docs/reproduction.md, "Seeds").

* Training seeds are the integers 0 <= s < `TRAIN_SEED_LIMIT` (the CLI refuses others).
  A training run of seed s draws every key from `jax.random.PRNGKey(s)`.
* Episodes are drawn from one of two disjoint episode sets, each a base key that no
  training seed can reach (`EPISODE_SETS`):
  - "validation": every design choice (a preset's option, a scheme's constant, the
    ablation) is made on these episodes;
  - "test": the reported results. No choice looks at them.
  Episode i of a set is `jax.random.fold_in(PRNGKey(base), i)`, so the first n episodes
  of a set are the same whatever n, and every policy meets the same episodes.
"""

from __future__ import annotations

import jax
from jax import Array

TRAIN_SEED_LIMIT: int = 1_000_000
# Base seeds of the episode sets, at and above TRAIN_SEED_LIMIT (no training seed).
EPISODE_SETS: dict[str, int] = {"validation": 1_000_000, "test": 2_000_000}


def check_split(split: str) -> str:
    """`split` if it names an episode set; ValueError listing the sets otherwise."""
    if split not in EPISODE_SETS:
        raise ValueError(f"episode set {split!r}; allowed: {', '.join(EPISODE_SETS)}")
    return split


def episode_keys(split: str, n: int, start: int = 0) -> Array:
    """Keys of episodes start, ..., start + n - 1 of episode set `split`: [n] keys."""
    if n < 1:
        raise ValueError(f"episodes = {n!r}; allowed: an integer >= 1")
    base = jax.random.PRNGKey(EPISODE_SETS[check_split(split)])
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(start + jax.numpy.arange(n))
