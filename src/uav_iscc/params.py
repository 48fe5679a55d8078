"""Every physical constant of the model, in SI units, with its unit and its source.

`EnvParams` is the paper's network model (Sec. II, Tables II-III): the geometry, the
channel, the radar, the computing, the energy, and the constants of the objective and
the paper's rewards. The choices an MDP makes on top of it (what the agents observe, the
reward form, what the UAV's CPU action means) are `design.Design`, which the presets own.

`EnvParams` is an immutable pytree. Shape-defining fields (numbers of agents and
antennas, episode length, model switches) are static: changing them recompiles.
Everything else is a traced leaf, so a sweep over, e.g., `omega` or `r_rad_min` is a
different params object under the same compiled step. The start layouts (`mu_layout`,
`uav_start`, `num_clusters`) are traced too, so Fig. 11's scenarios of one size share
their programs: the string choices travel as their index in `CHOICES` (`choice_is`).

Values given in dB or dBm are stored as such (that is how the paper states them) and
converted to linear SI exactly once, in the properties below.

Sources: "paper" = Table II / Sec. IV text; "Zeng2019" = Y. Zeng et al., "Energy
minimization for wireless communication with rotary-wing UAV", IEEE TWC 2019;
"AB-MAPPO" = the predecessor paper's mobility settings; "ours" = chosen by this project
(see docs/model.md for the reason).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import numpy as np


def param_field(
    default: Any, unit: str, source: str, *, static: bool = False, doc: str = ""
) -> Any:
    """A dataclass field with its unit, its source and its meaning; `static` fields are the
    pytree's structure (changing one recompiles), the others its traced leaves."""
    return dataclasses.field(
        default=default,
        metadata={"unit": unit, "source": source, "doc": doc, "pytree_node": not static},
    )


# The string fields that are traced: a pytree leaf holds the value's index here.
CHOICES: dict[str, tuple[str, ...]] = {
    "mu_layout": ("uniform", "clustered"),
    "uav_start": ("random", "fixed"),
}


@dataclasses.dataclass(frozen=True)
class EnvParams:
    """Parameters of the multi-UAV ISCC network (Sec. II, Tables II-III)."""

    # ---- sizes (static: they fix array shapes) ----
    num_uavs: int = param_field(5, "-", "paper", static=True, doc="M, number of UAVs")
    num_mus: int = param_field(25, "-", "paper", static=True, doc="K, number of mobile users")
    uav_antennas: int = param_field(4, "-", "paper", static=True, doc="W_R, UAV ULA size")
    mu_antennas: int = param_field(4, "-", "paper", static=True, doc="W_T, MU ULA size")
    episode_length: int = param_field(200, "slots", "paper", static=True, doc="T_ts = T / delta_t")
    # ---- start layouts (traced: a reset inside a program picks one with lax.cond) ----
    mu_layout: str = param_field(
        "uniform", "-", "ours", doc="'uniform' or 'clustered' MU start positions"
    )
    num_clusters: int = param_field(3, "-", "ours", doc="MU clusters when clustered")
    uav_start: str = param_field(
        "random", "-", "paper", doc="'random' or 'fixed' (lower-left corner), Fig. 11"
    )
    radar_full_power: bool = param_field(
        False, "-", "ours", static=True, doc="radar at P_rad_max instead of least feasible power"
    )
    radar_energy: bool = param_field(True, "-", "ours", static=True, doc="count P_rad*dt in e_m")
    radar_duty_in_rate: bool = param_field(
        False,
        "-",
        "ours",
        static=True,
        doc="duty/(2 T_p) as eq. (18)'s prefactor (True) or 1/(2 T_p) (False: the paper's R_min)",
    )
    power_iterations: int = param_field(
        4, "-", "ours", static=True, doc="iterations for the dominant singular vector"
    )
    radar_power_iterations: int = param_field(
        16, "-", "ours", static=True, doc="fixed-point iterations of radar power control"
    )
    max_mus_per_uav: int = param_field(0, "-", "ours", static=True, doc="per-UAV cap, 0 = no cap")

    # ---- geometry and time ----
    area_side_m: float = param_field(1000.0, "m", "paper", doc="side X = D of the square area")
    altitude_m: float = param_field(200.0, "m", "paper", doc="UAV flying height H")
    slot_s: float = param_field(1.0, "s", "paper", doc="slot length delta_t")
    d_min_m: float = param_field(3.0, "m", "paper", doc="UAV safe distance")
    v_max_mps: float = param_field(20.0, "m/s", "paper", doc="UAV max speed")
    a_max_mps2: float = param_field(5.0, "m/s^2", "paper", doc="UAV max acceleration")
    cluster_std_m: float = param_field(60.0, "m", "ours", doc="std of an MU cluster")
    fixed_start_spacing_m: float = param_field(
        20.0, "m", "ours", doc="grid spacing of 'fixed' starts"
    )

    # ---- Gauss-Markov mobility, eqs. (3)-(4) ----
    gm_mu_speed: float = param_field(0.5, "-", "AB-MAPPO", doc="speed memory mu_1")
    gm_mu_dir: float = param_field(0.5, "-", "AB-MAPPO", doc="direction memory mu_2")
    gm_mean_speed_mps: float = param_field(2.0, "m/s", "AB-MAPPO", doc="mean speed v_bar")
    gm_speed_std_mps: float = param_field(1.0, "m/s", "AB-MAPPO", doc="std of Phi_k")
    gm_dir_std_rad: float = param_field(0.5, "rad", "AB-MAPPO", doc="std of Psi_k")

    # ---- channel and communication ----
    channel_gain_db: float = param_field(-30.0, "dB", "paper", doc="rho, gain at 1 m")
    rician_k: float = param_field(10.0, "-", "paper", doc="Rician factor epsilon (linear)")
    bandwidth_hz: float = param_field(10e6, "Hz", "paper", doc="B, shared by all MUs")
    noise_dbm: float = param_field(-65.0, "dBm", "paper", doc="sigma^2")
    mu_power_w: float = param_field(0.5, "W", "paper", doc="P_k = P_max")

    # ---- radar ----
    radar_duty: float = param_field(0.01, "-", "paper", doc="duty factor (Table II symbol swapped)")
    radar_pulse_s: float = param_field(2e-5, "s", "paper", doc="pulse duration")
    r_rad_min_bps: float = param_field(
        2.2e4, "bit/s", "paper", doc="R_min (eq. (18) without the duty)"
    )
    radar_power_max_w: float = param_field(10.0, "W", "ours", doc="P_m^max of the radar")
    target_gain_db: float = param_field(21.0, "dB", "ours", doc="|phi_m|^2, target reflection gain")
    clutter_suppression_db: float = param_field(
        -40.0, "dB", "ours", doc="gain of the other UAVs' clutter after target-aware processing"
    )

    # ---- computation (task tuple Phi_k, redrawn every slot) ----
    task_bits_min: float = param_field(0.5e6, "bit", "paper", doc="D_k lower bound")
    task_bits_max: float = param_field(1.5e6, "bit", "paper", doc="D_max")
    cycles_per_bit_min: float = param_field(500.0, "cycles/bit", "paper", doc="C_k lower")
    cycles_per_bit_max: float = param_field(1500.0, "cycles/bit", "paper", doc="C_k upper")
    compress_cycles_min: float = param_field(100.0, "cycles/bit", "paper", doc="J_k lower")
    compress_cycles_max: float = param_field(300.0, "cycles/bit", "paper", doc="J_k upper")
    decompress_cycles_min: float = param_field(50.0, "cycles/bit", "ours", doc="J_m lower")
    decompress_cycles_max: float = param_field(150.0, "cycles/bit", "ours", doc="J_m upper")
    compress_ratio_min: float = param_field(0.2, "-", "ours", doc="beta_k lower")
    compress_ratio_max: float = param_field(0.5, "-", "ours", doc="beta_k upper")
    deadline_min_s: float = param_field(0.7, "s", "paper", doc="T_k^max lower")
    deadline_max_s: float = param_field(1.0, "s", "paper", doc="T_k^max upper")
    mu_cpu_max_hz: float = param_field(1e9, "Hz", "paper", doc="f_k^max")
    uav_cpu_max_hz: float = param_field(10e9, "Hz", "paper", doc="f_m^max")
    kappa_mu: float = param_field(1e-27, "J/(cycle Hz^2)", "paper", doc="kappa_1")
    kappa_uav: float = param_field(1e-27, "J/(cycle Hz^2)", "paper", doc="kappa_2")

    # ---- rotary-wing propulsion, eq. (34) ----
    blade_power_w: float = param_field(59.03, "W", "paper", doc="P_1")
    induced_power_w: float = param_field(79.07, "W", "paper", doc="P_2")
    tip_speed_mps: float = param_field(120.0, "m/s", "paper", doc="U_tip")
    rotor_induced_speed_mps: float = param_field(3.6, "m/s", "paper", doc="v_0")
    rotor_area_m2: float = param_field(0.503, "m^2", "paper", doc="A")
    fuselage_drag_ratio: float = param_field(0.6, "-", "Zeng2019", doc="d_0")
    rotor_solidity: float = param_field(0.05, "-", "Zeng2019", doc="s")
    air_density_kgpm3: float = param_field(1.225, "kg/m^3", "Zeng2019", doc="rho_0")

    # ---- objective (37) and rewards, eqs. (40)-(48) ----
    omega: float = param_field(0.001, "-", "paper", doc="weight of UAV energy in the objective")
    varpi: float = param_field(
        0.001, "-", "paper", doc="weight of e_m in the UAV reward (Table II)"
    )
    k1: float = param_field(0.3, "-", "paper", doc="UAV reward energy factor")
    k2: float = param_field(0.7, "-", "paper", doc="UAV reward distance factor")
    d_th_m: float = param_field(350.0, "m", "paper", doc="UAV-MU distance threshold")

    def __post_init__(self) -> None:
        # Validate concrete values (Python or numpy scalars, 0-d arrays). Inside jit the
        # leaves are tracers, and vmapped params are arrays: the pytree rebuilds the
        # dataclass on every unflatten (`register_pytree`), so those are skipped.
        if all(is_scalar(getattr(self, n)) for n in MODEL_FIELDS):
            validate(self)

    def replace(self, **changes: Any) -> EnvParams:
        """A copy with `changes` applied and validated; unknown fields raise ValueError."""
        return replace_fields(self, changes)

    # ---- unit conversions, done once ----
    @property
    def channel_gain(self) -> Any:
        """rho, linear power gain at the 1 m reference distance."""
        return 10.0 ** (self.channel_gain_db / 10.0)

    @property
    def noise_w(self) -> Any:
        """sigma^2 in W."""
        return 10.0 ** ((self.noise_dbm - 30.0) / 10.0)

    @property
    def target_gain(self) -> Any:
        """|phi_m|^2, linear."""
        return 10.0 ** (self.target_gain_db / 10.0)

    @property
    def clutter_suppression(self) -> Any:
        """Linear factor on the clutter covariance of the sensing receiver."""
        return 10.0 ** (self.clutter_suppression_db / 10.0)

    @property
    def radar_rate_prefactor(self) -> Any:
        """Eq. (18)'s prefactor in bit/s: 1/(2 T_p), or duty/(2 T_p) with `radar_duty_in_rate`."""
        duty = self.radar_duty if self.radar_duty_in_rate else 1.0
        return duty / (2.0 * self.radar_pulse_s)

    @property
    def radar_snr_threshold(self) -> Any:
        """Least radar SINR meeting R_min: inverse of eq. (18)."""
        expo = self.r_rad_min_bps / self.radar_rate_prefactor
        return (2.0**expo - 1.0) / (2.0 * self.bandwidth_hz * self.radar_pulse_s)


# The model's fields (a subclass, `design.EnvSpec`, adds the MDP design to them).
MODEL_FIELDS = tuple(f.name for f in dataclasses.fields(EnvParams))

_POSITIVE = [
    "area_side_m",
    "altitude_m",
    "slot_s",
    "v_max_mps",
    "a_max_mps2",
    "bandwidth_hz",
    "mu_power_w",
    "radar_duty",
    "radar_pulse_s",
    "r_rad_min_bps",
    "radar_power_max_w",
    "task_bits_min",
    "mu_cpu_max_hz",
    "uav_cpu_max_hz",
    "kappa_mu",
    "kappa_uav",
    "blade_power_w",
    "induced_power_w",
    "tip_speed_mps",
    "rotor_induced_speed_mps",
    "rotor_area_m2",
    "air_density_kgpm3",
    "d_th_m",
    "cycles_per_bit_min",
    "compress_cycles_min",
    "decompress_cycles_min",
    "deadline_min_s",
    "rician_k",
    "cluster_std_m",
    "fixed_start_spacing_m",
]
_NONNEG = [
    "d_min_m",
    "fuselage_drag_ratio",
    "rotor_solidity",
    "omega",
    "varpi",
    "k1",
    "k2",
    "gm_mean_speed_mps",
    "gm_speed_std_mps",
    "gm_dir_std_rad",
]
_UNIT = ["gm_mu_speed", "gm_mu_dir", "compress_ratio_min", "compress_ratio_max", "radar_duty"]
# Closed intervals of the fields given in dB / dBm: (low, high, unit).
_INTERVALS: dict[str, tuple[float, float, str]] = {
    "channel_gain_db": (-200.0, 0.0, "dB"),
    "noise_dbm": (-200.0, 30.0, "dBm"),
    "target_gain_db": (-100.0, 100.0, "dB"),
    "clutter_suppression_db": (-200.0, 0.0, "dB"),
}
# The integer fields' allowed ranges [low, high]. The sizes' upper bounds follow from
# `memory.estimate` (docs/reliability.md, "Sizes"): num_mus, num_uavs and episode_length
# are the largest powers of two at which the estimate of an ATB-MAPPO run (evaluated on 5
# episodes) with every other field at its default stays under 1 TiB (`memory.CEILING`).
# The antennas bound the Hermitian solves that are unrolled over them in the program
# (O(W^3) operations: (16/4)^3 = 64 times those of the paper's W = 4), the power
# iterations are unrolled too, one step each, and the radar fixed point stops when no
# power changes, so 10,000 passes is no limit. num_clusters beyond K is K clusters.
INT_BOUNDS: dict[str, tuple[int, int]] = {
    "num_uavs": (1, 2048),
    "num_mus": (1, 4096),
    "uav_antennas": (1, 16),
    "mu_antennas": (1, 16),
    "episode_length": (1, 2**24),
    "num_clusters": (1, 4096),
    "power_iterations": (0, 64),
    "radar_power_iterations": (0, 10_000),
    "max_mus_per_uav": (0, 4096),
}
# The string fields that are compiled in (static), with `CHOICES`' traced ones.
F32_MAX = float(np.finfo(np.float32).max)  # a larger float is inf on the device

_RANGES = (
    ("task_bits_min", "task_bits_max"),
    ("cycles_per_bit_min", "cycles_per_bit_max"),
    ("compress_cycles_min", "compress_cycles_max"),
    ("decompress_cycles_min", "decompress_cycles_max"),
    ("compress_ratio_min", "compress_ratio_max"),
    ("deadline_min_s", "deadline_max_s"),
)


def is_scalar(v: Any) -> bool:
    """A Python or numpy scalar: what a user passes. Tracers, jax arrays (params moved to
    a device or returned by jit) and lowering placeholders are not re-validated."""
    return isinstance(v, str | bool | int | float | np.generic) or (
        isinstance(v, np.ndarray) and v.ndim == 0
    )


def invalid(name: str, value: Any, allowed: str, owner: str = "EnvParams") -> ValueError:
    """The error for field `name` of `owner` holding `value`, naming what is allowed."""
    return ValueError(f"{owner}.{name} = {value!r} is invalid; allowed: {allowed}")


def replace_fields(obj: Any, changes: dict[str, Any]) -> Any:
    """`dataclasses.replace(obj, **changes)`, validated by its class; a name that is no
    field of it raises ValueError listing the allowed ones."""
    allowed = [f.name for f in dataclasses.fields(obj)]
    unknown = set(changes) - set(allowed)
    if unknown:
        raise ValueError(
            f"unknown {type(obj).__name__} field(s) {sorted(unknown)}; "
            f"allowed: {', '.join(allowed)}"
        )
    return dataclasses.replace(obj, **changes)


def check_types(p: Any, owner: str = "EnvParams") -> None:
    """Every parameter field (`param_field`) of the dataclass `p` holds a value of its
    declared kind: an integer field an integer (not a bool, not 2.7), a bool field a bool,
    a string field a string, a float field a finite real number (NaN and inf are refused
    everywhere). Other fields (an EnvSpec's `design`) validate themselves."""
    for f in dataclasses.fields(p):
        if "unit" not in f.metadata:
            continue
        v = getattr(p, f.name)
        kind = type(f.default)
        if kind is bool:
            if not isinstance(v, bool | np.bool_):
                raise invalid(f.name, v, "true or false", owner)
        elif kind is int:
            if isinstance(v, bool | np.bool_) or not isinstance(v, int | np.integer):
                raise invalid(f.name, v, "an integer", owner)
        elif kind is str:
            if not isinstance(v, str):
                raise invalid(f.name, v, "a string", owner)
        else:
            ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(
                v, bool | np.bool_
            )
            if not ok or not abs(float(v)) <= F32_MAX:  # NaN fails this too
                raise invalid(
                    f.name, v, f"a finite number (|x| <= {F32_MAX:.4g}, a float32)", owner
                )


def validate(p: EnvParams) -> None:
    """Raise ValueError naming the field, its value and the allowed range."""
    check_types(p)
    for name, (low, high) in INT_BOUNDS.items():
        v = getattr(p, name)
        if not low <= v <= high:
            raise invalid(name, v, f"an integer >= {low} and <= {high}")
    for name, allowed in CHOICES.items():
        if getattr(p, name) not in allowed:
            raise invalid(name, getattr(p, name), " or ".join(map(repr, allowed)))
    for name in _POSITIVE:
        v = getattr(p, name)
        if not (v > 0 and np.float32(v) > 0):  # not so small that a float32 holds 0
            raise invalid(name, v, "a finite value > 0 (>= 1.4e-45, a float32's least)")
    for name in _NONNEG:
        v = getattr(p, name)
        if not v >= 0:
            raise invalid(name, v, "a finite value >= 0")
    for name in _UNIT:
        v = getattr(p, name)
        if not 0 <= v <= 1:
            raise invalid(name, v, "a value in [0, 1]")
    for lo, hi in _RANGES:
        if getattr(p, hi) < getattr(p, lo):
            raise invalid(hi, getattr(p, hi), f">= {lo} = {getattr(p, lo)!r}")
    if p.deadline_max_s > p.slot_s:
        raise invalid("deadline_max_s", p.deadline_max_s, f"<= slot_s = {p.slot_s} (T_max <= dt)")
    for name, (low, high, unit) in _INTERVALS.items():
        v = getattr(p, name)
        if not low <= v <= high:
            raise invalid(name, v, f"[{low:g}, {high:g}] {unit}")
    # The random start draws distinct cells of a G x G grid (G = start_grid_cells) and
    # jitters inside each cell by at most (cell - d_min), so cells must be >= 2 d_min.
    g = start_grid_cells(p.num_uavs)
    if p.area_side_m / g < 2 * p.d_min_m:
        raise invalid(
            "area_side_m",
            p.area_side_m,
            f">= {2 * p.d_min_m * g} m to hold {p.num_uavs} UAVs at d_min = {p.d_min_m} m",
        )
    if p.uav_start == "fixed":
        if p.fixed_start_spacing_m < p.d_min_m:
            raise invalid(
                "fixed_start_spacing_m", p.fixed_start_spacing_m, f">= d_min_m = {p.d_min_m}"
            )
        side = math.ceil(math.sqrt(p.num_uavs)) * p.fixed_start_spacing_m
        if side > p.area_side_m:
            raise invalid(
                "fixed_start_spacing_m",
                p.fixed_start_spacing_m,
                f"<= {p.area_side_m / math.ceil(math.sqrt(p.num_uavs))} m for {p.num_uavs} UAVs",
            )
    if p.max_mus_per_uav > p.num_mus:
        raise invalid("max_mus_per_uav", p.max_mus_per_uav, f"0 (off) or 1..num_mus={p.num_mus}")


# ----------------------------------------------------------------------------- pytree
# The traced fields are the leaves, the static ones the tree's structure (what a jit
# cache keys on). A `CHOICES` field is a leaf holding its choice's index: a concrete
# index turns back into the string when the tree is rebuilt, a traced one stays traced.


def _to_leaf(name: str, v: Any) -> Any:
    return CHOICES[name].index(v) if name in CHOICES and isinstance(v, str) else v


def _from_leaf(name: str, v: Any) -> Any:
    if name not in CHOICES or isinstance(v, str | jax.core.Tracer):
        return v
    if isinstance(v, int | np.integer) or (
        isinstance(v, np.ndarray | jax.Array) and v.ndim == 0 and v.dtype.kind in "iu"
    ):
        return CHOICES[name][int(v)]
    return v  # batched indices (params stacked over points), or a lowering placeholder


def register_pytree(cls: type) -> type:
    """Register the frozen dataclass `cls` as a pytree, field by field: a `param_field`
    with `static` is the tree's structure, every other field a child (a traced leaf, or a
    pytree of its own such as an EnvSpec's `design`), rebuilt through `cls(...)`."""
    fields = dataclasses.fields(cls)
    data = tuple(f.name for f in fields if f.metadata.get("pytree_node", True))
    meta = tuple(f.name for f in fields if not f.metadata.get("pytree_node", True))
    keys = tuple(jax.tree_util.GetAttrKey(n) for n in data)

    def flatten(p: Any) -> tuple[list, tuple]:
        return [_to_leaf(n, getattr(p, n)) for n in data], tuple(getattr(p, n) for n in meta)

    def flatten_with_keys(p: Any) -> tuple[list, tuple]:
        leaves, aux = flatten(p)
        return list(zip(keys, leaves, strict=True)), aux

    def unflatten(aux: tuple, leaves: Any) -> Any:
        values = {n: _from_leaf(n, v) for n, v in zip(data, leaves, strict=True)}
        return cls(**values, **dict(zip(meta, aux, strict=True)))

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


register_pytree(EnvParams)


def choice_is(p: EnvParams, name: str, value: str) -> Any:
    """`getattr(p, name) == value` for a `CHOICES` field: a Python bool for concrete
    params, a traced bool inside a program."""
    v = getattr(p, name)
    if isinstance(v, str):
        return v == value
    return v == CHOICES[name].index(value)


def start_grid_cells(num_uavs: int) -> int:
    """Cells per side of the grid used for random UAV starts (static in M)."""
    return 2 * math.ceil(math.sqrt(num_uavs))


def describe(p: Any) -> list[dict[str, Any]]:
    """One row per field of `p` (EnvParams or design.Design): name, value, unit, source and
    meaning."""
    return [
        {"name": f.name, "value": getattr(p, f.name), **f.metadata}
        for f in dataclasses.fields(p)
        if "unit" in f.metadata
    ]
