"""MU Gauss-Markov mobility, eqs. (3)-(6) (model notes item 2), and UAV kinematics,
eqs. (31)-(33) (model notes item 3)."""

from __future__ import annotations

import functools
import math

import jax
import numpy as np
import pytest

from uav_iscc.params import EnvParams
from uav_iscc.physics import kinematics, mobility

BASE = EnvParams()

# The code under test compiled once per shape (eagerly, every op would compile on its own).
# Keys are made inside from an integer seed: jax.random.PRNGKey(seed) there is the same key.


@functools.partial(jax.jit, static_argnums=(0, 4))
def _gauss_markov(seed: int, v: jax.Array, th: jax.Array, th_bar: jax.Array, p: EnvParams):
    return mobility.gauss_markov(jax.random.PRNGKey(seed), v, th, th_bar, p)


@functools.partial(jax.jit, static_argnums=(0, 5))
def _move(seed: int, pos: jax.Array, v: jax.Array, th: jax.Array, th_bar: jax.Array, p: EnvParams):
    return mobility.move(jax.random.PRNGKey(seed), pos, v, th, th_bar, p)


_reflect = jax.jit(mobility.reflect, static_argnums=3)
_clip_norm = jax.jit(kinematics.clip_norm, static_argnums=1)
_pairwise_distance = jax.jit(kinematics.pairwise_distance)


def _f32(x: object) -> np.ndarray:
    return np.asarray(x, np.float32)


def _quiet(**kw: object) -> EnvParams:
    """Zero noise std, distinct memories mu_1 = 0.3 (speed), mu_2 = 0.8 (direction)."""
    base = {
        "gm_speed_std_mps": 0.0,
        "gm_dir_std_rad": 0.0,
        "gm_mu_speed": 0.3,
        "gm_mu_dir": 0.8,
        "gm_mean_speed_mps": 2.0,
    }
    return BASE.replace(**{**base, **kw})


# --------------------------------------------------------------------------- eqs. (3)-(4)


def test_gauss_markov_zero_noise_eq3_eq4() -> None:
    """Zero noise: v' = mu1 v + (1 - mu1) v_bar and theta' = mu2 theta + (1 - mu2) theta_bar.
    mu1 = 0.3, v_bar = 2: v = [1, 3, 0] -> 0.3 v + 1.4 = [1.7, 2.3, 1.4].
    mu2 = 0.8: theta = [0.5, -1, 2], theta_bar = [0, 1, 2] -> [0.4, -0.6, 2.0].
    (The paper's (1 - mu1) in the direction update would give [0.4, -0.1, 3.0].)"""
    v, th = _gauss_markov(
        0, _f32([1.0, 3.0, 0.0]), _f32([0.5, -1.0, 2.0]), _f32([0.0, 1.0, 2.0]), _quiet()
    )
    np.testing.assert_allclose(np.asarray(v), [1.7, 2.3, 1.4], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(th), [0.4, -0.6, 2.0], rtol=1e-6, atol=1e-7)


def test_gauss_markov_noise_moments_eq3_eq4() -> None:
    """With noise: v' - (mu1 v + (1 - mu1) v_bar) ~ N(0, (1 - mu1^2) sigma_v^2) and
    theta' - (...) ~ N(0, (1 - mu2^2) sigma_theta^2). mu1 = 0.5, sigma_v = 1 -> std 0.866;
    mu2 = 0.8, sigma_theta = 0.5 -> std 0.6 * 0.5 = 0.3. 20000 MUs: std error ~0.5%.
    v_bar = v = 10 keeps the speed floor at 0 out of play (11 sigma away)."""
    p = BASE.replace(gm_mu_speed=0.5, gm_mu_dir=0.8, gm_mean_speed_mps=10.0, gm_speed_std_mps=1.0,
                     gm_dir_std_rad=0.5)  # fmt: skip
    n = 20000
    v, th = _gauss_markov(
        3, _f32(np.full(n, 10.0)), _f32(np.full(n, 1.0)), _f32(np.full(n, 0.5)), p
    )
    dv = np.asarray(v) - 10.0
    dth = np.asarray(th) - (0.8 * 1.0 + 0.2 * 0.5)
    assert abs(dv.mean()) < 0.03 and abs(dth.mean()) < 0.01
    assert dv.std() == pytest.approx(math.sqrt(0.75), rel=0.03)
    assert dth.std() == pytest.approx(0.3, rel=0.03)
    assert abs(np.corrcoef(dv, dth)[0, 1]) < 0.05  # Phi and Psi independent


def test_gauss_markov_speed_floor() -> None:
    """Speeds are floored at 0: with v = v_bar = 0 and sigma_v = 1, v' = max(0, 0.866 Phi),
    so about half are exactly 0 and none negative."""
    p = BASE.replace(gm_mean_speed_mps=0.0)
    v, _ = _gauss_markov(4, _f32(np.zeros(4000)), _f32(np.zeros(4000)), _f32(np.zeros(4000)), p)
    v = np.asarray(v)
    assert v.min() >= 0.0
    assert np.mean(v == 0.0) == pytest.approx(0.5, abs=0.04)


# --------------------------------------------------------------------------- reflection


def test_reflect_mirrors_position_and_heading() -> None:
    """Side 100. x < 0 -> -x and theta -> pi - theta; x > side -> 2 side - x (same heading map);
    y < 0 -> -y and theta -> -theta; y > side -> 2 side - y; a corner does both.
    Headings are compared through (cos, sin): mirroring at an x-edge flips cos, at a y-edge sin."""
    pos = _f32(
        [[-5.0, 50.0], [105.0, 50.0], [50.0, -3.0], [50.0, 104.0], [-2.0, 103.0], [50.0, 50.0]]
    )
    th = _f32([math.pi, 0.2, -math.pi / 2, 1.0, 3.5, 0.7])
    th_bar = _f32([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    new_pos, new_th, new_bar = _reflect(pos, th, th_bar, 100.0)
    np.testing.assert_allclose(
        np.asarray(new_pos),
        [[5.0, 50.0], [95.0, 50.0], [50.0, 3.0], [50.0, 96.0], [2.0, 97.0], [50.0, 50.0]],
        atol=1e-5,
    )
    flip = np.array([[-1, 1], [-1, 1], [1, -1], [1, -1], [-1, -1], [1, 1]])  # (cos, sin) signs
    for old, new in ((th, new_th), (th_bar, new_bar)):
        o, n = np.asarray(old, float), np.asarray(new, float)
        np.testing.assert_allclose(np.cos(n), flip[:, 0] * np.cos(o), atol=1e-6)
        np.testing.assert_allclose(np.sin(n), flip[:, 1] * np.sin(o), atol=1e-6)


def test_reflect_keeps_mus_inside() -> None:
    """Any point within one side-length outside the area is mirrored into [0, side]^2."""
    rng = np.random.default_rng(0)
    pos = _f32(rng.uniform(-90, 190, (500, 2)))
    th = _f32(rng.uniform(-np.pi, np.pi, 500))
    new_pos, _, _ = _reflect(pos, th, th, 100.0)
    new_pos = np.asarray(new_pos)
    assert new_pos.min() >= 0.0 and new_pos.max() <= 100.0
    # mirror image: distance to the nearest edge is preserved for points that left
    x = np.asarray(pos)[:, 0]
    expected_x = np.where(x < 0, -x, np.where(x > 100, 200 - x, x))
    np.testing.assert_allclose(new_pos[:, 0], expected_x, atol=1e-4)


def test_move_eq5_eq6_then_update() -> None:
    """Eqs. (5)-(6): x' = x + v cos(theta) dt, y' = y + v sin(theta) dt with the current (v, theta),
    then eqs. (3)-(4) update (v, theta) (zero noise).
    MU0 at (10, 10), v = 2, theta = pi/4 -> (10 + sqrt 2, 10 + sqrt 2); v' = 0.3*2 + 1.4 = 2.0,
    theta' = 0.8 pi/4 + 0.2 * 0 = 0.628319.
    MU1 at (99, 50), v = 3, theta = 0 -> x = 102 is reflected to 98, heading and mean heading
    mirrored to pi; then v' = 0.9 + 1.4 = 2.3, theta' = 0.8 pi + 0.2 pi = pi."""
    p = _quiet(area_side_m=100.0)
    pos, v, th, th_bar = _move(
        0, _f32([[10.0, 10.0], [99.0, 50.0]]), _f32([2.0, 3.0]), _f32([math.pi / 4, 0.0]),
        _f32([0.0, 0.0]), p,
    )  # fmt: skip
    th, th_bar = np.asarray(th), np.asarray(th_bar)
    s2 = math.sqrt(2.0)
    np.testing.assert_allclose(np.asarray(pos), [[10 + s2, 10 + s2], [98.0, 50.0]], atol=1e-5)
    np.testing.assert_allclose(np.asarray(v), [2.0, 2.3], rtol=1e-6)
    assert float(th[0]) == pytest.approx(0.8 * math.pi / 4, rel=1e-6)
    assert math.cos(float(th[1])) == pytest.approx(-1.0, abs=1e-6)
    assert math.cos(float(th_bar[1])) == pytest.approx(-1.0, abs=1e-6)


def test_move_many_slots_stays_inside() -> None:
    """Invariant: 200 noisy slots of Gauss-Markov motion never leave [0, X]^2 (X = 100 m)."""
    p = BASE.replace(area_side_m=100.0, gm_mean_speed_mps=8.0, gm_speed_std_mps=3.0)
    rng = np.random.default_rng(1)
    state = (
        _f32(rng.uniform(0, 100, (64, 2))),
        _f32(np.full(64, 8.0)),
        _f32(rng.uniform(-np.pi, np.pi, 64)),
        _f32(rng.uniform(-np.pi, np.pi, 64)),
    )

    def body(carry, key):
        nxt = mobility.move(key, *carry, p)
        return nxt, nxt[0]

    @jax.jit
    def trajectory(state):
        return jax.lax.scan(body, state, jax.random.split(jax.random.PRNGKey(0), 200))[1]

    traj = np.asarray(trajectory(state))
    assert traj.min() >= 0.0 and traj.max() <= 100.0


# --------------------------------------------------------------------------- UAV kinematics


_fly_jit = jax.jit(kinematics.fly, static_argnums=3)


def _fly(pos, vel, acc, p: EnvParams = BASE) -> kinematics.Flight:
    f = _fly_jit(_f32(pos), _f32(vel), _f32(acc), p)
    return kinematics.Flight(*(np.asarray(x, dtype=np.float64) for x in f))


def test_fly_limits_inactive_eq31() -> None:
    """Eq. (31): q' = q + v dt + a dt^2 / 2, v' = v + a dt when ||a|| <= a_max, ||v'|| <= v_max.
    dt = 1: q = (500, 500), v = (3, -4), a = (1, 2) -> v' = (4, -2), q' = (503.5, 497);
    mean speed ||(v + v')/2|| = ||(3.5, -3)|| = 4.60977."""
    f = _fly([[500.0, 500.0]], [[3.0, -4.0]], [[1.0, 2.0]])
    np.testing.assert_allclose(f.vel, [[4.0, -2.0]], atol=1e-5)
    np.testing.assert_allclose(f.pos, [[503.5, 497.0]], atol=1e-4)
    np.testing.assert_allclose(f.mean_speed, [math.hypot(3.5, 3.0)], rtol=1e-6)
    np.testing.assert_allclose(f.overshoot, [0.0])


def test_fly_dt_squared_term_eq31() -> None:
    """dt = 2 s: v = (1, 0), a = (1, 0) -> v' = (3, 0), q' = q + 1*2 + 1*4/2 = q + 4."""
    p = BASE.replace(slot_s=2.0)
    f = _fly([[100.0, 100.0]], [[1.0, 0.0]], [[1.0, 0.0]], p)
    np.testing.assert_allclose(f.pos, [[104.0, 100.0]], atol=1e-4)
    np.testing.assert_allclose(f.vel, [[3.0, 0.0]], atol=1e-6)


def test_fly_acceleration_clipped_by_scaling_eq33() -> None:
    """Eq. (33) ||a|| <= a_max by scaling: a = (30, 40) (norm 50) -> (3, 4) (norm 5, same
    direction), not per-component clipping (which would give (5, 5)).
    From rest: v' = (3, 4), q' = q + (1.5, 2)."""
    f = _fly([[500.0, 500.0]], [[0.0, 0.0]], [[30.0, 40.0]])
    np.testing.assert_allclose(f.vel, [[3.0, 4.0]], atol=1e-5)
    np.testing.assert_allclose(f.pos, [[501.5, 502.0]], atol=1e-4)


def test_fly_speed_clipped_by_scaling_eq33() -> None:
    """||v'|| <= v_max by scaling: v = (12, 16) (20 m/s), a = (3, 4) -> v + a = (15, 20) (25 m/s)
    -> scaled to (12, 16); the position moves with (v + v')/2 = (12, 16)."""
    f = _fly([[500.0, 500.0]], [[12.0, 16.0]], [[3.0, 4.0]])
    np.testing.assert_allclose(f.vel, [[12.0, 16.0]], atol=1e-4)
    np.testing.assert_allclose(f.pos, [[512.0, 516.0]], atol=1e-3)


def test_fly_random_inputs_respect_limits() -> None:
    """Invariants over random states and commands: ||v'|| <= v_max, ||v' - v|| <= a_max dt
    whenever no limit other than a_max acts, positions inside [0, X]^2, overshoot >= 0."""
    rng = np.random.default_rng(2)
    pos = rng.uniform(0, 1000, (256, 2))
    vel = _clip_norm(_f32(rng.normal(0, 15, (256, 2))), 20.0)
    acc = rng.normal(0, 10, (256, 2))
    f = _fly(pos, vel, acc)
    assert np.all(np.linalg.norm(f.vel, axis=-1) <= 20.0 * (1 + 1e-6))
    assert f.pos.min() >= 0.0 and f.pos.max() <= 1000.0
    assert np.all(f.overshoot >= 0.0)
    # the applied acceleration never exceeds a_max: check where neither v_max nor the edge acted
    dv = f.vel - np.asarray(vel)
    free = (np.linalg.norm(f.vel, axis=-1) < 19.99) & (f.overshoot == 0)
    assert free.sum() > 100
    assert np.all(np.linalg.norm(dv[free], axis=-1) <= 5.0 * (1 + 1e-5))
    # and keeps the commanded direction
    cos = np.sum(dv[free] * acc[free], -1) / (
        np.linalg.norm(dv[free], axis=-1) * np.linalg.norm(acc[free], axis=-1)
    )
    np.testing.assert_allclose(cos, 1.0, atol=1e-4)


def test_fly_stops_at_edge_and_reports_overshoot() -> None:
    """Boundary: q = (995, 500), v = (10, 2), a = 0 -> wanted (1005, 502): clipped to (1000, 502),
    overshoot 5 m, the outward velocity component zeroed -> v' = (0, 2).
    Corner: q = (2, 2), v = (-10, -10) -> wanted (-8, -8): (0, 0), overshoot sqrt(128) = 11.3137,
    v' = (0, 0)."""
    f = _fly([[995.0, 500.0], [2.0, 2.0]], [[10.0, 2.0], [-10.0, -10.0]], [[0.0, 0.0]] * 2)
    np.testing.assert_allclose(f.pos, [[1000.0, 502.0], [0.0, 0.0]], atol=1e-4)
    np.testing.assert_allclose(f.overshoot, [5.0, math.sqrt(128.0)], rtol=1e-5)
    np.testing.assert_allclose(f.vel, [[0.0, 2.0], [0.0, 0.0]], atol=1e-6)


def test_clip_norm() -> None:
    """Rows scaled to norm <= max: (6, 8) with max 5 -> (3, 4); (0.3, 0.4) untouched; 0 stays 0."""
    x = _clip_norm(_f32([[6.0, 8.0], [0.3, 0.4], [0.0, 0.0]]), 5.0)
    np.testing.assert_allclose(np.asarray(x), [[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]], atol=1e-6)


def test_pairwise_distance_eq32() -> None:
    """Eq. (32) distances: (0, 0), (3, 4), (6, 8) -> d01 = 5, d02 = 10, d12 = 5; diagonal +inf
    (a UAV never collides with itself); symmetric."""
    d = np.asarray(_pairwise_distance(_f32([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])))
    np.testing.assert_allclose(d[np.triu_indices(3, 1)], [5.0, 10.0, 5.0], rtol=1e-6)
    np.testing.assert_array_equal(np.diag(d), np.inf)
    np.testing.assert_array_equal(d, d.T)


def test_pairwise_distance_vs_scipy() -> None:
    """Against scipy.spatial.distance.cdist on random positions (off-diagonal)."""
    from scipy.spatial.distance import cdist

    pos = np.random.default_rng(3).uniform(0, 1000, (7, 2))
    d = np.asarray(_pairwise_distance(_f32(pos)))
    ref = cdist(pos, pos)
    off = ~np.eye(7, dtype=bool)
    np.testing.assert_allclose(d[off], ref[off], rtol=1e-5)
