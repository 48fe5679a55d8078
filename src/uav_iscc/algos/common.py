"""What every trainer shares: the `Trainer` and `Nets` interfaces, the start of a run, the
logged slot metrics and the episode statistics.

MAPPO (`mappo.py`) and MADDPG (`maddpg.py`) both build a `Trainer(config, params, nets,
init, update)`: `init(key, hyper)` gives the runner state, `update(runner)` plays one chunk
of environment slots and learns from it. Runner states have `.weights` (the network
weights), `.hyper` (the traced hyperparameters), `.update` (the count) and `.stats`
(`EpisodeStats`).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax import Array

from uav_iscc import env, observations
from uav_iscc.design import EnvSpec
from uav_iscc.params import F32_MAX


class Nets(NamedTuple):
    """One actor and one critic per agent type."""

    actor_mu: Any
    actor_uav: Any
    critic_mu: Any
    critic_uav: Any


class Trainer(NamedTuple):
    config: Any
    params: EnvSpec
    nets: Nets
    init: Any  # (key, hyper) -> runner state
    update: Any  # runner state -> (runner state, metrics)
    rollout: Any = None  # on-policy trainers: runner state -> the update's rollout


def make_train(tr: Trainer, num_updates: int):
    """PureJaxRL-style `train(key) -> (final runner, metrics [num_updates])`, one jittable
    call; `jax.vmap` it over keys to train several seeds in one program.

    This is the pure form of a training run: `tr.init`, then `tr.update` num_updates times
    inside one program, nothing on disk. `training.train_run` is the resumable form of the
    same training, the one the CLI and the reproduction use: it runs the same `tr.init`
    and `tr.update` from the host, one compiled update at a time, so that it can log,
    checkpoint and stop between updates (`tests/test_training.py` checks that both end at
    the same weights). Benchmarks and tests use this one to time a whole run as one call
    and to vmap seeds.

    Under `vmap` the initialisation runs seed by seed (`sequential_vmap`): batching it
    turns the orthogonal initialisers' QR factorisations into batched LAPACK calls, and on
    XLA:CPU (jax 0.10.2) about 16 of those scheduled at once deadlock the intra-op thread
    pool (each waits for pool threads that the others hold; `benchmarks/seed_parallelism.py`
    has the minimal reproduction). The updates batch normally.
    """
    init = seedwise_init(tr)

    def train(key: Array) -> tuple[Any, dict]:
        return jax.lax.scan(lambda r, _: tr.update(r), init(key), None, num_updates)

    return train


def seedwise_init(tr: Trainer):
    """`tr.init(key)` with the config's hyperparameters, run one key at a time under `vmap`
    (a `lax.map` over the keys) instead of batched; see `make_train` for why."""
    return jax.custom_batching.sequential_vmap(lambda key: tr.init(key))


LOGGED_INFO = (
    "objective",
    "e_mu",
    "e_uav",
    "e_fly",
    "e_con",
    "e_dd",
    "e_rad",
    "e_loc",
    "e_dc",
    "e_off",
    "latency_violation",
    "radar_violation",
    "collision",
    "boundary_violation",
    "r_rad",
    "offloads",
)


def joint_state(*per_agent: Array) -> Array:
    """A centralised critic's state [..., sum N_i D_i] from per-agent arrays [..., N_i, D_i]:
    each flattened over its agents, then concatenated (Sec. III-A's S = [O_1, ..., O_U])."""
    return jnp.concatenate([x.reshape(*x.shape[:-2], -1) for x in per_agent], axis=-1)


def slot_log(info: dict[str, Array]) -> dict[str, Array]:
    """The logged means of one vectorised slot's info: per-agent means, except the energies
    e_mu and e_uav, which are summed over the agents (J per slot)."""
    out = {k: jnp.mean(info[k].astype(jnp.float32)) for k in LOGGED_INFO}
    out["e_mu"] = jnp.mean(jnp.sum(info["e_mu"], -1))
    out["e_uav"] = jnp.mean(jnp.sum(info["e_uav"], -1))
    return out


def init_envs(
    key: Array, params: EnvSpec, n: int
) -> tuple[tuple[Array, ...], env.EnvState, observations.Observations]:
    """Trainer start: (4 network-init keys + the runner key), n reset environments, and one
    environment's observations (the UAV's lagged) to size the networks with."""
    k_env, k_a1, k_a2, k_c1, k_c2, key = jax.random.split(key, 6)
    _, env_state = env.batch_reset(k_env, params, n)
    obs0, _ = env.reset(k_env, params)
    return (k_a1, k_a2, k_c1, k_c2, key), env_state, obs0


def optimizer(hyper: dict, eps: float = 1e-8) -> optax.GradientTransformation:
    """Adam per network (actor_mu, actor_uav, critic_mu, critic_uav), each with its own
    global-norm clip, so that one network's large gradients do not shrink another's step;
    one learning rate for the actors and one for the critics. The numbers come from the
    (possibly traced) `hyper`: max_grad_norm, actor_lr, critic_lr."""

    def net(lr: Array) -> optax.GradientTransformation:
        return optax.chain(
            optax.clip_by_global_norm(hyper["max_grad_norm"]), optax.adam(lr, eps=eps)
        )

    names = ("actor_mu", "actor_uav", "critic_mu", "critic_uav")
    return optax.multi_transform(
        {n: net(hyper["actor_lr" if n.startswith("actor") else "critic_lr"]) for n in names},
        {n: n for n in names},
    )


class EpisodeStats(NamedTuple):
    """Running returns of the current episode of every env (PureJaxRL's LogWrapper), and
    the sums over the episodes that finished in this update."""

    ret_mu: Array  # [N] running return, mean over the MUs
    ret_uav: Array  # [N] running return, mean over the UAVs
    done_sum_mu: Array  # [] sum of finished episodes' returns
    done_sum_uav: Array
    done_count: Array  # [] finished episodes

    @staticmethod
    def init(n: int) -> EpisodeStats:
        z = jnp.zeros(())
        return EpisodeStats(jnp.zeros(n), jnp.zeros(n), z, z, z)

    def add(self, reward_mu: Array, reward_uav: Array, done: Array) -> EpisodeStats:
        """One slot: rewards [N, K], [N, M], done [N]."""
        r_mu = self.ret_mu + jnp.mean(reward_mu, -1)
        r_uav = self.ret_uav + jnp.mean(reward_uav, -1)
        d = done.astype(jnp.float32)
        return EpisodeStats(
            r_mu * (1 - d),
            r_uav * (1 - d),
            self.done_sum_mu + jnp.sum(r_mu * d),
            self.done_sum_uav + jnp.sum(r_uav * d),
            self.done_count + jnp.sum(d),
        )

    def flush(self) -> tuple[EpisodeStats, dict[str, Array]]:
        """(stats with the finished sums cleared, the mean finished-episode returns, NaN if
        no episode finished)."""
        n = self.done_count
        mean = lambda s: jnp.where(n > 0, s / jnp.maximum(n, 1.0), jnp.nan)  # noqa: E731
        logs = {
            "charts/episode_return_mu": mean(self.done_sum_mu),
            "charts/episode_return_uav": mean(self.done_sum_uav),
            "charts/episodes": n,
        }
        z = jnp.zeros(())
        return self._replace(done_sum_mu=z, done_sum_uav=z, done_count=z), logs


# --------------------------------------------------------------------------- config checks


def check_choice(cfg: Any, name: str, allowed: tuple[str, ...]) -> None:
    """ValueError unless `cfg.name` is one of `allowed`."""
    v = getattr(cfg, name)
    if v not in allowed:
        raise ValueError(f"{type(cfg).__name__}.{name} = {v!r}; allowed: {', '.join(allowed)}")


def check_bool(cfg: Any, name: str) -> None:
    """ValueError unless `cfg.name` is a bool."""
    v = getattr(cfg, name)
    if not isinstance(v, bool):
        raise ValueError(f"{type(cfg).__name__}.{name} = {v!r}; allowed: True or False")


# Upper bounds of the trainer configs' integer fields, shared by MAPPO and MADDPG
# (docs/reliability.md, "Sizes"). The sizes are the largest powers of two at which
# `memory.estimate` of a run with every other field at its default (ATB-MAPPO; MADDPG for
# its buffer and batch) stays under 1 TiB (`memory.CEILING`); a hidden width counts with
# every layer at that width. Step counts are compared with int32 counters inside the
# programs; the epochs and the layers are passes of every update (time, not memory).
MAX_STEPS = 2**31 - 1
INT_BOUNDS: dict[str, int] = {
    "num_envs": 2**15,
    "rollout_steps": 2**19,
    "teacher_every": 2**19,
    "buffer_size": 2**25,
    "batch_size": 2**23,
    "features": 2**15,
    "heads": 2**15,
    "embed": 2**16,
    "hidden": 2**16,  # each layer's width
    "hidden_layers": 32,
    "epochs": 1000,
    **dict.fromkeys(
        ("total_steps", "anneal_steps", "bc_steps", "warmup_steps", "noise_decay_steps",
         "num_minibatches", "train_every", "policy_delay"),
        MAX_STEPS,
    ),
}  # fmt: skip


def check_int(cfg: Any, name: str, low: int) -> None:
    """ValueError unless `cfg.name` is an integer (Python or numpy, not a bool) in
    [low, `INT_BOUNDS[name]`]."""
    v = getattr(cfg, name)
    high = INT_BOUNDS[name]
    integer = isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)
    if not integer or not low <= v <= high:
        raise ValueError(
            f"{type(cfg).__name__}.{name} = {v!r}; allowed: an integer >= {low} and <= {high}"
        )


def check_real(cfg: Any, name: str, low: float, high: float = math.inf, open_low: bool = False):
    """ValueError unless `cfg.name` is a finite real number in [low, high] ((low, high] with
    `open_low`, where the value as a float32 must exceed low) that a float32 holds (NaN,
    inf and |x| > `params.F32_MAX` are refused)."""
    v = getattr(cfg, name)
    real = isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_
    )
    ok = real and abs(float(v)) <= F32_MAX and v <= high
    ok = ok and (np.float32(v) > low if open_low else v >= low)
    if not ok:
        lo = f"({low:g}" if open_low else f"[{low:g}"
        rng = (
            f"{lo}, {high:g}]"
            if math.isfinite(high)
            else ("> " if open_low else ">= ") + f"{low:g}"
        ) + (" as a float32" if open_low else "")
        raise ValueError(f"{type(cfg).__name__}.{name} = {v!r}; allowed: a finite value {rng}")


def check_hidden(cfg: Any) -> None:
    """ValueError unless `cfg.hidden` is a non-empty tuple of at most
    `INT_BOUNDS["hidden_layers"]` integers in [1, `INT_BOUNDS["hidden"]`]."""
    h = cfg.hidden
    n, w = INT_BOUNDS["hidden_layers"], INT_BOUNDS["hidden"]
    if (
        not isinstance(h, tuple)
        or not 1 <= len(h) <= n
        or any(isinstance(x, bool) or not isinstance(x, int | np.integer) for x in h)
        or not all(1 <= x <= w for x in h)
    ):
        raise ValueError(
            f"{type(cfg).__name__}.hidden = {h!r}; allowed: 1 to {n} comma-separated integers "
            f">= 1 and <= {w}"
        )


def check_kickstart(cfg: Any) -> None:
    """ValueError unless a trainer config's kickstart fields (`algos.kickstart`: teacher,
    bc_coef, bc_steps, teacher_labels, teacher_every) are allowed and consistent."""
    from uav_iscc.algos import heuristics

    name = type(cfg).__name__
    if cfg.teacher not in ("", *heuristics.POLICIES):
        raise ValueError(
            f"{name}.teacher = {cfg.teacher!r}; allowed: '' (none) or one of "
            f"{', '.join(heuristics.POLICIES)}"
        )
    check_real(cfg, "bc_coef", 0.0)
    check_int(cfg, "bc_steps", 0)
    check_choice(cfg, "teacher_labels", ("joint", "reactive"))
    check_int(cfg, "teacher_every", 1)
    if cfg.teacher_every > cfg.rollout_steps:
        raise ValueError(
            f"{name}.teacher_every = {cfg.teacher_every} must be at most rollout_steps "
            f"= {cfg.rollout_steps} (the teacher labels slots 0, k, 2k, .. of a rollout)"
        )
    if cfg.teacher_labels == "reactive" and cfg.teacher not in heuristics.REACTIVE:
        raise ValueError(
            f"{name}.teacher_labels = 'reactive' needs a teacher with reactive labels, "
            f"one of {', '.join(heuristics.REACTIVE)} (teacher = {cfg.teacher!r})"
        )
    if cfg.bc_coef > 0 and not cfg.teacher:
        raise ValueError(
            f"{name}.bc_coef = {cfg.bc_coef!r} needs a teacher, one of "
            f"{', '.join(heuristics.POLICIES)} (teacher = '')"
        )
