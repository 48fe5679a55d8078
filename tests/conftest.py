"""Test setup: JAX on CPU with a persistent compilation cache (compiles once per shape)."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The suite's programs are small and compiled once each, so compiling is most of its time.
# LLVM at -O1 compiles them about a third faster (XLA's own passes are unchanged; measured:
# a tiny MAPPO update 14 s against 22 s) for code that runs about 40 % slower, which these
# short runs do not feel. Benchmarks and real runs keep XLA's default (-O2).
# XLA:CPU's classic LLVM IR emitters instead of its MLIR fusion emitters compile a tiny
# MAPPO update in 35 s instead of 57 s at -O1 (BENCHMARKS.md, "Compile time"). Real runs
# keep XLA's emitters: with the classic ones energy-min's evaluation on held-out episodes
# moves by 2 % (float rounding through its discrete choices), so stored results would
# no longer reproduce, and at -O2 they were not measurably faster.
_TEST_FLAGS = {"xla_backend_optimization_level": "1", "xla_cpu_use_fusion_emitters": "false"}
for _name, _value in _TEST_FLAGS.items():
    if _name not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --{_name}={_value}".strip()

import jax  # noqa: E402 (after the flags above)

_CACHE = Path(
    os.environ.get("UAV_ISCC_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache")
)
os.environ["UAV_ISCC_JAX_CACHE"] = str(_CACHE)  # trial workers (process pool, Ray) share it
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
