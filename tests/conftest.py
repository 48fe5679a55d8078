"""Test setup: JAX on CPU with a persistent compilation cache (compiles once per shape)."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The suite's programs are small and compiled once each, so compiling is most of its time.
# LLVM at -O1 compiles them about a third faster (XLA's own passes are unchanged; measured:
# a tiny MAPPO update 14 s against 22 s) for code that runs about 40 % slower, which these
# short runs do not feel. Benchmarks and real runs keep XLA's default (-O2).
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=1"
    ).strip()

from uav_iscc import runtime  # starts no JAX backend

runtime.set_xla_defaults()  # the flags real runs compile with (runtime.XLA_DEFAULTS)

import jax  # noqa: E402

_CACHE = Path(
    os.environ.get("UAV_ISCC_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache")
)
os.environ["UAV_ISCC_JAX_CACHE"] = str(_CACHE)  # trial workers (process pool, Ray) share it
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
