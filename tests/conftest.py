"""Test setup: JAX on CPU with a persistent compilation cache (compiles once per shape)."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The suite's programs are small and compiled once each, so compiling is most of its time.
# LLVM at -O0 compiles them about 40 % faster than -O1 (XLA's own passes are unchanged;
# measured: a tiny ATB-MAPPO update 8 s against 14 s, 14 s at -O1 against 22 s at -O2) for
# code that runs about twice as slow (58 ms an update against 28 ms), which these short
# runs do not feel: the whole suite took 5 min 34 s against 7 min 14 s at -O1.
# XLA:CPU's classic LLVM IR emitters instead of its MLIR fusion emitters compile a tiny
# MAPPO update in 35 s instead of 57 s at -O1 (BENCHMARKS.md, "Compile time"). Real runs
# keep XLA's emitters: with the classic ones energy-min's evaluation on held-out episodes
# moves by 2 % (float rounding through its discrete choices), so stored results would
# no longer reproduce, and at -O2 they were not measurably faster.
# Across programs: two XLA programs that compute the same value (a step's auto-reset and
# `reset`, a vmapped and a plain init) may round it differently by an ulp, so tests that
# compare across programs allow float32 rounding (rtol 1e-6); bit-exact claims (resume,
# determinism) compare one program with itself.
# These are the short budgets' flags (`runtime.FAST_COMPILE_FLAGS`), so the reproduction
# tests run their smoke trials in this process (they replace any setting of the same
# flags). Importing uav_iscc does not start JAX's backend, which reads XLA_FLAGS when it
# starts.
from uav_iscc.runtime import FAST_COMPILE_FLAGS, xla_flags_with

os.environ["XLA_FLAGS"] = xla_flags_with(FAST_COMPILE_FLAGS)

import jax
from hypothesis import settings

# Hypothesis profiles: "ci" (the default: few examples, the same ones every run) and
# "nightly" (`pytest --hypothesis-profile nightly`: many more, new ones each run). Tests
# that want the profile's number of examples set none of their own.
settings.register_profile("ci", max_examples=30, deadline=None, derandomize=True, database=None)
settings.register_profile("nightly", max_examples=1000, deadline=None)
settings.load_profile("ci")

_CACHE = Path(
    os.environ.get("UAV_ISCC_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache")
)
os.environ["UAV_ISCC_JAX_CACHE"] = str(_CACHE)  # trial workers (process pool, Ray) share it
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

# Heaviest files first (seconds of a cold run on 2 cores, BENCHMARKS.md "Test suite"). The
# Makefile runs `--dist loadfile --no-loadscope-reorder`, so xdist hands whole files to the
# workers in this order, each worker taking the next one as it finishes its own: the files
# that start last are short ones (longest-processing-time-first list scheduling), and no
# worker runs a heavy file alone at the end. Files not listed keep their order after these.
HEAVY_FIRST = (
    "test_training.py",  # ~100 s
    "test_mappo.py",  # ~75 s
    "test_memory.py",  # traces every trainer, and the sizes at their bounds
    "test_kickstart.py",
    "test_env_properties.py",  # ~55 s each
    "test_experiments.py",
    "test_maddpg.py",  # ~45 s each
    "test_heuristics.py",
    "test_architecture.py",
    "test_oracle.py",  # ~25 s each
    "test_networks.py",
    "test_env.py",
)


def pytest_collection_modifyitems(config, items) -> None:
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable
