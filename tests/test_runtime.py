"""`runtime.traced_once`: one trace per (shapes, params), inlined, the same values."""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from uav_iscc import runtime


@struct.dataclass
class _Params:  # a frozen pytree like EnvParams: hashable when its leaves are numbers
    scale: float
    offset: float


def _counted():
    calls = []

    @runtime.traced_once
    def f(x, params):
        calls.append(1)
        return jnp.sin(x) * params.scale + params.offset

    return f, calls


def test_one_trace_per_shape_and_params_across_programs():
    f, calls = _counted()
    p, x = _Params(2.0, 1.0), jnp.arange(3.0)
    want = np.sin(np.arange(3.0)) * 2.0 + 1.0
    np.testing.assert_allclose(jax.jit(lambda x: f(x, p) + f(x, p))(x), 2 * want, rtol=1e-6)
    assert len(calls) == 1  # two call sites, one trace
    np.testing.assert_allclose(jax.jit(lambda x: 3 * f(x, p))(x), 3 * want, rtol=1e-6)
    assert len(calls) == 1  # another program, the same trace
    jax.jit(lambda x: f(x, p))(jnp.arange(4.0))
    assert len(calls) == 2  # a new shape traces again
    jax.jit(lambda x: f(x, _Params(3.0, 1.0)))(x)
    assert len(calls) == 3  # so do other (static) parameters
    np.testing.assert_allclose(f(x, p), want, rtol=1e-6)  # outside jit: one program


def test_inlined_so_the_program_is_the_undecorated_one():
    f, _ = _counted()
    p, x = _Params(2.0, 1.0), jnp.arange(3.0)
    jaxpr = jax.make_jaxpr(lambda x: f(x, p))(x).jaxpr
    assert [e.primitive.name for e in jaxpr.eqns] == ["sin", "mul", "add"]


def test_traced_and_vmapped_params_are_arguments():
    """Params that are tracers (a jit argument) or arrays (vmapped) are not hashable: the
    trace takes them as arguments, still once per shape."""
    f, calls = _counted()
    p, x = _Params(2.0, 1.0), jnp.arange(3.0)
    want = np.sin(np.arange(3.0)) * 2.0 + 1.0
    np.testing.assert_allclose(jax.jit(f)(x, p), want, rtol=1e-6)
    np.testing.assert_allclose(jax.jit(lambda x, p: f(x, p) - 1)(x, p), want - 1, rtol=1e-6)
    assert len(calls) == 1
    batch = _Params(jnp.array([1.0, 2.0]), jnp.array([0.0, 1.0]))
    got = jax.vmap(f, in_axes=(None, 0))(x, batch)
    np.testing.assert_allclose(got[1], want, rtol=1e-6)
    np.testing.assert_allclose(got[0], np.sin(np.arange(3.0)), rtol=1e-6)


def test_xla_flags_with_replaces_the_same_flags_and_keeps_the_others(monkeypatch):
    """A flag set in the base is replaced by the new setting; the base's other flags stay,
    and the new ones follow them in order."""
    base = "--xla_backend_optimization_level=2 --xla_dump_to=/tmp/d"
    got = runtime.xla_flags_with(runtime.FAST_COMPILE_FLAGS, base)
    assert got.split() == [
        "--xla_dump_to=/tmp/d",
        "--xla_backend_optimization_level=0",
        "--xla_cpu_use_fusion_emitters=false",
    ]
    monkeypatch.setenv("XLA_FLAGS", "")
    assert runtime.xla_flags_with(runtime.FAST_COMPILE_FLAGS).split() == list(
        runtime.FAST_COMPILE_FLAGS
    )
    assert not runtime.xla_flags_set(runtime.FAST_COMPILE_FLAGS)
    monkeypatch.setenv("XLA_FLAGS", base)  # the flag's name is set, but to another value
    assert not runtime.xla_flags_set(runtime.FAST_COMPILE_FLAGS)
    monkeypatch.setenv("XLA_FLAGS", runtime.xla_flags_with(runtime.FAST_COMPILE_FLAGS, ""))
    assert runtime.xla_flags_set(runtime.FAST_COMPILE_FLAGS)
