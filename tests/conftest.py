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
_TEST_FLAGS = {"xla_backend_optimization_level": "0", "xla_cpu_use_fusion_emitters": "false"}
for _name, _value in _TEST_FLAGS.items():
    if _name not in os.environ.get("XLA_FLAGS", ""):
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --{_name}={_value}".strip()

import jax  # noqa: E402 (after the flags above)
import pytest  # noqa: E402

_CACHE = Path(
    os.environ.get("UAV_ISCC_JAX_CACHE", Path(__file__).resolve().parents[1] / ".jax_cache")
)
os.environ["UAV_ISCC_JAX_CACHE"] = str(_CACHE)  # trial workers (process pool, Ray) share it
jax.config.update("jax_compilation_cache_dir", str(_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)

# Scheduling (the Makefile runs `--dist loadgroup --no-loadscope-reorder`). Every file is an
# xdist group, so a worker runs a whole file (its module fixtures once), except that the
# files in SHARED_TRAINER are one group: they train the same compiled trainer (ATB-MAPPO on
# `tiny`, 4 envs x 20 slots, 5 epochs, through `training.jitted_trainer`), which one worker
# then compiles once for all of them. Groups go out heaviest first, in HEAVY_FIRST's order
# (seconds of a cold run on 2 cores, BENCHMARKS.md "Test suite"), each worker taking the
# next group as it finishes its own: the groups that start last are short ones
# (longest-processing-time-first list scheduling), so no worker runs a heavy file alone at
# the end. Files not listed keep their collection order after these.
SHARED_TRAINER = ("test_training.py", "test_mappo.py")  # ~100 s and ~75 s alone
HEAVY_FIRST = (
    *SHARED_TRAINER,
    "test_kickstart.py",  # ~55 s
    "test_experiments.py",
    "test_env_properties.py",
    "test_maddpg.py",  # ~40 s each
    "test_architecture.py",
    "test_heuristics.py",
    "test_oracle.py",  # ~25 s each
)


def pytest_collection_modifyitems(config, items) -> None:
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable
    for item in items:
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group("trainer" if name in SHARED_TRAINER else name))
