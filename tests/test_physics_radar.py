"""Radar sensing, eqs. (9), (15)-(18): echo, clutter, MMSE sensing SINR, estimation rate and
the least-power radar control (model notes items 7-10)."""

from __future__ import annotations

import functools
import math

import jax
import numpy as np
import pytest

from uav_iscc.experiments import calibration
from uav_iscc.params import EnvParams
from uav_iscc.physics import radar

BASE = EnvParams()
SIGMA2 = 10 ** (-9.5)  # -65 dBm
PHI2 = 10**2.1  # |phi|^2 = 21 dB
RHO = 1e-3
GAMMA_TH = (2**0.88 - 1) / 400  # inverse of eq. (18) at R_min = 2.2e4 bit/s (see test_params)
R_MIN = 2.2e4  # bit/s, with eq. (18)'s prefactor 1/(2 T_p) = 25,000 bit/s (item 9)
CHI = 1e-4  # clutter suppression -40 dB (item 8)


def _one(**kw: object) -> EnvParams:
    return BASE.replace(num_uavs=1, num_mus=1, **kw)


@functools.partial(jax.jit, static_argnames="p")
def _radar(uav: jax.Array, tgt: jax.Array, power: jax.Array, p: EnvParams) -> dict[str, jax.Array]:
    """The code under test as one compiled program (params static, folded in as constants as
    in an eager call): echo, beams and clutter of the layout; the least radar powers with the
    SINR and rate they give; and the SINR, rate and radar covariance at the given `power` [M]."""
    echo = radar.echo_signature(uav, tgt, p)
    beams = radar.beam_direction(uav, tgt, p)
    clutter = radar.clutter_signatures(uav, beams, p)
    least = radar.radar_power(echo, clutter, p)
    sinr_least = radar.sensing_sinr(least, echo, clutter, p)
    sinr = radar.sensing_sinr(power, echo, clutter, p)
    return {
        "echo": echo,
        "beams": beams,
        "clutter": clutter,
        "least": least,
        "sinr_least": sinr_least,
        "rate_least": radar.estimation_rate(sinr_least, p),
        "sinr": sinr,
        "rate": radar.estimation_rate(sinr, p),
        "cov": radar.covariance(radar.received_radar_signals(power, echo, clutter)),
    }


def _run(uav: object, tgt: object, p: EnvParams, power: object = None) -> dict[str, np.ndarray]:
    """`_radar` on float32 inputs (power defaults to 1 W per UAV), results as numpy."""
    power = np.ones(p.num_uavs) if power is None else power
    as32 = functools.partial(np.asarray, dtype=np.float32)
    out = _radar(as32(uav), as32(tgt), as32(power), p)
    return {k: np.asarray(v) for k, v in out.items()}


@functools.partial(jax.jit, static_argnames="p")
def _rate(gamma: jax.Array, p: EnvParams) -> jax.Array:
    return radar.estimation_rate(gamma, p)


def _steer(u: float, n: int = 4) -> np.ndarray:
    return np.exp(1j * np.pi * u * np.arange(n))


# --------------------------------------------------------------------------- echo, eq. (9)


def test_echo_signature_nadir_eq9() -> None:
    """Eq. (9) first term per unit power: phi (rho/d^2) a a^H a / sqrt(W) = phi (rho/d^2) sqrt(W) a.
    UAV straight above its target: d = H = 200 m, u = 0 (a = ones):
    sqrt(125.893) * (1e-3 / 4e4) * sqrt(4) = 11.2202 * 2.5e-8 * 2 = 5.6101e-7 per antenna."""
    echo = _run([[500.0, 500.0]], [[500.0, 500.0]], _one())["echo"]
    expected = math.sqrt(PHI2) * RHO / 200.0**2 * 2.0
    assert expected == pytest.approx(5.6101e-7, rel=1e-4)
    np.testing.assert_allclose(echo, np.full((1, 4), expected), rtol=1e-5)


def test_echo_signature_off_nadir_eq9() -> None:
    """Target 150 m along x: d^2 = 150^2 + 200^2 = 62500 (d = 250 m), u = 150/250 = 0.6:
    echo = 11.2202 * (1e-3/62500) * 2 * a(0.6) = 3.5905e-7 e^{j 0.6 pi n}."""
    echo = _run([[500.0, 500.0]], [[650.0, 500.0]], _one())["echo"]
    expected = math.sqrt(PHI2) * RHO / 62500.0 * 2.0 * _steer(0.6)
    np.testing.assert_allclose(echo[0], expected, rtol=1e-5, atol=1e-12)


def test_beam_direction_unit_norm_towards_target() -> None:
    """W_m = a(u_m)/sqrt(W_R): unit norm, u = 0.6 for the geometry above."""
    w = _run([[500.0, 500.0]], [[650.0, 500.0]], _one())["beams"]
    np.testing.assert_allclose(w[0], _steer(0.6) / 2, atol=1e-6)


# --------------------------------------------------------------------------- clutter

_clutter = jax.jit(radar.clutter_signatures, static_argnums=2)


def test_clutter_signatures_hand_values_with_single_antenna_beams() -> None:
    """Clutter Theta_{m,i} w_i = sqrt(rho/d_mi^2) a(u_{m<-i}) (a(u_{i->m})^H w_i). With beams
    w_i = e_0 the transmit gain is 1, so c_mi = sqrt(rho)/d_mi a(u_mi). UAVs at (100, 500),
    (400, 500), (400, 900): d01 = 300, d02 = 500, d12 = 400; u_01 = 300/300 = 1,
    u_02 = 300/500 = 0.6, u_12 = 0, and u_im = -u_mi."""
    p = BASE.replace(num_uavs=3, num_mus=1)
    pos = np.array([[100.0, 500.0], [400.0, 500.0], [400.0, 900.0]], np.float32)
    beams = np.zeros((3, 4), np.complex64)
    beams[:, 0] = 1.0
    c = np.asarray(_clutter(pos, beams, p))
    d = {(0, 1): 300.0, (0, 2): 500.0, (1, 2): 400.0}
    u = {(0, 1): 1.0, (0, 2): 0.6, (1, 2): 0.0}
    for (m, i), dist in d.items():
        amp = math.sqrt(RHO) / dist
        np.testing.assert_allclose(c[m, i], amp * _steer(u[m, i]), rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(c[i, m], amp * _steer(-u[m, i]), rtol=1e-5, atol=1e-9)
    for m in range(3):
        assert np.all(c[m, m] == 0)


def test_clutter_signatures_zero_diagonal_and_symmetric_magnitude() -> None:
    """No self-clutter (i = m). The UAV-UAV path loss is reciprocal and, with broadside beams
    (every target below its UAV, w = ones/2), |a(-u)^H w| = |a(u)^H w|, so ||c_mi|| = ||c_im||
    = sqrt(rho)/d_mi * |sum_n e^{-j pi n u}|/2 * sqrt(W)."""
    p = BASE.replace(num_uavs=3, num_mus=1)
    pos = np.array([[120.0, 300.0], [610.0, 480.0], [350.0, 820.0]])
    c = _run(pos, pos, p)["clutter"]
    norms = np.linalg.norm(c, axis=-1)
    np.testing.assert_allclose(np.diag(norms), 0.0, atol=0)
    np.testing.assert_allclose(norms, norms.T, rtol=1e-5)
    for m in range(3):
        for i in range(3):
            if m == i:
                continue
            dx, dy = pos[i] - pos[m]
            dist = math.hypot(dx, dy)
            gain_tx = abs(np.sum(np.exp(-1j * np.pi * (-dx / dist) * np.arange(4)))) / 2
            expected = math.sqrt(RHO) / dist * gain_tx * 2
            assert norms[m, i] == pytest.approx(expected, rel=1e-4)


# --------------------------------------------------------------------------- SINR, eqs. (16)-(17)


def test_sensing_sinr_no_clutter_eq16() -> None:
    """Single UAV: R = sigma^2 I, so gamma = P ||echo||^2 / sigma^2
    = P |phi|^2 (rho/d^2)^2 W^2 / sigma^2. At d = 200 m: 125.893 * (2.5e-8)^2 * 16 / 3.16228e-10
    = 3.98107e-3 per watt; P = 2 W -> 7.96214e-3."""
    gamma = float(_run([[500.0, 500.0]], [[500.0, 500.0]], _one(), [2.0])["sinr"][0])
    expected = 2.0 * PHI2 * (RHO / 4e4) ** 2 * 16 / SIGMA2
    assert expected == pytest.approx(7.96214e-3, rel=1e-4)
    assert gamma == pytest.approx(expected, rel=1e-5)


def test_sensing_sinr_independent_of_angle_without_clutter() -> None:
    """||a(u)||^2 = W for any u: same d, different bearing -> same SINR (d^2 = 62500 here)."""
    p = _one()
    vals = []
    for tgt in ([650.0, 500.0], [500.0, 650.0], [410.0, 380.0]):
        vals.append(float(_run([[500.0, 500.0]], [tgt], p, [1.0])["sinr"][0]))
    expected = PHI2 * (RHO / 62500.0) ** 2 * 16 / SIGMA2
    np.testing.assert_allclose(vals, expected, rtol=1e-5)


def test_sensing_sinr_with_clutter_vs_numpy_mmse() -> None:
    """Eqs. (16)-(17) with the MMSE filter c = R^{-1} Xi W: gamma_m = P_m e^H R_m^{-1} e,
    R_m = chi sum_i P_i c_mi c_mi^H + sigma^2 I, against numpy; and MMSE >= matched filter.
    Both without suppression (chi = 1) and with the default -40 dB."""
    for chi in (1.0, CHI):
        _sinr_vs_numpy(chi)


def _sinr_vs_numpy(chi: float) -> None:
    p = BASE.replace(num_uavs=3, num_mus=1, clutter_suppression_db=10 * math.log10(chi))
    uav = np.array([[200.0, 200.0], [260.0, 210.0], [700.0, 800.0]])
    tgt = np.array([[300.0, 250.0], [150.0, 100.0], [720.0, 790.0]])
    P = np.array([1.0, 3.0, 0.5])
    out = _run(uav, tgt, p, P)
    gamma = out["sinr"]
    e, c = out["echo"].astype(complex), out["clutter"].astype(complex)
    for m in range(3):
        R = SIGMA2 * np.eye(4) + chi * sum(
            P[i] * np.outer(c[m, i], c[m, i].conj()) for i in range(3)
        )
        ref = P[m] * np.real(np.vdot(e[m], np.linalg.solve(R, e[m])))
        assert gamma[m] == pytest.approx(ref, rel=2e-4)
        matched = P[m] * np.linalg.norm(e[m]) ** 4 / np.real(np.vdot(e[m], R @ e[m]))
        assert gamma[m] >= matched * (1 - 1e-4)
        assert gamma[m] <= P[m] * np.linalg.norm(e[m]) ** 2 / SIGMA2 * (1 + 1e-5)


def test_sensing_sinr_close_uavs_strong_clutter() -> None:
    """Eqs. (16)-(17) when two UAVs fly 5 m apart (allowed: d_min = 3 m). The clutter from the
    other UAV is ~69 dB above the noise, but UAV 0's echo is almost orthogonal to it
    (sin^2 of the angle = 0.9983), so the MMSE SINR must stay just below the clutter-free value
    P ||e||^2 / sigma^2 = 5.5079e-3: float64 numpy on the same float32 e, c gives 5.4987e-3.
    Invariant: interference never raises the MMSE SINR above the clutter-free SINR.
    Without clutter suppression (0 dB), the regime float32 struggles with."""
    p = BASE.replace(num_uavs=2, num_mus=1, clutter_suppression_db=0.0)
    uav = np.array([[400.0, 400.0], [403.0, 404.0]])
    tgt = np.array([[318.0, 437.0], [278.0, 504.0]])
    P = np.array([2.0, 5.0])
    out = _run(uav, tgt, p, P)
    gamma = out["sinr"].astype(np.float64)
    e, c = out["echo"].astype(complex), out["clutter"].astype(complex)
    free = P * np.sum(np.abs(e) ** 2, -1) / SIGMA2
    ref = np.empty(2)
    for m in range(2):
        R = SIGMA2 * np.eye(4) + sum(P[i] * np.outer(c[m, i], c[m, i].conj()) for i in range(2))
        ref[m] = P[m] * np.real(np.vdot(e[m], np.linalg.solve(R, e[m])))
    assert ref[0] == pytest.approx(5.4987e-3, rel=1e-3)
    assert np.all(gamma <= free * (1 + 1e-4))
    np.testing.assert_allclose(gamma, ref, rtol=1e-2)


# --------------------------------------------------------------------------- rate, eq. (18)


def test_estimation_rate_eq18_by_hand() -> None:
    """Eq. (18) without the duty (item 9): R = 1/(2 T) log2(1 + 2 B T gamma), 1/(2T) =
    1/4e-5 = 25,000 bit/s, 2 B T = 400. gamma = 1 -> 25000 log2(401) = 216,186;
    gamma = 0 -> 0; gamma = gamma_th -> R_min = 2.2e4; gamma = 0.01 -> 25000 log2(5) = 58,048.
    With the printed prefactor duty/(2T) = 250 bit/s every value is 100 times smaller."""
    gamma = np.array([1.0, 0.0, GAMMA_TH, 0.01], np.float32)
    r = np.asarray(_rate(gamma, BASE))
    expected = [25e3 * math.log2(401), 0.0, R_MIN, 25e3 * math.log2(5)]
    np.testing.assert_allclose(r, expected, rtol=1e-5, atol=1e-2)
    assert r[0] == pytest.approx(216186, rel=1e-5)
    printed = np.asarray(_rate(gamma, BASE.replace(radar_duty_in_rate=True)))
    np.testing.assert_allclose(printed, np.asarray(expected) / 100, rtol=1e-5, atol=1e-4)


def test_estimation_rate_uses_parameters() -> None:
    """Model notes item 9: duty, pulse and bandwidth are parameters. duty 0.5 in the
    prefactor, T = 1e-5, B = 5 MHz: 0.5/(2e-5) log2(1 + 2 * 5e6 * 1e-5 * 0.3) = 2.5e4 log2(31)
    = 1.23851e5."""
    p = BASE.replace(radar_duty=0.5, radar_pulse_s=1e-5, bandwidth_hz=5e6, radar_duty_in_rate=True)
    r = float(_rate(np.float32(0.3), p))
    assert r == pytest.approx(2.5e4 * math.log2(31.0), rel=1e-5)


# --------------------------------------------------------------------------- power control


def test_radar_power_single_uav_meets_threshold_exactly() -> None:
    """Least power meeting R_min (model notes item 7): P = gamma_th / (per-watt SINR)
    = 2.10094e-3 / 3.98107e-3 = 0.52773 W at d = 200 m, and then R_rad = R_min = 2.2e4 bit/s."""
    out = _run([[500.0, 500.0]], [[500.0, 500.0]], _one())
    power = float(out["least"][0])
    assert power == pytest.approx(GAMMA_TH / (PHI2 * (RHO / 4e4) ** 2 * 16 / SIGMA2), rel=1e-5)
    assert power == pytest.approx(0.52773, rel=1e-4)
    r = float(out["rate_least"][0])
    assert r == pytest.approx(R_MIN, rel=1e-5)


def test_radar_power_infeasible_gives_p_max() -> None:
    """Target 800 m away horizontally: d^2 = 6.8e5, per-watt SINR = 125.893 (1e-3/6.8e5)^2 16
    / 3.16228e-10 = 1.3776e-5, so even 10 W gives 1.3776e-4 < gamma_th = 2.1e-3: P = P_max = 10 W,
    and R_rad = 25000 log2(1 + 400 * 1.3776e-3) = 1,935 bit/s < R_min."""
    out = _run([[100.0, 500.0]], [[900.0, 500.0]], _one())
    P = out["least"]
    assert P[0] == pytest.approx(10.0, rel=1e-6)
    r = float(out["rate_least"][0])
    per_watt = PHI2 * (RHO / 6.8e5) ** 2 * 16 / SIGMA2
    assert r == pytest.approx(25e3 * math.log2(1 + 400 * 10 * per_watt), rel=1e-4)
    assert r == pytest.approx(1935, rel=1e-3)
    assert r < R_MIN


def test_radar_power_multi_uav_clutter_meets_threshold() -> None:
    """With clutter (3 UAVs near their targets) every feasible UAV ends at R_rad = R_min and
    P <= P_max, and the powers are the fixed point P_m = gamma_th / (per-watt SINR under the
    others' clutter at the returned powers)."""
    p = BASE.replace(num_uavs=3, num_mus=1)
    uav = np.array([[200.0, 200.0], [260.0, 210.0], [700.0, 800.0]])
    tgt = np.array([[300.0, 250.0], [150.0, 100.0], [720.0, 790.0]])
    out = _run(uav, tgt, p)
    assert np.all(out["least"] < 10.0)
    np.testing.assert_allclose(out["rate_least"], R_MIN, rtol=1e-4)


def test_radar_power_mixed_feasibility() -> None:
    """UAV 0 far from its target (infeasible) radiates P_max; UAV 1 near its target still meets
    R_min exactly despite UAV 0's full-power clutter."""
    p = BASE.replace(num_uavs=2, num_mus=1)
    uav = np.array([[100.0, 100.0], [400.0, 300.0]])
    tgt = np.array([[950.0, 900.0], [420.0, 330.0]])
    out = _run(uav, tgt, p)
    P = out["least"]
    assert P[0] == pytest.approx(10.0)
    assert P[1] < 10.0
    r = out["rate_least"]
    assert r[0] < R_MIN
    assert r[1] == pytest.approx(R_MIN, rel=1e-4)


def _yates_reference(
    e: np.ndarray, c: np.ndarray, p_max: float, chi: float, steps: int = 300
) -> np.ndarray:
    """Least powers meeting gamma_th under mutual clutter, capped at p_max: the Yates fixed
    point P_m = min(p_max, gamma_th / g_m(P)), g_m(P) = e_m^H (sigma^2 I + chi sum_i P_i c_mi
    c_mi^H)^{-1} e_m, iterated to convergence in float64 (independent of the code)."""
    m_count, w = e.shape
    P = np.zeros(m_count)
    for _ in range(steps):
        g = np.empty(m_count)
        for m in range(m_count):
            R = SIGMA2 * np.eye(w) + chi * sum(
                P[i] * np.outer(c[m, i], c[m, i].conj()) for i in range(m_count)
            )
            g[m] = np.real(np.vdot(e[m], np.linalg.solve(R, e[m])))
        P = np.minimum(p_max, GAMMA_TH / g)
    return P


# Five UAVs within ~40 m of each other (strong clutter coupling), and five spread out (three
# cannot reach R_min, the other two couple through clutter).
CLOSE = (
    [[144.4, 129.3], [108.8, 120.4], [111.4, 128.8], [118.1, 114.1], [129.2, 111.3]],
    [[75.5, 158.4], [42.9, 51.3], [-62.4, -46.8], [250.5, -69.3], [70.6, 65.7]],
)
SPREAD = (
    [[191.2, 399.1], [970.9, 223.5], [623.5, 364.9], [716.9, 868.2], [594.3, 835.7]],
    [[336.9, 307.7], [946.7, 256.1], [541.8, 398.3], [780.6, 1048.5], [677.8, 804.4]],
)


def _five(layout, supp_db: float, iterations: int = 16):
    """(code powers, float64 reference powers, code outputs, params) of a 5-UAV layout; the
    code outputs' "sinr" and "rate" are at the code's own powers."""
    p = BASE.replace(
        num_uavs=5, num_mus=1, clutter_suppression_db=supp_db, radar_power_iterations=iterations
    )
    out = _run(np.array(layout[0]), np.array(layout[1]), p)
    ref = _yates_reference(
        out["echo"].astype(complex), out["clutter"].astype(complex), 10.0, 10 ** (supp_db / 10)
    )
    out["sinr"], out["rate"] = out["sinr_least"], out["rate_least"]
    return out["least"].astype(np.float64), ref, out, p


@pytest.mark.parametrize(
    ("layout", "supp_db"),
    [(CLOSE, -40.0), (SPREAD, -40.0), (SPREAD, 0.0)],
    ids=["close-40dB", "spread-40dB", "spread-0dB"],
)
def test_radar_power_five_uavs_is_least_feasible_fixed_point(layout, supp_db: float) -> None:
    """Model notes item 7 with M = 5: the returned powers are the least powers meeting R_min
    (numpy Yates fixed point, converged): P = P* (rtol 1e-3), every UAV below P_max ends at
    R_rad = R_min, every UAV at P_max falls short of it."""
    P, ref, out, _ = _five(layout, supp_db)
    np.testing.assert_allclose(P, ref, rtol=1e-3)
    r = out["rate"]
    feasible = ref < 10.0
    assert feasible.any()
    np.testing.assert_allclose(r[feasible], R_MIN, rtol=1e-4)
    assert np.all(r[~feasible] < R_MIN)


def test_radar_power_unsuppressed_close_uavs_invariants_and_float32() -> None:
    """Without clutter suppression, UAVs tens of metres apart put their clutter > 60 dB
    above the noise. The invariants hold: powers finite and in [0, P_max], SINRs finite and
    at most the clutter-free value. The powers stay within a few % of the float64 fixed
    point with the default 17 updates and with 200 (measured 0.1-1.8 %, depending on
    float32 rounding, which moves the near-singular clutter solves: the regime of the known
    limitation, docs/model.md)."""
    P16, ref, out16, _ = _five(CLOSE, 0.0)
    P200, _, out200, _ = _five(CLOSE, 0.0, iterations=200)
    for P, out in ((P16, out16), (P200, out200)):
        assert np.all(np.isfinite(P)) and np.all((P >= 0) & (P <= 10.0))
        g = out["sinr"].astype(np.float64)
        free = P * np.sum(np.abs(out["echo"]) ** 2, -1) / SIGMA2
        assert np.all(np.isfinite(g)) and np.all(g <= free * (1 + 1e-5))
        assert np.max(np.abs(P / ref - 1)) < 0.05


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="known limitation (docs/model.md): float32 loses the noise floor under clutter "
    "> ~60 dB above it (UAVs a few metres apart, clutter not suppressed)",
)
def test_radar_power_unsuppressed_close_uavs_accuracy() -> None:
    """The same layout's powers within 1e-3 of the float64 fixed point (fails: 0.9 %)."""
    P, ref, *_ = _five(CLOSE, 0.0)
    np.testing.assert_allclose(P, ref, rtol=1e-3)


def test_radar_full_power_returns_p_max() -> None:
    """Accuracy-maximisation scheme (model notes item 21): P = P_rad^max regardless of need."""
    p = BASE.replace(num_uavs=2, num_mus=1, radar_full_power=True, radar_power_max_w=7.5)
    out = _run([[500.0, 500.0], [100.0, 100.0]], [[500.0, 500.0], [900.0, 900.0]], p)
    np.testing.assert_allclose(out["least"], [7.5, 7.5])


# --------------------------------------------------------------------------- comm interference


def test_radar_covariance_at_uav_receivers() -> None:
    """Radar term of eq. (13): at UAV m, sum of P_m e_m e_m^H (own echo) and P_i c_mi c_mi^H
    (other UAVs' direct signals), against numpy."""
    p = BASE.replace(num_uavs=2, num_mus=1)
    uav = np.array([[200.0, 200.0], [500.0, 260.0]])
    tgt = np.array([[300.0, 250.0], [450.0, 100.0]])
    P = np.array([0.7, 2.0])
    out = _run(uav, tgt, p, P)
    cov = out["cov"]
    e, c = out["echo"].astype(complex), out["clutter"].astype(complex)
    for m in range(2):
        ref = P[m] * np.outer(e[m], e[m].conj())
        ref = ref + sum(P[i] * np.outer(c[m, i], c[m, i].conj()) for i in range(2))
        np.testing.assert_allclose(cov[m], ref, rtol=1e-4, atol=1e-6 * np.max(np.abs(ref)))


# --------------------------------------------------------------------------- calibration (item 8)


@pytest.mark.parametrize("M", calibration.SCENARIO_UAVS)
def test_calibration_hovering_meets_and_far_cannot(M: int) -> None:
    """docs/model.md item 8, with the other UAVs' clutter: every UAV hovering over its own
    target meets R_min in >= 95 % of random layouts (measured 99.5-100 %), and at 400 m from
    it none can (the clutter-free radius at P_max is 366 m: d^4 = P_max |phi|^2 rho^2 W^2 /
    (sigma^2 gamma_th) = 10 * 125.89 * 1e-6 * 16 / (3.162e-10 * 2.1009e-3) = 3.03e10 m^4 ->
    d = 417.3 m -> horizontal sqrt(417.3^2 - 200^2) = 366.3 m)."""
    p = BASE.replace(num_uavs=M, num_mus=M)
    assert calibration.radar_feasibility(p, 0.0, layouts=300)["meets_pct"] >= 95.0
    assert calibration.radar_feasibility(p, 400.0, layouts=300)["meets_pct"] == 0.0
    unsuppressed = p.replace(clutter_suppression_db=0.0)
    if M >= 5:  # without suppression the calibration fails (the reason for it)
        assert calibration.radar_feasibility(unsuppressed, 0.0, layouts=300)["meets_pct"] < 95.0
