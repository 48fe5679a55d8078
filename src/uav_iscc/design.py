"""The MDP's design choices on top of the paper's model: what the agents observe, the reward
form and its prices, what the UAV's CPU action means, and how an MU is charged for
lateness. The paper fixes none of these beyond its eqs. (38)-(48); the defaults are its
reading (docs/model.md), and the `tuned` preset (presets.py) owns the others.

`EnvParams` (params.py) is the model alone; `EnvSpec` is what the env runs: the model's
fields and a `design`. It is an `EnvParams`, so every physics function takes it as
such, and only the MDP's modules (observations, rewards, the slot's CPU shares) read
`spec.design`. `spec(**fields)` and `EnvSpec.replace` take model and design fields
together and route each by its name: one override mechanism for both.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from uav_iscc import params as params_mod
from uav_iscc.params import EnvParams, param_field

OWNER = "Design"


@dataclasses.dataclass(frozen=True)
class Design:
    """The MDP design choices (Sec. III-A's observations and rewards, and this project's)."""

    # ---- observations (observations.py) ----
    obs_relative: bool = param_field(
        False, "-", "ours", static=True, doc="observations add offsets to UAVs, MUs, target"
    )
    obs_load: bool = param_field(
        False, "-", "ours", static=True, doc="MU observations add each UAV's last-slot load"
    )
    obs_uplink: bool = param_field(
        False, "-", "ours", static=True,
        doc="MU observations add the expected upload time to each UAV / deadline",
    )  # fmt: skip
    obs_uplink_source: str = param_field(
        "state", "-", "ours", static=True,
        doc="obs_uplink from 'state' (every MU's, SIC order) or each UAV's 'broadcast'",
    )  # fmt: skip
    # ---- the UAV's CPU action (slot.py) ----
    cpu_shares: str = param_field(
        "request", "-", "ours", static=True, doc="UAV CPU action: 'request' or 'least_energy'"
    )
    # ---- rewards (rewards.py) ----
    reward: str = param_field(
        "paper", "-", "ours", static=True, doc="'paper' (eqs. (40)-(48)) or 'tuned' rewards"
    )
    penalty_latency_j: float = param_field(
        1.0, "J", "ours", doc="tuned reward: cost of a late task"
    )
    penalty_radar_j: float = param_field(1.0, "J", "ours", doc="tuned reward: cost of R_rad = 0")
    penalty_boundary_j: float = param_field(
        1.0, "J", "ours", doc="tuned reward: per v_max overshoot"
    )
    penalty_collision_j: float = param_field(1.0, "J", "ours", doc="tuned reward: per (P_C - 1)")
    late_peer_weight: float = param_field(
        0.0, "-", "ours", doc="tuned reward: weight of the other late MUs at an MU's UAV"
    )
    late_credit: str = param_field(
        "count", "-", "ours", static=True,
        doc="which other late MUs an MU pays for: 'count' (all of its UAV's) or 'caused' "
        "(those its own edge load makes late)",
    )  # fmt: skip

    def __post_init__(self) -> None:
        # Concrete values only: the pytree rebuilds a Design from tracers inside programs.
        if all(params_mod.is_scalar(getattr(self, n)) for n in FIELDS):
            validate(self)

    def replace(self, **changes: Any) -> Design:
        """A copy with `changes` applied and validated; unknown fields raise ValueError."""
        return params_mod.replace_fields(self, changes)


FIELDS = tuple(f.name for f in dataclasses.fields(Design))
CHOICES: dict[str, tuple[str, ...]] = {
    "reward": ("paper", "tuned"),
    "cpu_shares": ("request", "least_energy"),
    "late_credit": ("count", "caused"),
    "obs_uplink_source": ("state", "broadcast"),
}
_NONNEG = ("penalty_latency_j", "penalty_radar_j", "penalty_boundary_j", "penalty_collision_j")
_UNIT = ("late_peer_weight",)


def validate(d: Design) -> None:
    """Raise ValueError naming the field, its value and the allowed range."""
    params_mod.check_types(d, OWNER)
    for name, allowed in CHOICES.items():
        if getattr(d, name) not in allowed:
            raise params_mod.invalid(name, getattr(d, name), " or ".join(map(repr, allowed)), OWNER)
    for name in _NONNEG:
        if not getattr(d, name) >= 0:
            raise params_mod.invalid(name, getattr(d, name), "a finite value >= 0", OWNER)
    for name in _UNIT:
        if not 0 <= getattr(d, name) <= 1:
            raise params_mod.invalid(name, getattr(d, name), "a value in [0, 1]", OWNER)


params_mod.register_pytree(Design)


@dataclasses.dataclass(frozen=True)
class EnvSpec(EnvParams):
    """What the env runs: the model (every `EnvParams` field) under an MDP `design`."""

    design: Design = dataclasses.field(default_factory=Design)

    def replace(self, **changes: Any) -> EnvSpec:
        """A copy with `changes` applied and validated, each model or design field routed
        by its name (`design=` replaces the whole design); unknown fields raise ValueError."""
        model, design = split(changes)
        if design:
            model["design"] = model.get("design", self.design).replace(**design)
        return dataclasses.replace(self, **model)


params_mod.register_pytree(EnvSpec)


def split(fields: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model fields, design fields) of `fields`, each name routed to its owner; `design`
    (a whole Design) stays with the model's; an unknown name raises ValueError."""
    unknown = set(fields) - {*params_mod.MODEL_FIELDS, *FIELDS, "design"}
    if unknown:
        allowed = ", ".join([*params_mod.MODEL_FIELDS, *FIELDS])
        raise ValueError(
            f"unknown environment field(s) {sorted(unknown)}; allowed (EnvParams, Design): "
            f"{allowed}"
        )
    design = {k: v for k, v in fields.items() if k in FIELDS}
    return {k: v for k, v in fields.items() if k not in design}, design


def spec(**fields: Any) -> EnvSpec:
    """An EnvSpec from model and design fields together, each routed by its name."""
    model, design = split(fields)
    base = model.pop("design", Design())
    return EnvSpec(**model, design=base.replace(**design))


def to_dicts(s: EnvSpec) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model fields, design fields) of `s` by name: a run's config.json "env" and
    "design"."""
    model = {n: getattr(s, n) for n in params_mod.MODEL_FIELDS}
    return model, {n: getattr(s.design, n) for n in FIELDS}
