"""The package's structure, one owner per idea: no import cycles, every layer
imports only layers below it, and the observation layout has one owner
(observations.py), so adding observation parts leaves every consumer working.
"""

from __future__ import annotations

import ast
import warnings
from pathlib import Path

import jax
import numpy as np
import pytest

from uav_iscc import env, mdp, observations, scenarios

SRC = Path(__file__).resolve().parents[1] / "src" / "uav_iscc"

# Layers, lowest first; a module may import its own layer's modules and lower layers only.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("params", "design", "scenarios", "spaces", "runtime", "metrics", "runlog", "seeds", "stats"),
    ("physics",),
    ("mdp",),  # the state and action types every env module speaks in
    ("slot",),  # one slot's physics
    ("observations", "rewards"),
    ("env",),  # reset / step: draws episodes and tasks, moves the state on
    ("agents", "wrappers", "plots"),
    ("algos",),
    ("presets", "training", "evaluation"),
    ("experiments", "memory"),
    ("cli",),
)


def _module_name(path: Path) -> str:
    rel = path.relative_to(SRC).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join(["uav_iscc", *parts])


def _imports() -> dict[str, set[str]]:
    """Every uav_iscc module -> the uav_iscc modules it imports (at any depth in the file)."""
    mods = {_module_name(p): p for p in SRC.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
        for node in ast.walk(ast.parse(path.read_text())):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                    base = f"{base}.{node.module}" if node.module else base
                # `from pkg import sub` imports the submodule; `from mod import x` the module.
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in mods]
                names = subs or [base]
            for n in names:
                if n in mods and n != mod:
                    graph[mod].add(n)
    return graph


def _layer(mod: str) -> int:
    top = mod.split(".")[1] if "." in mod else ""
    for i, layer in enumerate(LAYERS):
        if top in layer:
            return i
    raise AssertionError(f"{mod} is in no layer of LAYERS: add it")


def _find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import cycle of `graph` as a list of modules (empty if there is none)."""
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> list[str]:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return [*stack[stack.index(n) :], n]
            if n not in state and (found := visit(n, [*stack, n])):
                return found
        state[m] = 2
        return []

    for m in sorted(graph):
        if m not in state and (found := visit(m, [m])):
            return found
    return []


def test_no_import_cycles():
    cycle = _find_cycle(_imports())
    assert not cycle, "import cycle: " + " -> ".join(cycle)


def test_every_layer_imports_only_layers_below():
    bad = [
        f"{m} (layer {_layer(m)}) imports {n} (layer {_layer(n)})"
        for m, targets in _imports().items()
        for n in targets
        if m != "uav_iscc" and n != "uav_iscc" and _layer(n) > _layer(m)
    ]
    assert not bad, "\n".join(bad)


def test_the_checks_can_fail():
    """On made-up graphs: a physics module importing env is an upward import, and the
    evaluation <-> oracle cycle that existed before is found."""
    graph = {"uav_iscc.physics.radar": {"uav_iscc.env"}, "uav_iscc.env": set()}
    up = [(m, n) for m, t in graph.items() for n in t if _layer(n) > _layer(m)]
    assert up == [("uav_iscc.physics.radar", "uav_iscc.env")]
    old = {"a.evaluation": {"a.oracle"}, "a.oracle": {"a.evaluation"}, "a.env": set()}
    assert _find_cycle(old) == ["a.evaluation", "a.oracle", "a.evaluation"]
    assert _find_cycle({"a": {"b"}, "b": set()}) == []


def test_the_physics_reads_the_model_only():
    """The physics modules see `EnvParams` (the paper's model) and never the MDP design
    that `design.EnvSpec` adds to it: no `.design` attribute and no design import; and
    EnvParams' fields and Design's are disjoint."""
    from uav_iscc import design, params

    readers = []
    for path in sorted((SRC / "physics").glob("*.py")):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "design":
                readers.append(f"{path.name}:{node.lineno}")
    assert not readers, readers
    assert not any("uav_iscc.design" in t for m, t in _imports().items() if ".physics" in m)
    assert not set(params.MODEL_FIELDS) & set(design.FIELDS)
    assert {"obs_load", "reward", "cpu_shares", "late_credit"} <= set(design.FIELDS)


# ----------------------------------------------------------------------------- one owner

EXTRA = scenarios.get("tiny", obs_relative=True, obs_load=True, obs_uplink=True)


def test_adding_observation_parts_leaves_every_consumer_working():
    """Switch on the optional observation parts (a wider layout; `obs_uplink`'s part was
    added after these consumers were written, touching only the observation module) and
    run every consumer: both MAPPO actor architectures and MADDPG through init and one
    update, the deterministic policy's evaluation, and the PettingZoo wrapper (Gymnasium
    spaces, the API test). None of them knows an offset: each asks observations.py for
    named parts, sizes or spaces.

    The trainers and the evaluation are traced (`jax.eval_shape`), not compiled: a wrong
    offset or size is a shape error at trace time, and compiling them would only repeat
    what the training tests run on the plain layout. The wrapper runs for real."""
    from pettingzoo.test import parallel_api_test

    from uav_iscc import evaluation
    from uav_iscc.algos import maddpg, mappo
    from uav_iscc.wrappers import UavIsccParallelEnv

    plain, wide = observations.obs_sizes(scenarios.get("tiny")), observations.obs_sizes(EXTRA)
    assert wide[0] > plain[0] and wide[1] > plain[1]
    small = {"num_envs": 1, "rollout_steps": 20, "epochs": 1, "num_minibatches": 1}
    for cfg in (
        mappo.MAPPOConfig(algo="beta-mappo", total_steps=20, arch="structured", **small),
        mappo.MAPPOConfig(algo="beta-mappo", total_steps=20, **small),
        maddpg.MADDPGConfig(
            num_envs=1, rollout_steps=20, total_steps=20, warmup_steps=10, buffer_size=40,
            batch_size=8,
        ),
    ):  # fmt: skip
        module = maddpg if isinstance(cfg, maddpg.MADDPGConfig) else mappo
        tr = module.make_trainer(cfg, EXTRA)
        runner, m = jax.eval_shape(tr.update, jax.eval_shape(tr.init, jax.random.PRNGKey(0)))
        assert m and all(v.shape == () for v in m.values())
        assert all(w.dtype == np.float32 for w in jax.tree_util.tree_leaves(runner.weights))
        keys = jax.random.split(jax.random.PRNGKey(0), 1)
        record = jax.eval_shape(
            evaluation._learned_episodes(cfg, False), keys, EXTRA, runner.weights
        )
        T = EXTRA.episode_length
        assert record["info"]["objective"].shape == (1, T)
        assert record["mu"].assoc.shape == (1, T, EXTRA.num_mus)
    wrapped = UavIsccParallelEnv(params=EXTRA, seed=0)
    assert wrapped.observation_space("mu_0").shape == (wide[0],)
    assert wrapped.observation_space("uav_0").shape == (wide[1],)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        parallel_api_test(wrapped, num_cycles=5)


# One program per scenario instead of some 500 op-by-op compiles (compile log); `env.reset`
# is one program already (`runtime.traced_once`).
_STEP = jax.jit(env.step)


@pytest.mark.parametrize("name", ["tiny", "default"])
def test_spaces_hold_what_reset_and_step_return(name):
    """observations.observation_space / mdp.action_space are the bounds of everything the
    env produces: observations at reset and after random steps lie in them, sampled
    actions too."""
    params = scenarios.get(name, obs_relative=True, obs_load=True, obs_uplink=True)
    mu_box, uav_box = observations.flat_observation_space(params)
    mu_act, uav_act = mdp.action_space(params)
    key = jax.random.PRNGKey(0)
    obs, state = env.reset(key, params)
    for _ in range(3):
        assert mu_box.contains(np.asarray(observations.flat(obs.mu)))
        assert uav_box.contains(np.asarray(observations.flat(obs.uav)))
        key, k1, k2 = jax.random.split(key, 3)
        a = env.Actions(mu_act.sample(k1), uav_act.sample(k2))
        assert mu_act.contains(a.mu) and uav_act.contains(a.uav)
        obs, state, _, _, info = _STEP(key, state, a, params)
        assert not np.asarray(info["invalid_action_mu"]).any()
