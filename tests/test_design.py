"""`design.Design` and `design.EnvSpec`: the MDP's design choices apart from the model,
routed by field name, validated, and a pytree whose static fields are the compiled ones."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from uav_iscc import design, presets, scenarios
from uav_iscc.design import Design, EnvSpec
from uav_iscc.params import EnvParams


def test_spec_routes_each_field_to_its_owner():
    s = design.spec(num_mus=7, omega=0.002, obs_load=True, penalty_latency_j=2.5)
    assert isinstance(s, EnvSpec) and isinstance(s, EnvParams)
    assert (s.num_mus, s.omega) == (7, 0.002)
    assert s.design == Design(obs_load=True, penalty_latency_j=2.5)
    assert not hasattr(EnvParams(), "design")  # the model alone has no design
    with pytest.raises(ValueError, match=r"unknown environment field\(s\) \['nope'\].*allowed"):
        design.spec(nope=1)


def test_replace_routes_and_keeps_the_rest():
    s = scenarios.get("tiny", **presets.design_overrides("tuned"))
    t = s.replace(num_mus=5, late_credit="count")
    assert (t.num_mus, t.design.late_credit) == (5, "count")
    assert t.design.replace(late_credit=s.design.late_credit) == s.design  # nothing else moved
    assert (t.num_uavs, t.episode_length) == (s.num_uavs, s.episode_length)
    # A whole design and one of its fields together: the field lands on the given design.
    u = s.replace(design=Design(), obs_load=True)
    assert u.design == Design(obs_load=True)


def test_design_values_are_validated_with_the_allowed_range():
    with pytest.raises(ValueError, match=r"Design.late_credit = 'all' .*'count' or 'caused'"):
        Design(late_credit="all")
    with pytest.raises(ValueError, match=r"Design.late_peer_weight = 1.5 .*\[0, 1\]"):
        Design(late_peer_weight=1.5)
    with pytest.raises(ValueError, match=r"Design.penalty_radar_j = -1.0 .*>= 0"):
        design.spec(penalty_radar_j=-1.0)
    with pytest.raises(ValueError, match=r"Design.obs_load = 'yes' .*true or false"):
        Design(obs_load="yes")  # type: ignore[arg-type]


def test_config_dicts_round_trip_and_split_the_two_specs():
    s = scenarios.get("s4-fixed", **presets.design_overrides("tuned"))
    model, d = design.to_dicts(s)
    assert set(model).isdisjoint(d) and "obs_uplink" in d and "num_mus" in model
    assert design.spec(**model, **d) == s
    # An older config.json held both in one dict: routing by name reads it the same.
    assert design.spec(**{**model, **d}) == s


def test_static_design_fields_are_the_compiled_structure_traced_ones_are_leaves():
    """Changing a static field (obs_load) gives another pytree structure, so another
    program; a traced price (penalty_latency_j) is a leaf of the same structure, and a
    jitted function sees the new value without recompiling."""
    s = scenarios.get("tiny")
    tree = jax.tree_util.tree_structure
    assert tree(s.replace(obs_load=True)) != tree(s)
    assert tree(s.replace(penalty_latency_j=3.0)) == tree(s)
    leaves, treedef = jax.tree_util.tree_flatten(s)
    assert jax.tree_util.tree_unflatten(treedef, leaves) == s
    traces = []

    @jax.jit
    def price(p: EnvSpec) -> jax.Array:
        traces.append(1)
        return jnp.asarray(p.design.penalty_latency_j) * p.num_mus

    assert float(price(s)) == 1.0 * s.num_mus
    assert float(price(s.replace(penalty_latency_j=3.0))) == 3.0 * s.num_mus
    assert len(traces) == 1
