"""Process-wide JAX settings shared by the CLI and the reproduction workers."""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

# LLVM at -O0 and XLA:CPU's classic LLVM IR emitters instead of its MLIR fusion emitters.
# A program compiles in about a third of the time (a quick-budget ATB-MAPPO update 8.6 s
# against 26.5 s) and runs up to 4x slower (the paper's update 14.5 s against 3.3 s), so
# the flags pay off for short runs only: the `quick` and `smoke` budgets and the tests.
# They change float rounding, so results under them differ from those under XLA's
# defaults (BENCHMARKS.md, "Reproduction, quick budget").
FAST_COMPILE_FLAGS = ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false")
# The same at LLVM -O1: a heuristic's evaluation program compiles in 5.4 s (-O0: 2.7 s,
# XLA's defaults: 9.7 s) and runs 2 episodes in 1.0 s (-O0: 3.7 s, defaults: 0.9 s).
BALANCED_COMPILE_FLAGS = (
    "--xla_backend_optimization_level=1",
    "--xla_cpu_use_fusion_emitters=false",
)

# A reproduction worker's: one XLA thread, so the workers share the cores instead of
# fighting for them.
WORKER_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)


def _flag_name(flag: str) -> str:
    return flag.lstrip("-").split("=", 1)[0]


def xla_flags_with(flags: tuple[str, ...], base: str | None = None) -> str:
    """XLA_FLAGS `base` (default: the environment's) with `flags` appended, each replacing
    a setting of the same flag in `base`; base's other flags are kept."""
    base = os.environ.get("XLA_FLAGS", "") if base is None else base
    names = {_flag_name(f) for f in flags}
    return " ".join([*(f for f in base.split() if _flag_name(f) not in names), *flags])


def xla_flags_set(flags: tuple[str, ...]) -> bool:
    """Whether the environment's XLA_FLAGS already hold each of `flags`, value included."""
    return set(flags) <= set(os.environ.get("XLA_FLAGS", "").split())


def compile_cache_dir() -> str:
    """UAV_ISCC_JAX_CACHE, default ~/.cache/uav-iscc/jax ('' turns the cache off)."""
    return os.environ.get("UAV_ISCC_JAX_CACHE", str(Path.home() / ".cache" / "uav-iscc" / "jax"))


def enable_compile_cache() -> None:
    """Persist XLA compilations across runs (in `compile_cache_dir()`)."""
    import jax

    path = compile_cache_dir()
    if path and jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def traced_once(f: Callable[..., Any]) -> Callable[..., Any]:
    """`f(..., params)` with its trace cached per (argument shapes, `params`).

    `jax.jit(f, inline=True)`: inside a jitted program the call is inlined, so the program
    (and every result) is the one `f` itself gives, but a second call with the same
    shapes reuses the first trace instead of tracing `f` again (per process; `vmap` of it
    batches the cached trace). A rollout traces each observation several times, and a
    trainer, its evaluation and the oracle trace the same environment again: caching cut
    a tiny MAPPO update's trace and lowering from 5.0 s to 3.4 s (BENCHMARKS.md,
    "Tracing"). Called outside `jit`, `f` runs as one compiled program, not op by op.

    `params`, the last positional argument, is static where it is hashable (Python
    numbers: folded into the program as constants, as without the cache) and an
    argument of the trace where it is not (traced or vmapped parameters, as the trainers
    pass them).
    """
    import jax

    static = jax.jit(f, static_argnums=-1, inline=True)
    traced = jax.jit(f, inline=True)

    @functools.wraps(f)
    def call(*args: Any) -> Any:
        try:
            hash(args[-1])
        except TypeError:
            return traced(*args)
        return static(*args)

    return call
