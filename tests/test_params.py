"""EnvParams: Table II defaults, unit conversions, the radar SINR threshold, validation, presets."""

from __future__ import annotations

import math
import re

import jax
import pytest

from uav_iscc import scenarios
from uav_iscc.params import CHOICES, EnvParams, choice_is


@pytest.fixture(scope="module")
def p() -> EnvParams:
    return EnvParams()


# --------------------------------------------------------------------------- Table II defaults


def test_sizes_match_paper(p: EnvParams) -> None:
    """Sec. IV: M = 5 UAVs, K = 25 MUs, W_R = W_T = 4 antennas, episode length 200 (Table III)."""
    assert (p.num_uavs, p.num_mus) == (5, 25)
    assert (p.uav_antennas, p.mu_antennas) == (4, 4)
    assert p.episode_length == 200


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("area_side_m", 1000.0),  # 1000 m x 1000 m area (Sec. IV-A)
        ("altitude_m", 200.0),  # H = 200 m
        ("slot_s", 1.0),  # delta_t = 1 s
        ("d_min_m", 3.0),  # d_min = 3 m
        ("v_max_mps", 20.0),  # v_max = 20 m/s
        ("a_max_mps2", 5.0),  # a_max = 5 m/s^2
        ("channel_gain_db", -30.0),  # rho = -30 dB
        ("rician_k", 10.0),  # Rician factor 10
        ("bandwidth_hz", 10e6),  # B = 10 MHz
        ("noise_dbm", -65.0),  # noise -65 dBm
        ("mu_power_w", 0.5),  # P_max = 0.5 W
        ("radar_duty", 0.01),  # duty factor 0.01
        ("radar_pulse_s", 2e-5),  # pulse duration 2e-5 s
        ("kappa_mu", 1e-27),  # kappa_1
        ("kappa_uav", 1e-27),  # kappa_2
        ("mu_cpu_max_hz", 1e9),  # f_k^max = 1 GHz
        ("uav_cpu_max_hz", 10e9),  # f_m^max = 10 GHz
        ("rotor_area_m2", 0.503),  # A
        ("rotor_induced_speed_mps", 3.6),  # v_0
        ("tip_speed_mps", 120.0),  # U_tip
        ("blade_power_w", 59.03),  # P_1
        ("induced_power_w", 79.07),  # P_2
        ("omega", 0.001),  # weight factor
        ("deadline_min_s", 0.7),  # T_max in [0.7, 1.0] s
        ("deadline_max_s", 1.0),
        ("task_bits_min", 0.5e6),  # D in [0.5 Mb, 1.5 Mb]
        ("task_bits_max", 1.5e6),
        ("cycles_per_bit_min", 500.0),  # C in [500, 1500]
        ("cycles_per_bit_max", 1500.0),
        ("compress_cycles_min", 100.0),  # J_k in [100, 300]
        ("compress_cycles_max", 300.0),
        ("k1", 0.3),  # Table III adjusting factors
        ("k2", 0.7),
        ("d_th_m", 350.0),  # Table III distance threshold
        # Zeng 2019 (model notes item 15)
        ("fuselage_drag_ratio", 0.6),
        ("rotor_solidity", 0.05),
        ("air_density_kgpm3", 1.225),
        # Model notes items 2, 11: AB-MAPPO mobility and chosen task ranges
        ("gm_mu_speed", 0.5),
        ("gm_mu_dir", 0.5),
        ("gm_mean_speed_mps", 2.0),
        ("gm_speed_std_mps", 1.0),
        ("gm_dir_std_rad", 0.5),
        ("compress_ratio_min", 0.2),
        ("compress_ratio_max", 0.5),
        ("decompress_cycles_min", 50.0),
        ("decompress_cycles_max", 150.0),
    ],
)
def test_default_matches_table(p: EnvParams, field: str, value: float) -> None:
    assert getattr(p, field) == pytest.approx(value, rel=1e-12)


def test_r_min_default_is_the_papers_value(p: EnvParams) -> None:
    """Model notes item 9: the paper's R_min = 2.2e4 bit/s, read with eq. (18)'s prefactor
    1/(2 T_p) (the duty dropped), and a clutter suppression of -40 dB (item 8)."""
    assert p.r_rad_min_bps == pytest.approx(2.2e4)
    assert not p.radar_duty_in_rate
    assert p.radar_rate_prefactor == pytest.approx(1 / (2 * 2e-5))  # 25,000 bit/s
    assert p.clutter_suppression == pytest.approx(1e-4, rel=1e-12)


# --------------------------------------------------------------------------- unit conversions


def test_noise_dbm_to_watt(p: EnvParams) -> None:
    # -65 dBm = 10^(-65/10) mW = 10^(-9.5) W = 3.16228e-10 W
    assert p.noise_w == pytest.approx(3.16227766e-10, rel=1e-8)


def test_channel_gain_db_to_linear(p: EnvParams) -> None:
    # rho = -30 dB = 10^-3
    assert p.channel_gain == pytest.approx(1e-3, rel=1e-12)


def test_target_gain_db_to_linear(p: EnvParams) -> None:
    # |phi|^2 = 21 dB = 10^2.1 = 125.8925
    assert p.target_gain == pytest.approx(125.892541, rel=1e-8)


@pytest.mark.parametrize(("dbm", "watt"), [(30.0, 1.0), (0.0, 1e-3), (-100.0, 1e-13)])
def test_noise_conversion_points(p: EnvParams, dbm: float, watt: float) -> None:
    # P[W] = 10^((P[dBm] - 30)/10): 30 dBm = 1 W, 0 dBm = 1 mW, -100 dBm = 1e-13 W
    assert p.replace(noise_dbm=dbm).noise_w == pytest.approx(watt, rel=1e-12)


def test_conversions_are_traceable(p: EnvParams) -> None:
    """dB fields are traced leaves: a jitted function sees a changed noise without recompiling
    on a new static value, and converts it identically."""
    f = jax.jit(lambda q: q.noise_w * 1e10)
    # -65 dBm -> 3.1623 (x1e10);  -60 dBm -> 10^-9 W -> 10.0 (x1e10)
    assert float(f(p)) == pytest.approx(3.16227766, rel=1e-5)
    assert float(f(p.replace(noise_dbm=-60.0))) == pytest.approx(10.0, rel=1e-5)


# --------------------------------------------------------------------------- radar threshold


def test_radar_snr_threshold_by_hand(p: EnvParams) -> None:
    """Inverse of eq. (18) without the duty: R_min = 1/(2 T) log2(1 + 2 B T gamma)
    => gamma_th = (2^(2 T R_min) - 1) / (2 B T).

    2 T R_min = 2 * 2e-5 * 2.2e4 = 0.88; 2^0.88 = 1.840375;
    2 B T = 2 * 1e7 * 2e-5 = 400  => gamma_th = 0.840375 / 400 = 2.10094e-3 (-26.78 dB).
    The printed prefactor with the duty and R_min = 220 bit/s gives the same threshold.
    """
    expected = (2.0**0.88 - 1.0) / 400.0
    assert expected == pytest.approx(2.10094e-3, rel=1e-4)
    assert p.radar_snr_threshold == pytest.approx(expected, rel=1e-12)
    assert 10 * math.log10(p.radar_snr_threshold) == pytest.approx(-26.776, abs=1e-3)
    q = p.replace(radar_duty_in_rate=True, r_rad_min_bps=220.0)
    assert q.radar_snr_threshold == pytest.approx(expected, rel=1e-12)


def test_radar_snr_threshold_printed_prefactor_is_infeasible(p: EnvParams) -> None:
    """Model notes item 9: with the printed prefactor duty/(2 T) = 250 bit/s and the paper's
    R_min = 2.2e4 bit/s the exponent is 88 and gamma_th = (2^88 - 1)/400 ~ 7.74e23, +239 dB."""
    q = p.replace(radar_duty_in_rate=True)
    assert q.radar_snr_threshold == pytest.approx((2.0**88 - 1.0) / 400.0, rel=1e-12)
    assert 10 * math.log10(q.radar_snr_threshold) == pytest.approx(238.9, abs=0.1)


def test_radar_snr_threshold_roundtrip(p: EnvParams) -> None:
    """Plugging gamma_th back into eq. (18) (written out here) returns R_min, with and
    without the duty in the prefactor."""
    cases = [(220.0, 0.01, 2e-5, True), (2.2e4, 0.01, 2e-5, False), (500.0, 0.05, 1e-5, True)]
    for r_min, duty, pulse, in_rate in cases:
        q = p.replace(
            r_rad_min_bps=r_min, radar_duty=duty, radar_pulse_s=pulse, radar_duty_in_rate=in_rate
        )
        g = q.radar_snr_threshold
        pre = (duty if in_rate else 1.0) / (2 * pulse)
        rate = pre * math.log2(1 + 2 * q.bandwidth_hz * pulse * g)
        assert rate == pytest.approx(r_min, rel=1e-9)


def test_clutter_suppression_range() -> None:
    _raises(["clutter_suppression_db", "5.0", "[-200, 0] dB"], clutter_suppression_db=5.0)


# --------------------------------------------------------------------------- validation


def _raises(match_parts: list[str], **kwargs: object) -> None:
    with pytest.raises(ValueError) as info:
        EnvParams(**kwargs)  # type: ignore[arg-type]
    msg = str(info.value)
    for part in match_parts:
        assert part in msg, f"{part!r} not in {msg!r}"


def test_zero_uavs_rejected() -> None:
    _raises(["num_uavs", "0", ">= 1"], num_uavs=0)


def test_zero_mus_rejected() -> None:
    _raises(["num_mus", "0", ">= 1"], num_mus=0)


def test_negative_mu_power_rejected() -> None:
    _raises(["mu_power_w", "-0.5", "> 0"], mu_power_w=-0.5)


def test_negative_radar_power_rejected() -> None:
    _raises(["radar_power_max_w", "-1.0", "> 0"], radar_power_max_w=-1.0)


@pytest.mark.parametrize("field", ["mu_cpu_max_hz", "uav_cpu_max_hz"])
@pytest.mark.parametrize("value", [0.0, -1e9])
def test_nonpositive_cpu_max_rejected(field: str, value: float) -> None:
    _raises([field, repr(value), "> 0"], **{field: value})


def test_deadline_longer_than_slot_rejected() -> None:
    """Sec. II-D: 0 <= T_max <= delta_t."""
    _raises(["deadline_max_s", "1.5", "slot_s", "1.0"], deadline_max_s=1.5)


def test_area_too_small_for_uavs_rejected() -> None:
    """5 UAVs use a G x G start grid with G = 2 ceil(sqrt 5) = 6 cells of side >= 2 d_min = 6 m,
    so the area must be >= 36 m; 30 m is rejected and the message gives the 36 m bound."""
    _raises(["area_side_m", "30.0", "36.0", "d_min"], area_side_m=30.0, num_uavs=5)
    EnvParams(area_side_m=36.0, num_uavs=5)  # exactly the bound is allowed


def test_large_d_min_rejected() -> None:
    # d_min = 100 m, 5 UAVs: need 2 * 100 * 6 = 1200 m > 1000 m
    _raises(["area_side_m", "1000.0", "1200.0"], d_min_m=100.0)


def test_bad_mu_layout_rejected() -> None:
    _raises(["mu_layout", "'grid'", "'uniform'", "'clustered'"], mu_layout="grid")


def test_bad_uav_start_rejected() -> None:
    _raises(["uav_start", "'corner'", "'random'", "'fixed'"], uav_start="corner")


def test_inverted_range_rejected() -> None:
    _raises(["task_bits_max", "task_bits_min"], task_bits_min=2e6)


def test_replace_unknown_field(p: EnvParams) -> None:
    msg = re.escape("unknown EnvParams field(s) ['not_a_field']; allowed:")
    with pytest.raises(ValueError, match=msg):
        p.replace(not_a_field=1.0)


def test_replace_validates(p: EnvParams) -> None:
    with pytest.raises(ValueError, match="num_uavs"):
        p.replace(num_uavs=0)
    with pytest.raises(ValueError, match="mu_layout"):
        p.replace(mu_layout="grid")


def test_replace_keeps_other_fields(p: EnvParams) -> None:
    q = p.replace(num_uavs=1, noise_dbm=-70.0)
    assert (q.num_uavs, q.noise_dbm, q.num_mus, q.bandwidth_hz) == (1, -70.0, 25, 10e6)
    assert p.num_uavs == 5  # original untouched (immutable)


# --------------------------------------------------------------------------- scenarios


@pytest.mark.parametrize(
    ("name", "m", "k", "start"),
    [
        ("default", 5, 25, "random"),
        ("s1-random", 3, 15, "random"),
        ("s2-fixed", 3, 15, "fixed"),
        ("s3-random", 10, 60, "random"),
        ("s4-fixed", 10, 60, "fixed"),
    ],
)
def test_scenario_sizes(name: str, m: int, k: int, start: str) -> None:
    q = scenarios.get(name)
    assert (q.num_uavs, q.num_mus, q.uav_start) == (m, k, start)
    # everything else keeps the Table II value
    assert q.bandwidth_hz == 10e6 and q.altitude_m == 200.0


def test_scenario_overrides() -> None:
    q = scenarios.get("s1-random", episode_length=7)
    assert (q.num_uavs, q.episode_length) == (3, 7)


def test_scenario_unknown_name() -> None:
    with pytest.raises(ValueError, match="nope"):
        scenarios.get("nope")


def test_scenario_names() -> None:
    assert {"default", "s1-random", "s2-fixed", "s3-random", "s4-fixed"} <= set(scenarios.names())


def test_params_on_a_device_or_out_of_jit_are_not_revalidated(p: EnvParams) -> None:
    """Leaves that became jax arrays (device_put, a jitted identity, tree_map) rebuild the
    dataclass without re-validation: validation is for what a user passes."""
    on_device = jax.device_put(p)
    assert float(on_device.omega) == pytest.approx(p.omega)
    back = jax.jit(lambda q: q)(p)
    assert float(back.noise_dbm) == pytest.approx(p.noise_dbm)
    jax.tree_util.tree_map(jax.numpy.asarray, p)
    jax.jit(lambda q: q.omega).lower(p)


def test_start_layouts_are_traced_leaves_that_come_back_as_strings() -> None:
    """`mu_layout`, `uav_start` and `num_clusters` are leaves (a string as its index in
    `CHOICES`), so Fig. 11's scenarios of one size have one pytree structure (what a jit
    cache keys on); the sizes stay in the structure. Rebuilding concrete leaves gives the
    strings back, and `choice_is` answers for concrete and traced params alike."""
    s1, s2, s3, s4 = (scenarios.get(n) for n in ("s1-random", "s2-fixed", "s3-random", "s4-fixed"))
    structure = jax.tree_util.tree_structure
    assert structure(s1) == structure(s2) and structure(s3) == structure(s4)
    assert structure(s1) != structure(s3)  # K and M are static
    leaves = dict(
        (jax.tree_util.keystr(k), v) for k, v in jax.tree_util.tree_flatten_with_path(s4)[0]
    )
    assert (leaves[".uav_start"], leaves[".mu_layout"], leaves[".num_clusters"]) == (1, 1, 4)
    assert CHOICES["uav_start"][1] == "fixed" and CHOICES["mu_layout"][1] == "clustered"
    back = jax.tree_util.tree_map(lambda x: x, s4)
    assert back == s4 and back.uav_start == "fixed"
    assert jax.device_put(s2).mu_layout == "uniform"
    assert choice_is(s4, "uav_start", "fixed") is True
    traced = jax.jit(lambda p: (choice_is(p, "uav_start", "fixed"), p.num_clusters))
    assert [bool(x) for x in traced(s3)] == [False, True]
    assert [int(x) for x in traced(s4)] == [1, 4]
