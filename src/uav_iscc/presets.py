"""Training presets: `paper` (Tables II-III and eqs. (38)-(48) as written) and `tuned`
(this project's recommendation, docs/learning.md).

A preset is a set of MDP design choices (`design.Design` fields) and trainer-config
overrides per algorithm family; it leaves the model (`EnvParams`, the scenario's) alone.
Each of its changes is an ordinary field, so it can be switched on alone with
`--design.X` / `--train.X` (the ablation of docs/learning.md does exactly that). The other
MAPPO variants and MADDPG take the same environment options, so comparisons stay fair.
"""

from __future__ import annotations

from typing import Any

from uav_iscc.algos import registry
from uav_iscc.algos.kickstart import KICKSTART

NAMES = ("paper", "tuned")

# The design side of `tuned` (design.Design fields).
TUNED_DESIGN: dict[str, Any] = {
    "obs_relative": True,  # offsets to UAVs, MUs and the target in the observations
    "obs_load": True,  # each UAV's last-slot load in the MU observations
    "reward": "tuned",  # additive penalties that bind, credit by control (rewards.tuned_rewards)
    "cpu_shares": "least_energy",  # the UAV scales each MU's least-energy edge frequency
    "late_peer_weight": 1.0,  # an MU also pays for the other late MUs of its UAV
    "obs_uplink": True,  # each MU's expected upload time to each UAV
    # ... computed from each UAV's broadcast interference covariance (uplink.broadcast_rates),
    # what an MU could know (docs/model.md, "Who knows what")
    "obs_uplink_source": "broadcast",
    # c_T = 2 J per late task: MADDPG's price; the MAPPO variants learn theirs (constraints)
    "penalty_latency_j": 2.0,
    # ... and an MU pays only for the late peers its own edge load makes late (slot.late_caused):
    # the same on default, half the lateness on the congested s4-fixed (docs/learning.md)
    "late_credit": "caused",
}

# The trainer side of `tuned`: MAPPO variants, and what MADDPG shares of it.
TUNED_MAPPO: dict[str, Any] = {
    "arch": "structured",  # association head shared over UAVs, per-MU CPU head
    "uav_motion": "velocity",  # the UAV commands a velocity
    "assoc": "sequential",  # MUs choose one after another, seeing what is committed
    "beta_param": "mean",  # Beta heads by mean and concentration
    "gamma_mu": 0.0,  # an MU's action decides its own slot only: a contextual bandit
    "gae_lambda_uav": 0.9,
    "value_clip": 0.0,
    "num_envs": 16,
    "rollout_steps": 100,
    "epochs": 4,
    "num_minibatches": 4,
    "teacher": "energy-min",  # kickstarting: -log pi(energy-min's action) at every state
    "bc_coef": 1.0,
    # The kickstart weight falls to 0 over training: the multipliers then meet the deadline
    # (constant weight: 2.5 % late on validation; falling: 0.5 %, docs/learning.md)
    "bc_steps": 48_000,
    "teacher_every": 4,  # labels on every 4th slot: the same policy on validation, 1.7x faster
    "deterministic": "median",  # between the mode (m) and the mean pulled towards 0.5
    # The MUs choose eta on energy-min's five levels (a unimodal Beta cannot copy its eta)
    "compress": True,
    "compress_head": "levels",
    # Deadlines and R_min by multipliers that a dual step adapts (algos.lagrangian), not c_T
    "constraints": "lagrangian",
    "total_steps": 48_000,
    "anneal_steps": 16_000,  # the last 10 of 30 updates: learning rates and entropy -> 0
}
# What MADDPG takes of TUNED_MAPPO where it has the field: the UAV's velocity command, the
# MUs' discount, the kickstart (teacher, weight, schedule, labelled slots) and the env steps.
_SHARED_WITH_MADDPG = ("uav_motion", "gamma_mu", *KICKSTART, "total_steps")
TUNED_MADDPG: dict[str, Any] = {
    **{k: TUNED_MAPPO[k] for k in _SHARED_WITH_MADDPG if k in TUNED_MAPPO},
    "train_every": 4,  # a gradient step per 4 vectorised slots: about MAPPO's cost per env step
    # The kickstart weight held (TD3+BC's behaviour term): falling below about 0.2, the
    # deterministic gradient takes the UAVs to the edge of the area (docs/learning.md)
    "bc_steps": 0,
}


def design_overrides(preset: str) -> dict[str, Any]:
    """The design.Design overrides of `preset`."""
    _check(preset)
    return dict(TUNED_DESIGN) if preset == "tuned" else {}


def train_overrides(preset: str, algo: str) -> dict[str, Any]:
    """The trainer-config overrides of `preset` for `algo`."""
    _check(preset)
    if preset == "paper":
        return {}
    return dict(TUNED_MADDPG if registry.uses_replay(algo) else TUNED_MAPPO)


# The schedules of `tuned` measured in env steps, which a training of another length scales
# with it: the kickstart weight falls to 0 over the whole run, the MAPPO anneal covers its
# last third.
_SCHEDULES = ("bc_steps", "anneal_steps")


def length_overrides(preset: str, algo: str, steps: int) -> dict[str, Any]:
    """The trainer overrides that train `algo` under `preset` for `steps` env steps:
    `total_steps`, and the preset's schedules scaled in proportion (under `tuned` at 24k:
    MAPPO's `bc_steps` 24k and `anneal_steps` 8k, as 48k and 16k in the preset; MADDPG's
    held weight, `bc_steps` 0, stays 0)."""
    own = train_overrides(preset, algo)
    total = own.get("total_steps")
    scaled = {k: round(own[k] * steps / total) for k in _SCHEDULES if k in own and total}
    return {"total_steps": steps, **scaled}


def _check(preset: str) -> None:
    if preset not in NAMES:
        raise ValueError(f"unknown preset {preset!r}; allowed: {', '.join(NAMES)}")
