"""Process-wide JAX settings shared by the CLI and the reproduction workers."""

from __future__ import annotations

import os
from pathlib import Path


def compile_cache_dir() -> str:
    """UAV_ISCC_JAX_CACHE, default ~/.cache/uav-iscc/jax ('' turns the cache off)."""
    return os.environ.get("UAV_ISCC_JAX_CACHE", str(Path.home() / ".cache" / "uav-iscc" / "jax"))


# XLA:CPU options this project sets unless XLA_FLAGS already names them (BENCHMARKS.md,
# "Compile time: XLA's fusion emitters"): with the classic LLVM IR emitters instead of the
# MLIR fusion emitters, a tiny MAPPO update compiles in 35 s instead of 57 s at LLVM -O1
# (the test suite's level); at the default -O2 neither the compile nor the run time of
# the env and the trainers changed measurably. One setting for tests and real runs.
XLA_DEFAULTS = {"xla_cpu_use_fusion_emitters": "false"}


def set_xla_defaults() -> None:
    """Add `XLA_DEFAULTS` to XLA_FLAGS. XLA reads the variable when JAX first starts its
    backend, so this must run before the first computation (a flag set later is ignored)."""
    flags = os.environ.get("XLA_FLAGS", "")
    extra = [f"--{k}={v}" for k, v in XLA_DEFAULTS.items() if k not in flags]
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()


def configure() -> None:
    """The process-wide setup of every entry point: `set_xla_defaults()`, then
    `enable_compile_cache()`."""
    set_xla_defaults()
    enable_compile_cache()


def enable_compile_cache() -> None:
    """Persist XLA compilations across runs (in `compile_cache_dir()`)."""
    import jax

    path = compile_cache_dir()
    if path and jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
