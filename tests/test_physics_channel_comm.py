"""Channel (eqs. (7), (10)) and uplink (eqs. (11)-(14)): steering vectors, Rician fading,
the single-stream precoder, effective channels and the MMSE-SIC SINR."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uav_iscc import scenarios
from uav_iscc.params import EnvParams
from uav_iscc.physics import channel, comm
from uav_iscc.physics.linalg import inverse_quadratic_form

BASE = EnvParams()
SIGMA2 = 10 ** (-9.5)  # -65 dBm in W
P_MU = 0.5  # W
B = 10e6  # Hz


def _c64(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.complex64)


# The code under test compiled once per shape (eagerly, every op would compile on its own).
_steering = jax.jit(channel.steering_vector, static_argnums=1)
_path_gain = jax.jit(channel.path_gain, static_argnums=1)
_geometry = jax.jit(channel.mu_uav_geometry, static_argnums=2)
_los = jax.jit(channel.los_component, static_argnums=(2, 3))
_rician = jax.jit(channel.rician_channel, static_argnums=3)
_dominant = jax.jit(comm.dominant_right_singular_vector, static_argnums=2)
_iqf = jax.jit(inverse_quadratic_form)
_shannon = jax.jit(comm.shannon_rate, static_argnums=1)


def _steer_np(u: float, n: int) -> np.ndarray:
    """Eq. (10) written out: [1, e^{j pi u}, ..., e^{j pi u (n-1)}] (spacing lambda/2)."""
    return np.exp(1j * np.pi * u * np.arange(n))


# --------------------------------------------------------------------------- eq. (10)


def test_steering_vector_eq10_hand_values() -> None:
    """Eq. (10): phase of antenna n is pi * n * u. u = 0.5 -> e^{j pi n/2} = [1, j, -1, -j];
    u = 1 (endfire) -> [1, -1, 1, -1]; u = 0 (broadside) -> all ones; u = -0.5 -> [1, -j, -1, j]."""
    a = np.asarray(_steering(np.array([0.5, 1.0, 0.0, -0.5], np.float32), 4))
    expected = np.array(
        [[1, 1j, -1, -1j], [1, -1, 1, -1], [1, 1, 1, 1], [1, -1j, -1, 1j]], dtype=complex
    )
    np.testing.assert_allclose(a, expected, atol=1e-6)


def test_steering_vector_eq10_general_u() -> None:
    """Eq. (10) for arbitrary u and a batch [2, 3]: phases pi n u, unit modulus, ||a||^2 = n."""
    u = np.array([[0.1, -0.3, 0.77], [0.0, 0.999, -1.0]])
    a = np.asarray(_steering(np.asarray(u, np.float32), 5))
    np.testing.assert_allclose(a, np.exp(1j * np.pi * u[..., None] * np.arange(5)), atol=2e-6)
    np.testing.assert_allclose(np.sum(np.abs(a) ** 2, -1), 5.0, rtol=1e-6)


def test_path_gain_eq7() -> None:
    """Eq. (7) large-scale factor rho/d^2, rho = 1e-3: d = 200 m -> 1e-3/4e4 = 2.5e-8;
    d^2 = 2.9e5 -> 3.4483e-9; d < 1 m is clamped to the 1 m reference -> rho = 1e-3."""
    d2 = np.array([4e4, 2.9e5, 0.25, 1.0], np.float32)
    np.testing.assert_allclose(
        np.asarray(_path_gain(d2, BASE)), [2.5e-8, 1e-3 / 2.9e5, 1e-3, 1e-3], rtol=1e-6
    )


def test_mu_uav_geometry_hand() -> None:
    """d^2 = ||q_m - w_k||^2 + H^2 (text after eq. (7)). MU (100, 200), UAV (400, 600):
    dx = 300, dy = 400, H = 200 -> d^2 = 9e4 + 1.6e5 + 4e4 = 2.9e5, d = 538.516;
    direction cosine along x seen at the MU: 300/538.516 = 0.557086; at the UAV: -0.557086."""
    d2, u_uav, u_mu = _geometry(
        np.array([[100.0, 200.0]], np.float32), np.array([[400.0, 600.0]], np.float32), BASE
    )
    np.testing.assert_allclose(np.asarray(d2), [[2.9e5]], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(u_mu), [[0.557086]], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(u_uav), [[-0.557086]], rtol=1e-5)


def test_los_component_is_outer_product() -> None:
    """H_bar = a_R(u_R) a_T(u_T)^H: entry (r, t) = e^{j pi (r u_R - t u_T)}, rank one."""
    h = np.asarray(_los(np.float32(0.3), np.float32(-0.6), 4, 3))
    r, t = np.meshgrid(np.arange(4), np.arange(3), indexing="ij")
    np.testing.assert_allclose(h, np.exp(1j * np.pi * (r * 0.3 - t * (-0.6))), atol=2e-6)
    s = np.linalg.svd(h, compute_uv=False)
    assert s[0] == pytest.approx(math.sqrt(12), rel=1e-5)  # ||a_R|| ||a_T|| = 2 sqrt(3)
    assert s[1] < 1e-5


# --------------------------------------------------------------------------- eq. (7) fading

MU_POS = np.array([[100.0, 200.0], [800.0, 650.0]], np.float32)
UAV_POS = np.array([[400.0, 600.0], [300.0, 100.0]], np.float32)


def _geometry_np(mu_pos: np.ndarray, uav_pos: np.ndarray, h: float) -> tuple[np.ndarray, ...]:
    dxy = np.asarray(uav_pos, float)[None] - np.asarray(mu_pos, float)[:, None]
    d2 = np.sum(dxy**2, -1) + h**2
    u_mu = dxy[..., 0] / np.sqrt(d2)
    return d2, -u_mu, u_mu


def test_rician_channel_los_limit_eq7() -> None:
    """Eq. (7) with epsilon -> inf: H -> sqrt(rho/d^2) a_R(u_UAV) a_T(u_MU)^H, the LOS term
    built from the geometry (model notes item 5)."""
    p = BASE.replace(num_uavs=2, num_mus=2, rician_k=1e10)
    H = np.asarray(_rician(jax.random.PRNGKey(0), MU_POS, UAV_POS, p))
    d2, u_uav, u_mu = _geometry_np(np.asarray(MU_POS), np.asarray(UAV_POS), 200.0)
    for k in range(2):
        for m in range(2):
            amp = math.sqrt(1e-3 / d2[k, m])
            expected = amp * np.outer(_steer_np(u_uav[k, m], 4), np.conj(_steer_np(u_mu[k, m], 4)))
            np.testing.assert_allclose(H[k, m], expected, atol=1e-3 * amp)


@pytest.fixture(scope="module")
def rician_draws() -> dict[float, np.ndarray]:
    """4000 independent draws of the 2 x 2 x 4 x 4 channel for epsilon = 1e-8 and 10."""
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)
    out = {}
    for eps in (1e-8, 10.0):
        p = BASE.replace(num_uavs=2, num_mus=2, rician_k=eps)
        draw = jax.jit(jax.vmap(lambda k, p=p: channel.rician_channel(k, MU_POS, UAV_POS, p)))
        out[eps] = np.asarray(draw(keys)).astype(np.complex128)
    return out


def test_rician_nlos_second_moment_eq7(rician_draws: dict[float, np.ndarray]) -> None:
    """Eq. (7) NLOS limit (epsilon -> 0): H = sqrt(rho/d^2) H_tilde, H_tilde ~ CN(0, I), so
    E[H_ij] = 0, E|H_ij|^2 = rho/d^2 and distinct entries are uncorrelated.
    4000 draws x 16 entries: relative std of the mean power ~ 1/sqrt(64000) = 0.4%."""
    H = rician_draws[1e-8]
    d2, _, _ = _geometry_np(np.asarray(MU_POS), np.asarray(UAV_POS), 200.0)
    gain = 1e-3 / d2  # [K, M]
    Hn = H / np.sqrt(gain)[None, :, :, None, None]  # unit-variance entries
    np.testing.assert_allclose(np.mean(np.abs(Hn) ** 2, axis=(0, 3, 4)), 1.0, rtol=0.03)
    assert np.max(np.abs(np.mean(Hn, axis=0))) < 0.06  # 4 sigma of a 4000-sample mean (0.016)
    vec = Hn.reshape(4000, 4, 16)
    cov = np.einsum("npi,npj->pij", vec, np.conj(vec)) / 4000
    off = cov - np.einsum("pii->pi", cov)[:, :, None] * np.eye(16)
    assert np.max(np.abs(off)) < 0.08  # off-diagonals ~ 1/sqrt(4000) = 0.016 each


def test_rician_moments_default_k_eq7(rician_draws: dict[float, np.ndarray]) -> None:
    """Eq. (7), epsilon = 10: E[H] = sqrt(rho/d^2) sqrt(10/11) H_bar, the fluctuation has
    variance (rho/d^2)/11 per entry, and (|H_bar_ij| = 1) E|H_ij|^2 = rho/d^2."""
    H = rician_draws[10.0]
    d2, u_uav, u_mu = _geometry_np(np.asarray(MU_POS), np.asarray(UAV_POS), 200.0)
    for k in range(2):
        for m in range(2):
            amp = math.sqrt(1e-3 / d2[k, m])
            hb = np.outer(_steer_np(u_uav[k, m], 4), np.conj(_steer_np(u_mu[k, m], 4)))
            x = H[:, k, m] / amp
            assert np.mean(np.abs(x) ** 2) == pytest.approx(1.0, rel=0.01)
            np.testing.assert_allclose(np.mean(x, 0), math.sqrt(10 / 11) * hb, atol=0.03)
            var = np.mean(np.abs(x - math.sqrt(10 / 11) * hb) ** 2)
            assert var == pytest.approx(1 / 11, rel=0.03)


# --------------------------------------------------------------------------- precoder


def _random_geometry(seed: int, k: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (
        np.asarray(rng.uniform(0, 1000, (k, 2)), np.float32),
        np.asarray(rng.uniform(0, 1000, (m, 2)), np.float32),
    )


@pytest.fixture(scope="module")
def precoder_case() -> tuple[np.ndarray, jax.Array, jax.Array]:
    """640 Rician channel matrices (eq. (7), epsilon = 10) and their LOS start vectors."""
    p = BASE.replace(num_uavs=4, num_mus=8)
    mu_pos, uav_pos = _random_geometry(3, 8, 4)

    @jax.jit
    def draw(key: jax.Array) -> tuple[jax.Array, jax.Array]:
        keys = jax.random.split(key, 20)
        H = jax.vmap(lambda k: channel.rician_channel(k, mu_pos, uav_pos, p))(keys)
        _, _, u_mu = channel.mu_uav_geometry(mu_pos, uav_pos, p)
        v0 = jnp.broadcast_to(channel.steering_vector(u_mu, 4), (20, 8, 4, 4))
        return H.reshape(-1, 4, 4), v0.reshape(-1, 4)

    H, v0 = draw(jax.random.PRNGKey(2))
    return np.asarray(H), H, v0


def test_dominant_singular_vector_gain_vs_svd(precoder_case) -> None:
    """Model notes item 4: v = argmax ||H v|| over unit v. With the default 4 power iterations
    from the LOS start, ||H v||^2 >= 0.99 sigma_max^2 (numpy SVD) on every Rician draw, and
    never exceeds sigma_max^2 (v is a unit vector)."""
    H_np, H, v0 = precoder_case
    v = np.asarray(_dominant(H, v0, BASE.power_iterations))
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), 1.0, rtol=1e-5)
    gain = np.sum(np.abs(np.einsum("bij,bj->bi", H_np, v)) ** 2, -1)
    smax2 = np.linalg.svd(H_np, compute_uv=False)[:, 0] ** 2
    assert np.all(gain >= 0.99 * smax2)
    assert np.all(gain <= smax2 * (1 + 1e-4))


def test_dominant_singular_vector_converges_to_svd(precoder_case) -> None:
    """With many iterations v is numpy's first right singular vector up to a phase."""
    H_np, H, v0 = precoder_case
    v = np.asarray(_dominant(H, v0, 40))
    v_svd = np.conj(np.linalg.svd(H_np)[2][:, 0, :])  # rows of V^H -> first column of V
    align = np.abs(np.sum(np.conj(v_svd) * v, -1))
    assert np.min(align) > 0.999


# --------------------------------------------------------------------------- effective channels


@pytest.mark.parametrize("eps", [10.0, 1.0])
def test_effective_channels_match_full_channel_in_distribution(eps: float) -> None:
    """g_ij = H_ij v_i (eqs. (7), (11)): the cheap draw of `effective_channels` has the same
    first and second moments as drawing the full channel with `channel.rician_channel` and
    multiplying by the precoder v_i of the serving pair. Compared: E||g_ij||^2 for every
    pair (serving and non-serving) and E[g_ij g_ij^H], E[g_ij] for the non-serving ones,
    over 8000 keys each (normalised by rho/d^2; at this size the largest of the 9 power
    errors is ~1.5%, of the covariance entries ~0.04)."""
    K, M, N = 3, 3, 8000
    p = BASE.replace(num_uavs=M, num_mus=K, rician_k=eps)
    mu_pos = np.array([[100.0, 100.0], [900.0, 500.0], [500.0, 900.0]], np.float32)
    uav_pos = np.array([[150.0, 400.0], [700.0, 700.0], [400.0, 200.0]], np.float32)
    serving = np.array([0, 1, 2], np.int32)
    idx = np.arange(K)

    def reference(key: jax.Array) -> jax.Array:
        H = channel.rician_channel(key, mu_pos, uav_pos, p)  # [K, M, WR, WT]
        _, _, u_mu = channel.mu_uav_geometry(mu_pos, uav_pos, p)
        v0 = channel.steering_vector(u_mu[idx, serving], p.mu_antennas)
        v = comm.dominant_right_singular_vector(H[idx, serving], v0, p.power_iterations)
        return jnp.einsum("kmrt,kt->kmr", H, v)

    @jax.jit
    def draws() -> tuple[jax.Array, jax.Array]:
        keys = jax.random.split(jax.random.PRNGKey(5), 2 * N)
        cheap = jax.vmap(lambda k: comm.effective_channels(k, mu_pos, uav_pos, serving, p))
        return cheap(keys[:N]), jax.vmap(reference)(keys[N:])

    g_fast, g_ref = (np.asarray(g).astype(np.complex128) for g in draws())
    d2, _, _ = _geometry_np(np.asarray(mu_pos), np.asarray(uav_pos), 200.0)
    norm = np.sqrt(1e-3 / d2)[None, :, :, None]
    g_fast, g_ref = g_fast / norm, g_ref / norm

    pow_fast = np.mean(np.sum(np.abs(g_fast) ** 2, -1), 0)  # [K, M]
    pow_ref = np.mean(np.sum(np.abs(g_ref) ** 2, -1), 0)
    np.testing.assert_allclose(pow_fast, pow_ref, rtol=0.05)
    # serving pairs carry the beamforming gain sigma_max^2 (> W_R = 4 on average for LOS-rich H)
    assert np.all(np.diag(pow_fast) > 4.0)
    for k in range(K):
        for m in range(M):
            if m == int(serving[k]):
                continue
            cov_f = np.einsum("nr,ns->rs", g_fast[:, k, m], np.conj(g_fast[:, k, m])) / N
            cov_r = np.einsum("nr,ns->rs", g_ref[:, k, m], np.conj(g_ref[:, k, m])) / N
            np.testing.assert_allclose(cov_f, cov_r, atol=0.08)
            np.testing.assert_allclose(
                np.mean(g_fast[:, k, m], 0), np.mean(g_ref[:, k, m], 0), atol=0.07
            )


def test_effective_channels_los_limit_by_hand() -> None:
    """LOS limit of eq. (7): H = amp a_R a_T^H, so v_i = a_T(u_i,s)/2 (W_T = 4; the power
    iteration from the LOS start only rescales it by a positive number, so no phase) and
    g_ij = amp_ij a_R(u_UAV,ij) (a_T(u_MU,ij)^H a_T(u_MU,is))/2; for the serving pair
    a_T^H a_T = 4, so g_is = 2 amp_is a_R(u_UAV,is)."""
    p = BASE.replace(num_uavs=2, num_mus=2, rician_k=1e10)
    serving = np.array([1, 0], np.int32)
    g = np.asarray(
        jax.jit(comm.effective_channels)(jax.random.PRNGKey(7), MU_POS, UAV_POS, serving, p)
    )
    d2, u_uav, u_mu = _geometry_np(np.asarray(MU_POS), np.asarray(UAV_POS), 200.0)
    for k in range(2):
        s = int(serving[k])
        v = _steer_np(u_mu[k, s], 4) / 2
        for m in range(2):
            amp = math.sqrt(1e-3 / d2[k, m])
            expected = amp * _steer_np(u_uav[k, m], 4) * np.vdot(_steer_np(u_mu[k, m], 4), v)
            np.testing.assert_allclose(g[k, m], expected, atol=1e-3 * amp)
        np.testing.assert_allclose(
            np.linalg.norm(g[k, s]), 2 * math.sqrt(1e-3 / d2[k, s]) * 2, rtol=1e-3
        )  # ||g_is|| = 2 amp ||a_R|| = 4 amp


# --------------------------------------------------------------------------- linear algebra


@pytest.mark.parametrize("w", [1, 2, 3, 4])
def test_inverse_quadratic_form_vs_numpy(w: int) -> None:
    """g^H N^{-1} g (the MMSE SINR kernel of eqs. (12)-(13)) against numpy's solve on random
    Hermitian positive-definite N = A A^H + 0.3 I, at unit scale and at the 1e-10 W scale."""
    rng = np.random.default_rng(w)
    A = rng.normal(size=(64, w, w)) + 1j * rng.normal(size=(64, w, w))
    N = A @ np.conj(np.swapaxes(A, -1, -2)) + 0.3 * np.eye(w)
    g = rng.normal(size=(64, w)) + 1j * rng.normal(size=(64, w))
    ref = np.real(np.einsum("bi,bi->b", np.conj(g), np.linalg.solve(N, g[..., None])[..., 0]))
    for scale in (1.0, 1e-10):
        got = np.asarray(_iqf(_c64(N * scale), _c64(g * math.sqrt(scale))))
        np.testing.assert_allclose(got, ref, rtol=2e-4)


# ------------------------------------------------------------------ MMSE-SIC, eqs. (12)-(14)


_SIC = jax.jit(comm.sic_sinr)  # one compile per shape instead of op-by-op dispatch


def _sic_params(m: int, k: int, w: int) -> EnvParams:
    return BASE.replace(num_uavs=m, num_mus=k, uav_antennas=w, mu_antennas=w)


def _sinr(
    g: np.ndarray,
    serving: list[int],
    active: list[bool],
    p: EnvParams,
    extra: np.ndarray | None = None,
) -> np.ndarray:
    m, w = g.shape[1], g.shape[2]
    cov = np.zeros((m, w, w)) if extra is None else extra
    out = _SIC(_c64(g), np.array(serving, np.int32), np.array(active), p, _c64(cov))
    return np.asarray(out, dtype=np.float64)


def _mmse(g: np.ndarray, interferers: list[np.ndarray], extra: np.ndarray | None = None) -> float:
    """P g^H (sigma^2 I + extra + sum_i P g_i g_i^H)^{-1} g, in float64 (independent reference)."""
    w = g.shape[0]
    N = SIGMA2 * np.eye(w, dtype=complex) + (0 if extra is None else extra)
    for gi in interferers:
        N = N + P_MU * np.outer(gi, np.conj(gi))
    return float(P_MU * np.real(np.vdot(g, np.linalg.solve(N, g))))


def _cn(rng: np.random.Generator, *shape: int) -> np.ndarray:
    return (rng.normal(size=shape) + 1j * rng.normal(size=shape)) / math.sqrt(2)


def test_sic_siso_rate_eq14() -> None:
    """(a) One UAV, one MU, W_R = W_T = 1, no interference: SINR = P |g|^2 / sigma^2 and
    eq. (14) R = B log2(1 + SINR). |g|^2 = 1e-9: SINR = 0.5e-9 / 3.16228e-10 = 1.581139,
    R = 1e7 log2(2.581139) = 1.36797e7 bit/s."""
    p = _sic_params(1, 1, 1)
    g = np.full((1, 1, 1), math.sqrt(1e-9) * np.exp(0.7j))
    sinr = _sinr(g, [0], [True], p)
    assert sinr[0] == pytest.approx(0.5e-9 / SIGMA2, rel=1e-5)
    rate = float(_shannon(np.asarray(sinr, np.float32), p)[0])
    assert rate == pytest.approx(B * math.log2(1 + 0.5e-9 / SIGMA2), rel=1e-5)
    assert rate == pytest.approx(1.36797e7, rel=1e-4)


def _one_uav_channels(seed: int, k: int, w: int, scales: list[float]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # |g|^2 ~ w * 1e-10 * scale^2: per-stream SNR P |g|^2/sigma^2 ~ 0.6 scale^2
    g = 1e-5 * _cn(rng, k, 1, w) * np.asarray(scales)[:, None, None]
    return g


def test_sic_sum_rate_is_log_det_eq14() -> None:
    """(b) Chain rule of MMSE-SIC: at one UAV with no other interference, sum_k B log2(1 + SINR_k)
    = B log2 det(I + sum_k P g_k g_k^H / sigma^2), whatever the decoding order."""
    K, W = 4, 4
    p = _sic_params(1, K, W)
    g = _one_uav_channels(11, K, W, [1.0, 2.0, 0.7, 1.5])
    sinr = _sinr(g, [0] * K, [True] * K, p)
    rate = np.asarray(_shannon(np.asarray(sinr, np.float32), p), dtype=np.float64)
    S = np.eye(W) + sum(P_MU * np.outer(g[k, 0], np.conj(g[k, 0])) for k in range(K)) / SIGMA2
    logdet = B * np.log2(np.real(np.linalg.det(S)))
    assert np.sum(rate) == pytest.approx(logdet, rel=1e-4)
    # order invariance: relabelling the MUs permutes the SINRs and keeps the sum
    perm = [2, 0, 3, 1]
    sinr_p = _sinr(g[perm], [0] * K, [True] * K, p)
    np.testing.assert_allclose(sinr_p, sinr[perm], rtol=1e-4)


def test_sic_sum_rate_with_tied_strengths() -> None:
    """(b) with two MUs of equal ||g||: whichever is decoded first, the sum rate is still
    B log2 det(I + sum P g g^H / sigma^2), and exactly one of them is interference-free."""
    p = _sic_params(1, 2, 4)
    rng = np.random.default_rng(4)
    g1 = 1e-5 * _cn(rng, 4)
    g2 = 1e-5 * _cn(rng, 4)
    g2 = g2 * np.linalg.norm(g1) / np.linalg.norm(g2)
    g = np.stack([g1, g2])[:, None, :]
    sinr = _sinr(g, [0, 0], [True, True], p)
    S = np.eye(4) + P_MU * (np.outer(g1, g1.conj()) + np.outer(g2, g2.conj())) / SIGMA2
    assert np.sum(np.log2(1 + sinr)) == pytest.approx(np.log2(np.linalg.det(S).real), rel=1e-4)
    free = P_MU * np.linalg.norm(g1) ** 2 / SIGMA2
    assert np.sum(np.isclose(sinr, free, rtol=1e-4)) == 1


def test_sic_decoding_order_strongest_first() -> None:
    """(c) Model notes item 6: strongest MU decoded first, sees every other same-UAV MU as
    interference; the weakest, decoded last, sees only noise: SINR = P ||g||^2 / sigma^2;
    the middle one sees only the weakest."""
    K, W = 3, 4
    p = _sic_params(1, K, W)
    g = _one_uav_channels(12, K, W, [1.0, 3.0, 0.5])  # strengths: MU1 > MU0 > MU2
    norms = np.linalg.norm(g[:, 0], axis=-1)
    assert norms[1] > norms[0] > norms[2]
    sinr = _sinr(g, [0] * K, [True] * K, p)
    assert sinr[2] == pytest.approx(P_MU * norms[2] ** 2 / SIGMA2, rel=1e-4)
    assert sinr[0] == pytest.approx(_mmse(g[0, 0], [g[2, 0]]), rel=1e-4)
    assert sinr[1] == pytest.approx(_mmse(g[1, 0], [g[0, 0], g[2, 0]]), rel=1e-4)
    # the strongest stream is genuinely interfered: below its interference-free SINR
    assert sinr[1] < 0.99 * P_MU * norms[1] ** 2 / SIGMA2


def test_sic_inactive_mus_get_zero_and_do_not_interfere() -> None:
    """(d) An inactive (non-offloading) MU has SINR 0 and is absent from everyone's N, even
    when its channel is the strongest."""
    K, W = 3, 4
    p = _sic_params(1, K, W)
    g = _one_uav_channels(13, K, W, [1.0, 5.0, 0.6])
    sinr = _sinr(g, [0] * K, [True, False, True], p)
    assert sinr[1] == 0.0
    # remaining: MU0 stronger than MU2 -> MU0 sees MU2; MU2 interference-free
    assert sinr[0] == pytest.approx(_mmse(g[0, 0], [g[2, 0]]), rel=1e-4)
    assert sinr[2] == pytest.approx(P_MU * np.linalg.norm(g[2, 0]) ** 2 / SIGMA2, rel=1e-4)
    # identical to a network in which MU1 does not exist
    sinr2 = _sinr(g[[0, 2]], [0, 0], [True, True], _sic_params(1, 2, W))
    np.testing.assert_allclose(sinr[[0, 2]], sinr2, rtol=1e-5)


@pytest.mark.parametrize("other_scale", [0.3, 3.0])
def test_sic_other_uav_mus_interfere(other_scale: float) -> None:
    """(e) Every active MU of another UAV interferes (weaker or stronger): with MU0 -> UAV0 and
    MU1 -> UAV1, SINR_0 = P g_00^H (sigma^2 I + P g_10 g_10^H)^{-1} g_00, where g_10 is MU1's
    signal at UAV0, and symmetrically for MU1."""
    rng = np.random.default_rng(14)
    p = _sic_params(2, 2, 4)
    g = 1e-5 * _cn(rng, 2, 2, 4)
    g[1] *= other_scale
    sinr = _sinr(g, [0, 1], [True, True], p)
    assert sinr[0] == pytest.approx(_mmse(g[0, 0], [g[1, 0]]), rel=1e-4)
    assert sinr[1] == pytest.approx(_mmse(g[1, 1], [g[0, 1]]), rel=1e-4)
    for k in range(2):
        assert sinr[k] < 0.999 * P_MU * np.linalg.norm(g[k, k]) ** 2 / SIGMA2
    # switching MU1 off removes the interference at UAV0
    sinr_off = _sinr(g, [0, 1], [True, False], p)
    assert sinr_off[0] == pytest.approx(P_MU * np.linalg.norm(g[0, 0]) ** 2 / SIGMA2, rel=1e-4)


def test_sic_radar_covariance_adds_to_n() -> None:
    """Eq. (13) radar term: extra_cov[m] is added to N at the serving UAV only:
    SINR = P g^H (sigma^2 I + R_m)^{-1} g; the other UAV's R does not matter."""
    rng = np.random.default_rng(15)
    p = _sic_params(2, 1, 4)
    g = 1e-5 * _cn(rng, 1, 2, 4)
    e0 = 2e-5 * _cn(rng, 4)
    e1 = 3e-5 * _cn(rng, 4)
    extra = np.stack([np.outer(e0, e0.conj()), np.outer(e1, e1.conj())])
    sinr = _sinr(g, [0], [True], p, extra)
    assert sinr[0] == pytest.approx(_mmse(g[0, 0], [], extra[0]), rel=1e-4)
    sinr_b = _sinr(g, [1], [True], p, extra)
    assert sinr_b[0] == pytest.approx(_mmse(g[0, 1], [], extra[1]), rel=1e-4)


# ------------------------------------------------- MMSE-SIC in the `default` regime, vs float64


def _sic_reference(
    g: np.ndarray,
    serving: np.ndarray,
    active: np.ndarray,
    extra: np.ndarray,
    power: float,
    noise: float,
) -> np.ndarray:
    """Eqs. (12)-(13) with MMSE-SIC, one MU at a time in float64, straight from the model.

    UAV m decodes its active MUs strongest ||g_{k,m}||^2 first (ties: lower index first).
    MU k (served by m) sees: the active MUs of m decoded after it, every active MU of the
    other UAVs through its channel g_{i,m} to UAV m, the radar covariance extra[m] and
    noise * I. SINR_k = P g^H N^{-1} g (at most P ||g||^2 / noise); 0 if k is inactive.
    """
    K, _, W = g.shape
    strength = [float(np.vdot(g[k, serving[k]], g[k, serving[k]]).real) for k in range(K)]
    out = np.zeros(K)
    for k in range(K):
        if not active[k]:
            continue
        m = serving[k]
        N = noise * np.eye(W, dtype=complex) + extra[m]
        for i in range(K):
            if i == k or not active[i]:
                continue
            decoded_later = strength[i] < strength[k] or (strength[i] == strength[k] and i > k)
            if serving[i] != m or decoded_later:
                N = N + power * np.outer(g[i, m], np.conj(g[i, m]))
        own = g[k, m]
        sinr = power * float(np.vdot(own, np.linalg.solve(N, own)).real)
        out[k] = min(sinr, power * strength[k] / noise)
    return out


def _default_regime_case(seed: int, M: int, K: int, W: int = 4) -> dict[str, np.ndarray]:
    """Random inputs like the `default` scenario's: g_{k,m} ~ CN(0, (rho/d^2) I) with d drawn
    in [200, 700] m per pair (mean SNR P ||g||^2 / sigma^2 = 0.5 * 4 rho/d^2 / sigma^2 from
    158 at 200 m to 13 at 700 m),
    every UAV serving >= 2 active MUs, >= 1 inactive MU, and a Hermitian PSD radar covariance
    per UAV of random rank 1..W, 0 to 30 dB above the noise. MUs 0 and 1 share UAV 0 and an
    identical channel to it (an exact strength tie, decoded in index order).
    Inputs are rounded to complex64 so that the reference sees exactly what the code sees."""
    rng = np.random.default_rng(1000 * M + seed)
    d2 = rng.uniform(200.0, 700.0, (K, M)) ** 2
    g = _cn(rng, K, M, W) * np.sqrt(1e-3 / d2)[..., None]
    # MUs 0, 1 on UAV 0; the others spread evenly, so every UAV has >= 2 MUs (K >= 2M + 2).
    serving = np.concatenate([[0, 0], rng.permutation(np.arange(K - 2) % M)])
    g[1, 0] = g[0, 0]
    active = rng.uniform(size=K) < 0.7
    active[[0, 1]] = True
    for m in range(M):  # re-activate until each UAV decodes >= 2 streams
        members = np.flatnonzero(serving == m)
        while active[members].sum() < 2:
            active[rng.choice(members[~active[members]])] = True
    if active.all():  # UAV 0 keeps MUs 0 and 1
        active[rng.choice(np.flatnonzero(serving == 0)[2:])] = False
    assert np.all(np.bincount(serving[active], minlength=M) >= 2) and not active.all()
    extra = np.zeros((M, W, W), dtype=complex)
    for m in range(M):
        A = _cn(rng, W, int(rng.integers(1, W + 1)))
        R = A @ np.conj(A.T)
        extra[m] = SIGMA2 * 10 ** rng.uniform(0.0, 3.0) * W * R / np.trace(R).real
    g = np.asarray(_c64(g)).astype(complex)
    extra = np.asarray(_c64(extra)).astype(complex)
    extra = 0.5 * (extra + np.conj(np.swapaxes(extra, -1, -2)))  # exactly Hermitian
    return {"g": g, "serving": serving, "active": active, "extra": extra}


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("M", "K"), [(3, 8), (4, 10), (5, 12)])
def test_sic_sinr_vs_float64_reference_default_regime(M: int, K: int, seed: int) -> None:
    """`comm.sic_sinr` against the per-MU float64 MMSE-SIC of `_sic_reference` in the
    `default` scenario's regime (M = 3-5, K = 8-12, W_R = 4, radar interference 0-30 dB
    above the noise): every SINR within 1e-4 (measured <= 2.2e-6 over the 9 cases).
    Inactive MUs get exactly 0; the tied pair is decoded in index order (MU 0 sees MU 1,
    MU 1 does not see MU 0, so SINR_0 < SINR_1); and interference matters: most active
    SINRs are below half their interference-free value."""
    p = scenarios.get("default", num_uavs=M, num_mus=K)
    assert (p.uav_antennas, p.noise_w, p.mu_power_w) == (4, pytest.approx(SIGMA2), P_MU)
    c = _default_regime_case(seed, M, K)
    got = np.asarray(
        _SIC(
            _c64(c["g"]),
            np.asarray(c["serving"], np.int32),
            np.asarray(c["active"]),
            p,
            _c64(c["extra"]),
        ),
        np.float64,
    )
    ref = _sic_reference(c["g"], c["serving"], c["active"], c["extra"], P_MU, SIGMA2)
    np.testing.assert_allclose(got, ref, rtol=1e-4)
    inactive = ~c["active"]
    assert inactive.any() and np.all(got[inactive] == 0.0)
    assert np.all(ref[c["active"]] > 0)
    assert ref[0] < 0.99 * ref[1]  # the tie: MU 0 decoded first, interfered by MU 1
    own = c["g"][np.arange(K), c["serving"]]
    free = P_MU * np.sum(np.abs(own) ** 2, -1) / SIGMA2
    assert np.mean(ref[c["active"]] < 0.5 * free[c["active"]]) > 0.5


# Radar interference > ~60 dB above the noise (another UAV's radar a few metres away, as the
# env produces when UAVs close in to d_min = 3 m): extra_cov = s 1 1^H with s a power of two,
# exactly representable in float32 and exactly rank one, so the float64 reference
# P g^H (sigma^2 I + s 1 1^H)^{-1} g is the exact answer for these inputs.
_STRONG_SEEDS = [0, 1, 2]
S_71DB = 2.0**-10  # 10 log10(4 s / sigma^2) = 70.9 dB
S_83DB = 2.0**-6  # 82.9 dB


def _strong_case(seed: int, s: float) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """(g, extra_cov, float32 SINR, float64 reference, interference-free P ||g||^2 / sigma^2)."""
    rng = np.random.default_rng(seed)
    g = np.asarray(_c64(1e-5 * _cn(rng, 1, 1, 4))).astype(complex)
    extra = np.full((1, 4, 4), s, dtype=complex)
    sinr = _sinr(g, [0], [True], _sic_params(1, 1, 4), extra)[0]
    ref = _mmse(g[0, 0], [], extra[0])
    free = P_MU * np.linalg.norm(g[0, 0]) ** 2 / SIGMA2
    return g, extra, float(sinr), ref, float(free)


@pytest.mark.parametrize("seed", _STRONG_SEEDS)
def test_sic_strong_radar_interference_clamp_and_finite(seed: int) -> None:
    """Invariants of eq. (13) under radar interference the float32 solve cannot resolve:
    every SINR finite and never above the interference-free P ||g||^2 / sigma^2.

    At 71 dB the float32 SINR is 9.5 % below the exact value (measured; docs/model.md, Known
    limitations) but still a real SINR: between 0.85 x the reference and the free value, which
    is itself well above the reference (ref / free = 0.65, 0.88, 0.54 for seeds 0-2).
    At 83 dB the raw float32 quadratic form g^H N^{-1} g loses the noise floor entirely and
    comes out ~1e20 x the free value (or inf); the clamp then returns exactly the free value.
    """
    _, _, sinr, ref, free = _strong_case(seed, S_71DB)
    assert np.isfinite(sinr)
    assert ref < 0.95 * free  # the interference is real: the clamp bound is not the answer
    assert 0.85 * ref <= sinr <= free * (1 + 1e-6)

    g, extra, sinr, ref, free = _strong_case(seed, S_83DB)
    N = SIGMA2 * np.eye(4) + extra[0]
    raw = P_MU * float(_iqf(_c64(N), _c64(g[0, 0])))
    assert raw > 10 * free  # unclamped, float32 is far above the bound (1e20 x, or inf)
    assert np.isfinite(sinr)
    assert sinr == pytest.approx(free, rel=1e-5)  # the clamp is what produced the value
    assert ref < free


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="known limitation (docs/model.md): float32 covariances lose the noise floor when "
    "interference is > ~60 dB above it, i.e. UAVs within ~10 m of each other (9.5 % here)",
)
@pytest.mark.parametrize("seed", _STRONG_SEEDS)
def test_sic_strong_radar_interference_accuracy(seed: int) -> None:
    """The 71 dB case within 1 % of the exact float64 value (fails: -9.5 % on every seed)."""
    _, _, sinr, ref, _ = _strong_case(seed, S_71DB)
    assert sinr == pytest.approx(ref, rel=1e-2)
