"""Test setup: JAX on CPU with a persistent compilation cache (compiles once per shape)."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax

_CACHE = Path(
    os.environ.get("UAV_ISCC_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache")
)
os.environ["UAV_ISCC_JAX_CACHE"] = str(_CACHE)  # trial workers (process pool, Ray) share it
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
