"""The memory a run needs, estimated from array shapes before anything is compiled.

`estimate(params, cfg, episodes)` counts, part by part, the arrays a training run and an
evaluation hold at their peak; `check(estimate)` refuses a configuration whose estimate
exceeds `SAFETY` of the memory available now (`available_bytes`), naming the options that
drive its largest part. The shapes come from `jax.eval_shape` of the trainer's own `init`
and rollout and of the evaluation's episode loop (traced, never compiled or allocated),
so they follow the code; only the activations of a gradient step are a formula.

The size fields' upper bounds (`params.SIZE_BOUNDS`, `algos.common.MAX_*`) sit near the
value at which this estimate, every other field at its default, passes `CEILING`, more
memory than any machine this runs on: a value past a bound could not run anywhere and is
refused from its range alone (docs/reliability.md, "Sizes").
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from pathlib import Path
from typing import Any

import jax

from uav_iscc.design import EnvSpec

GiB = 2**30
F32 = 4  # bytes of a float32, the dtype of every activation
SAFETY = 0.5  # a run may use this fraction of the available memory (`check`)
CEILING = 2**40  # 1 TiB: the size bounds sit near where the estimate passes it
PROCESS_BYTES = 512 * 2**20  # one Python process with JAX and XLA loaded (a worker)

# The options that drive each part of an estimate, as the command line spells them.
DRIVERS: dict[str, tuple[str, ...]] = {
    "env states": ("--train.num_envs", "--env.num_mus", "--env.num_uavs"),
    "weights and Adam moments": (
        "--train.hidden", "--env.num_mus", "--env.num_uavs", "--train.features",
        "--train.embed",
    ),
    "replay buffer": ("--train.buffer_size", "--env.num_mus", "--env.num_uavs"),
    "rollout buffers": (
        "--train.num_envs", "--train.rollout_steps", "--env.num_mus", "--env.num_uavs",
    ),
    "gradient-step activations": (
        "--train.num_envs", "--train.rollout_steps", "--train.num_minibatches",
        "--train.batch_size", "--train.hidden", "--env.num_mus", "--env.num_uavs",
    ),
    "evaluation record": (
        "--episodes", "--env.episode_length", "--env.num_mus", "--env.num_uavs",
    ),
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Estimate:
    """Bytes by part: `training` (a run of `cfg`) and `evaluation` (`episodes` episodes);
    the two run one after the other, so the peak is the larger sum. `fields` are the
    trainer config's field names (the `--train.X` options that exist)."""

    training: dict[str, int]
    evaluation: dict[str, int]
    fields: frozenset[str] = frozenset()

    @property
    def total(self) -> int:
        return max(sum(self.training.values()), sum(self.evaluation.values()))

    @property
    def parts(self) -> dict[str, int]:
        """The parts of the larger phase."""
        t, e = sum(self.training.values()), sum(self.evaluation.values())
        return self.training if t >= e else self.evaluation

    def drivers(self, part: str) -> tuple[str, ...]:
        """The options that drive `part` (`DRIVERS`), those of this trainer."""
        return tuple(
            d for d in DRIVERS.get(part, ()) if not d.startswith("--train.") or d[8:] in self.fields
        )


def _nbytes(tree: Any) -> int:
    return sum(math.prod(x.shape) * x.dtype.itemsize for x in jax.tree_util.tree_leaves(tree))


@functools.lru_cache(maxsize=32)
def _training_parts(cfg: Any, params: EnvSpec) -> dict[str, int]:
    from uav_iscc import training
    from uav_iscc.algos import registry

    runner = training.runner_template(cfg, params)
    # The runner an update reads, the one it returns (inputs are not donated) and the
    # checkpoint's bytes of it.
    copies = 3
    parts = {
        "env states": copies * _nbytes(runner.env_state),
        "weights and Adam moments": copies
        * _nbytes((runner.weights, getattr(runner, "target", None), runner.opt_state)),
    }
    known = {"env_state", "weights", "target", "opt_state", "buffer"}
    if hasattr(runner, "buffer"):
        parts["replay buffer"] = copies * _nbytes(runner.buffer)
    parts["other state"] = copies * sum(
        _nbytes(getattr(runner, f)) for f in runner._fields if f not in known
    )
    M, K = params.num_uavs, params.num_mus
    actor = critic = sum(cfg.hidden)
    if registry.uses_replay(cfg.algo):
        batch, quadratic = cfg.batch_size, 0
    else:
        trainer = registry.make_trainer(cfg, params)
        trajectory = jax.eval_shape(trainer.rollout, runner)[0]
        # The update's trajectory and one epoch's shuffled copy of it.
        parts["rollout buffers"] = 2 * _nbytes(trajectory)
        batch = cfg.num_envs * cfg.rollout_steps // cfg.num_minibatches
        attention = cfg.algo == "atb-mappo"
        critic += 3 * cfg.features if attention else 0  # two encoder layers, attention out
        # Attention weights [heads, K + M queries, K + M keys] and the structured actors'
        # embeddings per (MU, UAV) pair [K, M + 1, embed] and per UAV slot [M, K, embed].
        quadratic = (cfg.heads * (K + M) ** 2 if attention else 0) + (
            2 * K * (M + 1) * cfg.embed if cfg.arch == "structured" else 0
        )
    # What a gradient step keeps for its backward pass, and its gradients: per sample,
    # every agent's hidden activations in its actor and critic, plus `quadratic`.
    parts["gradient-step activations"] = 2 * F32 * batch * ((K + M) * (actor + critic) + quadratic)
    return parts


@functools.lru_cache(maxsize=32)
def _episode_bytes(params: EnvSpec) -> int:
    from uav_iscc import evaluation
    from uav_iscc.algos import heuristics

    record = jax.eval_shape(
        lambda k: evaluation._rollout(k, params, heuristics.get("random")), jax.random.PRNGKey(0)
    )
    return _nbytes(record)


def estimate(params: EnvSpec, cfg: Any = None, episodes: int = 0) -> Estimate:
    """The bytes a run needs at its peak, by part, from shapes alone.

    With a trainer config `cfg` (training on `params`), three copies (the state an update
    reads, the one it returns, a checkpoint's bytes) of the runner state: the `num_envs`
    env states; the four networks' weights with Adam's two moments per weight (3 x the
    parameter count; MADDPG's target networks too); MADDPG's replay buffer (`buffer_size`
    transitions of every agent's observations, actions and rewards); the value
    normalisers, episode statistics and keys. For MAPPO, two copies of an update's
    trajectory [rollout_steps, num_envs, ...] (observations, actions, log-probs, values,
    rewards, teacher labels). And the activations of one gradient step (a minibatch of
    num_envs x rollout_steps / num_minibatches samples, MADDPG's batch_size), with their
    gradients: hidden widths x agents per sample, the attention weights and the
    structured actors' per-pair embeddings.

    With `episodes` > 0 (an evaluation on `params`), the record of one policy's episodes
    [episodes, episode_length, ...] (info, states, actions, positions), on the device
    and its host copy.

    Not counted: one step's temporaries (a slot's, while the buffers hold many slots),
    the compiled programs and the Python process itself; `check` leaves room for them.
    """
    train = dict(_training_parts(cfg, params)) if cfg is not None else {}
    evaluation = {"evaluation record": 2 * episodes * _episode_bytes(params)} if episodes else {}
    fields = frozenset(f.name for f in dataclasses.fields(cfg)) if cfg is not None else frozenset()
    return Estimate(train, evaluation, fields)


def available_bytes() -> int:
    """The memory available now: MemAvailable of /proc/meminfo (free memory plus what the
    kernel can reclaim), or the physical memory where there is no /proc (macOS)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def check(est: Estimate, processes: int = 1) -> None:
    """ValueError unless `processes` runs of estimate `est` (plus `PROCESS_BYTES` each
    when there are several: a reproduction's workers) fit in `SAFETY` of
    `available_bytes()`; the message gives the estimate in GiB, its largest part and the
    options that drive that part."""
    per = est.total + (PROCESS_BYTES if processes > 1 else 0)
    need, have = processes * per, available_bytes()
    if need <= SAFETY * have:
        return
    parts = est.parts
    largest = max(parts, key=parts.__getitem__)
    each = ", ".join(f"{k} {v / GiB:.2f}" for k, v in sorted(parts.items(), key=lambda kv: -kv[1]))
    several = f"{processes} processes (--workers) x {per / GiB:.2f} GiB = " if processes > 1 else ""
    drivers = (("--workers",) if processes > 1 else ()) + est.drivers(largest)
    raise ValueError(
        f"this run needs about {several}{need / GiB:.2f} GiB, more than the "
        f"{SAFETY * have / GiB:.2f} GiB allowed ({SAFETY:.0%} of the {have / GiB:.2f} GiB "
        f"available); GiB by part: {each}; the largest, {largest}, grows with "
        f"{', '.join(drivers)}: make them smaller"
    )
