"""Process-wide JAX settings shared by the CLI and the reproduction workers."""

from __future__ import annotations

import os
from pathlib import Path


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
