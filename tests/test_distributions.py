"""Action distributions (agents/distributions.py) against scipy and numpy references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from uav_iscc.agents import special
from uav_iscc.agents.distributions import (
    EPS,
    Beta,
    Categorical,
    Gaussian,
    Levels,
    ZeroInflated,
    from_box,
    to_box,
)

# A grid of shape parameters in the unimodal regime alpha, beta >= 1 (Sec. III-C).
SHAPES = np.array([1.0, 1.3, 2.0, 5.0, 20.0])
XS = np.array([1e-4, 0.01, 0.2, 0.5, 0.77, 0.99, 1 - 1e-4])


def _grid():
    a, b, x = np.meshgrid(SHAPES, SHAPES, XS, indexing="ij")
    return a.ravel(), b.ravel(), x.ravel()


# ----------------------------------------------------------------------------- Beta


def test_trigamma_matches_scipy_from_1e_3_to_1e4():
    from scipy.special import polygamma

    x = np.logspace(-3, 4, 500)
    got = np.asarray(jax.jit(special.trigamma)(x.astype(np.float32)))
    np.testing.assert_allclose(got, polygamma(1, x), rtol=2e-6)


def test_beta_gradients_match_the_closed_form():
    """d/da of the entropy is -(a - 1) psi_1(a) + (a + b - 2) psi_1(a + b) (the digamma
    terms cancel), and d/da log f(x) = log x - psi(a) + psi(a + b); psi_1 from scipy."""
    from scipy.special import digamma, polygamma

    a, b, x = _grid()
    grad_h = jax.vmap(jax.grad(lambda a, b: Beta(a, b).entropy(), argnums=(0, 1)))
    grad_l = jax.vmap(jax.grad(lambda a, b, x: Beta(a, b).log_prob(x)))
    compute = jax.jit(lambda a, b, x: (*grad_h(a, b), grad_l(a, b, x)))
    da, db, dl = jax.device_get(compute(*(v.astype(np.float32) for v in (a, b, x))))
    np.testing.assert_allclose(
        da, -(a - 1) * polygamma(1, a) + (a + b - 2) * polygamma(1, a + b), rtol=1e-4, atol=1e-5
    )
    np.testing.assert_allclose(
        db, -(b - 1) * polygamma(1, b) + (a + b - 2) * polygamma(1, a + b), rtol=1e-4, atol=1e-5
    )
    xc = np.clip(x, EPS, 1 - EPS)
    np.testing.assert_allclose(dl, np.log(xc) - digamma(a) + digamma(a + b), rtol=1e-4, atol=1e-4)


def test_beta_log_prob_matches_scipy():
    a, b, x = _grid()
    log_prob = jax.jit(lambda a, b, x: Beta(a, b).log_prob(x))
    got = np.asarray(log_prob(*(v.astype(np.float32) for v in (a, b, x))))
    want = stats.beta.logpdf(x, a, b)
    # float32: absolute error of a few 1e-5 on values up to ~|30|
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=5e-4)


def test_beta_entropy_matches_scipy():
    a, b = np.meshgrid(SHAPES, SHAPES, indexing="ij")
    a, b = a.ravel(), b.ravel()
    compute = jax.jit(
        lambda a, b: (Beta(a, b).entropy(), Beta(jnp.array(1.0), jnp.array(1.0)).entropy())
    )
    got, uniform = jax.device_get(compute(a.astype(np.float32), b.astype(np.float32)))
    np.testing.assert_allclose(got, stats.beta.entropy(a, b), rtol=1e-4, atol=1e-4)
    # Beta(1, 1) is uniform: the largest entropy on [0, 1], exactly 0.
    assert abs(float(uniform)) < 1e-6


def test_beta_median_is_kermans_approximation_within_its_bound():
    """Beta.median against scipy's exact median over alpha, beta >= 1 (1 to 1000): within
    4 % relative everywhere (Kerman's bound), within 0.2 % once both are >= 5 (the
    concentrated heads of a trained policy), exact at alpha = beta, and between the mode
    and the mean, as a median of a unimodal skewed density is."""
    g = np.array([1.0, 1.3, 2.0, 5.0, 20.0, 100.0, 1000.0])
    a, b = (x.ravel() for x in np.meshgrid(g, g, indexing="ij"))

    @jax.jit
    def compute(a, b):
        d = Beta(a, b)
        return d.median(), d.mode(), d.mean(), Gaussian(jnp.array(0.3), jnp.array(-1.0)).median()

    median, mode, mean, g_median = jax.device_get(
        compute(a.astype(np.float32), b.astype(np.float32))
    )
    got = np.asarray(median, np.float64)
    want = stats.beta.median(a, b)
    rel = np.abs(got - want) / want
    assert rel.max() < 0.04, rel.max()
    both = (a >= 5) & (b >= 5)
    assert rel[both].max() < 2e-3, rel[both].max()
    np.testing.assert_allclose(got[a == b], 0.5, rtol=1e-6)
    lo = np.minimum(mode, mean) - 1e-6
    hi = np.maximum(mode, mean) + 1e-6
    assert np.all((lo <= got) & (got <= hi))
    assert float(g_median) == pytest.approx(0.3)


def test_beta_log_prob_finite_at_bounds_equals_clamped_value():
    @jax.jit
    def log_probs(x):  # [5, 3]: at 0, EPS, 1, 1 - EPS and outside the support
        d = Beta(jnp.array([3.0, 1.0, 7.5]), jnp.array([2.0, 4.0, 1.0]))
        return jnp.stack([d.log_prob(v) for v in x])

    xs = [np.full(3, v, np.float32) for v in (0.0, EPS, 1.0, 1.0 - EPS)]
    lps = np.asarray(log_probs(np.stack([*xs, np.array([-0.5, 1.5, 2.0], np.float32)])))
    for i in range(2):  # x = 0, then x = 1
        lp = lps[2 * i]
        assert np.all(np.isfinite(lp))
        # The bound is evaluated at the clamp (row 2 i + 1), like the samples.
        np.testing.assert_allclose(lp, lps[2 * i + 1], rtol=1e-6)
    # Outside the support the clamp still applies (no NaN from log of a negative number).
    assert np.all(np.isfinite(lps[4]))


def test_beta_extreme_raw_parameters_finite():
    r = np.array([-1e4, -50.0, 0.0, 50.0, 1e4], np.float32)
    # Every sign combination of extreme raw outputs, evaluated at the bounds and inside.
    ra = np.concatenate([r, r, -r])[:, None]
    rb = np.concatenate([r, -r, r])[:, None]
    x = np.array([0.0, 1e-6, 0.5, 1.0], np.float32)

    @jax.jit
    def check(ra, rb):
        d = Beta.from_raw(ra, rb)
        lp = lambda u, v: jnp.sum(Beta.from_raw(u, v).log_prob(x))  # noqa: E731
        return (
            d,
            d.log_prob(x),
            d.entropy(),
            d.sample(jax.random.PRNGKey(0)),
            jax.grad(lp, (0, 1))(ra, rb),
        )

    d, lp, ent, smp, grads = jax.device_get(check(ra, rb))
    assert np.all(np.asarray(d.alpha) >= 1.0) and np.all(np.asarray(d.beta) >= 1.0)
    for name, v in (("log_prob", lp), ("entropy", ent), ("sample", smp), ("grad", grads)):
        assert np.all(np.isfinite(v)), (name, v)


def test_beta_from_raw_above_one_and_softplus():
    raw = np.linspace(-30.0, 30.0, 61, dtype=np.float32)
    d = jax.device_get(jax.jit(lambda raw: Beta.from_raw(raw, -raw))(raw))
    assert np.all(np.asarray(d.alpha) >= 1.0) and np.all(np.asarray(d.beta) >= 1.0)
    # Strictly above 1 where float32 can tell (softplus(-15) ~ 3e-7 > 0).
    mid = np.abs(np.asarray(raw)) <= 15
    assert np.all(np.asarray(d.alpha)[mid] > 1.0) and np.all(np.asarray(d.beta)[mid] > 1.0)
    np.testing.assert_allclose(d.alpha, np.log1p(np.exp(np.asarray(raw, np.float64))) + 1, 1e-5)


def test_beta_samples_in_clamped_support_and_mean():
    a = np.array([1.0, 1.0, 2.0, 5.0, 30.0, 1.2], np.float32)
    b = np.array([1.0, 8.0, 2.0, 1.0, 30.0, 60.0], np.float32)
    n = 40_000
    compute = jax.jit(lambda d, key: (_samples(d, n, key), d.mean()))
    s, d_mean = jax.device_get(compute(Beta(a, b), jax.random.PRNGKey(7)))  # s: [n, 6]
    assert s.min() >= EPS and s.max() <= 1.0 - EPS
    mean = a / (a + b)  # float32, as Beta.mean computes it
    var = a * b / ((a + b) ** 2 * (a + b + 1))
    # 5 standard errors: a false alarm has probability ~1e-6 per component.
    np.testing.assert_array_less(np.abs(s.mean(0) - mean), 5 * np.sqrt(var / n))
    np.testing.assert_allclose(d_mean, mean, rtol=1e-6)
    # Kolmogorov-Smirnov against scipy for one component.
    assert stats.kstest(s[:, 2], stats.beta(2.0, 2.0).cdf).pvalue > 1e-4


def test_beta_mode_by_hand_and_against_scipy():
    """Mode (a - 1)/(a + b - 2): Beta(3, 2) -> 2/3, Beta(1, 8) -> 0, Beta(5, 1) -> 1, the
    uniform Beta(1, 1) -> 0.5 (any point is a mode; the centre is used); it maximises
    scipy's density on a fine grid. With `from_mean` the mode is m = sigmoid(raw_mean) at
    every concentration, while the mean is pulled towards 0.5 when the concentration is
    small (m = 0.95, k = 10: mean 10.5/12 = 0.875)."""
    m = 0.95

    @jax.jit
    def compute(a, b, conc):
        raw_mean = jnp.full(4, np.log(m / (1 - m)))
        raw_conc = jnp.log(jnp.expm1(conc))  # k = softplus
        d = Beta.from_mean(raw_mean, raw_conc)
        g = Gaussian(jnp.array(0.3), jnp.array(-1.0))
        return Beta(a, b).mode(), d.mode(), d.mean(), g.mode()

    a = np.array([3.0, 1.0, 5.0, 1.0, 2.5], np.float32)
    b = np.array([2.0, 8.0, 1.0, 1.0, 7.0], np.float32)
    conc = np.array([0.5, 10.0, 40.0, 80.0], np.float32)
    mode, d_mode, d_mean, g_mode = jax.device_get(compute(a, b, conc))
    np.testing.assert_allclose(mode[:4], [2 / 3, 0.0, 1.0, 0.5], atol=1e-6)
    grid = np.linspace(1e-4, 1 - 1e-4, 200_001)
    assert abs(grid[np.argmax(stats.beta(2.5, 7.0).pdf(grid))] - mode[4]) < 1e-4
    np.testing.assert_allclose(d_mode, m, rtol=1e-5)
    np.testing.assert_allclose(d_mean[1], 10.5 / 12.0, rtol=1e-5)
    assert float(g_mode) == pytest.approx(0.3)


def _samples(d: Beta, n: int, key):
    """n independent draws of every component: [n, *shape]. Traceable: call it under jit."""
    shape = (n, *jnp.shape(d.alpha))
    big = Beta(jnp.broadcast_to(d.alpha, shape), jnp.broadcast_to(d.beta, shape))
    return big.sample(key)


def test_beta_concentration_floor_by_hand_and_its_gradient():
    """`Beta.from_mean(raw_mean, raw_conc, min_conc)`: k = min_conc + softplus(raw_conc), so
    with raw_conc -> -inf and m = sigmoid(0) = 0.5, alpha = beta = 1 + 0.5 min_conc (3 at
    min_conc = 4; the uniform 1 at 0). Without the floor the log-density at a label then
    has no gradient in raw_mean (the head's m cannot learn, the collapse the floor is for);
    with it the gradient is d/dm [4 m log x + 4 (1 - m) log(1 - x)] x dm/draw = 4 log(x /
    (1 - x)) / 4 at m = 0.5 (the betaln term is symmetric there), -log 4 for x = 0.2."""

    def grad(r, c, min_conc: float):
        f = lambda r: Beta.from_mean(r, c, min_conc).log_prob(0.2)  # noqa: E731
        return jax.grad(f)(r)

    @jax.jit
    def compute(r, c):
        return Beta.from_mean(r, c, 4.0), Beta.from_mean(r, c), grad(r, c, 0.0), grad(r, c, 4.0)

    b, flat, grad0, grad4 = jax.device_get(compute(np.float32(0.0), np.float32(-60.0)))
    assert float(b.alpha) == pytest.approx(3.0) and float(b.beta) == pytest.approx(3.0)
    assert float(flat.alpha) == pytest.approx(1.0) and float(flat.beta) == pytest.approx(1.0)
    assert float(grad0) == pytest.approx(0.0, abs=1e-12)
    assert float(grad4) == pytest.approx(-np.log(4.0), rel=1e-5)


def test_beta_sample_clamp_hits_bounds():
    # alpha = 1, beta huge: most of the mass is below EPS, so the clamp is active.
    @jax.jit
    def compute(d, key):
        s = _samples(d, 1000, key)
        return s, d.log_prob(s)

    s, lp = jax.device_get(compute(Beta(np.float32(1.0), np.float32(1e7)), jax.random.PRNGKey(7)))
    assert s.min() == pytest.approx(EPS, rel=1e-6)
    assert np.all(np.isfinite(lp))


# ----------------------------------------------------------------------------- Gaussian


def test_gaussian_log_prob_and_entropy_match_scipy():
    mean = np.array([-2.0, 0.0, 0.5, 3.0])
    log_std = np.array([-3.0, -1.0, 0.0, 1.5])
    x = np.array([-2.1, 0.7, 0.5, -4.0])

    @jax.jit
    def compute(mean, log_std, x):
        g = Gaussian(mean, log_std)
        # Entropy broadcasts a shared log-std to the mean's shape.
        g2 = Gaussian(jnp.zeros((3, 2)), jnp.array([0.1, -0.2]))
        return g.log_prob(x), g.entropy(), g.mean(), g2.entropy()

    lp, ent, g_mean, ent2 = jax.device_get(
        compute(*(v.astype(np.float32) for v in (mean, log_std, x)))
    )
    sd = np.exp(log_std)
    np.testing.assert_allclose(lp, stats.norm.logpdf(x, mean, sd), 1e-5, 1e-5)
    np.testing.assert_allclose(ent, stats.norm.entropy(mean, sd), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(g_mean, mean.astype(np.float32))
    assert ent2.shape == (3, 2)


def test_gaussian_samples_moments():
    n = 40_000

    @jax.jit
    def sample(g, key):
        big = Gaussian(jnp.broadcast_to(g.mean_, (n, 2)), jnp.broadcast_to(g.log_std, (n, 2)))
        return big.sample(key)

    g = Gaussian(np.array([0.3, -1.0], np.float32), np.array([-1.0, 0.5], np.float32))
    s = np.asarray(sample(g, jax.random.PRNGKey(3)))
    sd = np.exp([-1.0, 0.5])
    np.testing.assert_array_less(np.abs(s.mean(0) - [0.3, -1.0]), 5 * sd / np.sqrt(n))
    np.testing.assert_allclose(s.std(0), sd, rtol=0.03)


# ----------------------------------------------------------------------------- Categorical


def test_categorical_log_prob_entropy_mode_match_numpy():
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(5, 4)) * 3
    x = rng.integers(0, 4, size=5)

    @jax.jit
    def compute(logits, x):
        c = Categorical(logits)
        # Float-typed actions (as stored in rollouts) are accepted.
        return c.log_prob(x), c.entropy(), c.mode(), c.log_prob(x.astype(jnp.float32))

    lp, ent_c, mode, lp_float = jax.device_get(compute(logits.astype(np.float32), x))
    z = logits - logits.max(-1, keepdims=True)
    logp = z - np.log(np.exp(z).sum(-1, keepdims=True))
    np.testing.assert_allclose(lp, logp[np.arange(5), x], rtol=1e-5)
    ent = -(np.exp(logp) * logp).sum(-1)
    np.testing.assert_allclose(ent_c, ent, rtol=1e-5)
    np.testing.assert_array_equal(mode, logits.argmax(-1))
    np.testing.assert_allclose(lp_float, logp[np.arange(5), x], 1e-5)


def test_categorical_sample_frequencies():
    n = 20_000

    @jax.jit
    def sample(p, key):
        return Categorical(jnp.broadcast_to(jnp.log(p), (n, 3))).sample(key)

    s = np.asarray(sample(np.array([0.1, 0.2, 0.7], np.float32), jax.random.PRNGKey(1)))
    freq = np.bincount(s, minlength=3) / n
    np.testing.assert_array_less(np.abs(freq - [0.1, 0.2, 0.7]), 5 * np.sqrt(0.25 / n))


# ----------------------------------------------------------------------------- boxes


def test_to_box_from_box_inverse():
    rng = np.random.default_rng(1)
    low = rng.uniform(-10, 0, size=(7, 3))
    high = low + rng.uniform(0.1, 20, size=(7, 3))
    x = rng.uniform(0, 1, size=(7, 3))

    @jax.jit
    def compute(x, low, high):
        a = to_box(x, low, high)
        back = from_box(a, low, high)
        return a, back, to_box(back, low, high), to_box(0.0, -5.0, 5.0), to_box(1.0, -5.0, 5.0)

    a, back, again, at0, at1 = jax.device_get(
        compute(*(v.astype(np.float32) for v in (x, low, high)))
    )
    assert np.all(a >= low - 1e-5) and np.all(a <= high + 1e-5)
    np.testing.assert_allclose(back, x, atol=1e-5)
    np.testing.assert_allclose(again, a, 1e-5)
    np.testing.assert_allclose(at0, -5.0)
    np.testing.assert_allclose(at1, 5.0)


# ----------------------------------------------------------------------------- ZeroInflated

GATES = np.array([-3.0, -0.4, 0.0, 0.7, 4.0])


def test_zero_inflated_is_a_distribution_with_scipys_pieces():
    """For q = sigmoid(l): log p(0) = log(1 - q), log p(x) = log q + scipy's Beta logpdf,
    so p(0) + integral of p over (0, 1) = 1 (scipy's quad); the entropy is the binary
    entropy of q plus q times scipy's Beta entropy, and equals -E[log p] by quadrature."""
    from scipy.integrate import quad
    from scipy.special import expit

    for a, b in ((1.0, 1.0), (2.0, 5.0), (6.0, 1.5)):
        for g in GATES:
            dist = ZeroInflated(jnp.float32(g), Beta(jnp.float32(a), jnp.float32(b)))
            q = expit(g)
            lp0 = float(dist.log_prob(jnp.float32(0.0)))
            np.testing.assert_allclose(lp0, np.log1p(-q), rtol=1e-5, atol=1e-6)
            xs = np.array([0.03, 0.4, 0.9], np.float32)
            np.testing.assert_allclose(
                np.asarray(dist.log_prob(xs)), np.log(q) + stats.beta.logpdf(xs, a, b),
                rtol=1e-4, atol=1e-4,
            )  # fmt: skip
            pdf = stats.beta(a, b).pdf
            mass = quad(lambda x, q=q, pdf=pdf: q * pdf(x), 0, 1)[0]
            assert (1 - q) + mass == pytest.approx(1.0, abs=1e-6)
            h_b = -(q * np.log(q) + (1 - q) * np.log1p(-q))
            want = h_b + q * stats.beta.entropy(a, b)
            assert float(dist.entropy()) == pytest.approx(want, rel=1e-4, abs=1e-5)
            cont = quad(lambda x, q=q, pdf=pdf: -q * pdf(x) * np.log(q * pdf(x)), 0, 1)[0]
            assert -(1 - q) * np.log1p(-q) + cont == pytest.approx(want, rel=1e-4, abs=1e-5)


def test_zero_inflated_samples_gate_at_q_and_levels_from_the_base():
    """200k draws at q = sigmoid(0.7): the share of zeros is 1 - q within 4 standard errors,
    and the non-zero draws pass a Kolmogorov-Smirnov test against scipy's Beta(2, 5)."""
    n, g = 200_000, 0.7
    dist = ZeroInflated(jnp.full(n, g), Beta(jnp.full(n, 2.0), jnp.full(n, 5.0)))
    x = np.asarray(jax.jit(dist.sample)(jax.random.PRNGKey(0)))
    q = 1 / (1 + np.exp(-g))
    zero = np.mean(x == 0)
    assert abs(zero - (1 - q)) < 4 * np.sqrt(q * (1 - q) / n)
    assert stats.kstest(x[x != 0], stats.beta(2, 5).cdf).pvalue > 1e-3
    assert np.all(x[x != 0] >= EPS)


def test_zero_inflated_points_take_the_more_likely_branch():
    base = Beta(jnp.full(5, 3.0), jnp.full(5, 2.0))
    dist = ZeroInflated(jnp.asarray(GATES, jnp.float32), base)
    on = GATES >= 0
    for name in ("mean", "mode", "median"):
        got = np.asarray(getattr(dist, name)())
        want = np.where(on, np.asarray(getattr(base, name)()), 0.0)
        np.testing.assert_array_equal(got, want)
    # The gate's gradient: d log p(0) / dl = -q, d log p(x) / dl = 1 - q.
    g = jax.grad(lambda l, x: ZeroInflated(l, Beta(2.0, 2.0)).log_prob(x))
    q = 1 / (1 + np.exp(-0.3))
    assert float(g(0.3, 0.0)) == pytest.approx(-q, rel=1e-5)
    assert float(g(0.3, 0.6)) == pytest.approx(1 - q, rel=1e-5)


# ----------------------------------------------------------------------------- Levels

LOGITS = np.array([[0.2, -1.0, 0.5, 2.0, -0.3], [3.0, 0.0, 0.0, 0.0, 2.9]], np.float32)


def test_levels_log_probs_entropy_and_points_by_hand():
    """On 5 levels 0, 1/4, .., 1: log p(v_i) = log softmax_i (and a value between levels
    takes the nearest), the probabilities of the levels sum to 1, H = -sum p log p, mean
    sum p_i v_i, mode the likeliest level, median the least level with CDF >= 1/2 (worked
    here from the softmax: row 0 has CDF 0.107, 0.140, 0.285, 0.935 -> 3/4; row 1 has
    0.487, 0.511 -> 1/4, with its mode at 0 and 0.44 on level 1)."""
    d = Levels(jnp.asarray(LOGITS))
    p = np.exp(LOGITS) / np.exp(LOGITS).sum(-1, keepdims=True)
    v = np.linspace(0, 1, 5)
    for i, x in enumerate(v):
        got = np.asarray(d.log_prob(jnp.full(2, x, jnp.float32)))
        np.testing.assert_allclose(got, np.log(p[:, i]), rtol=1e-5)
    near = np.asarray(d.log_prob(jnp.asarray([0.3, 0.9], jnp.float32)))  # -> 1/4, 1
    np.testing.assert_allclose(near, np.log([p[0, 1], p[1, 4]]), rtol=1e-5)
    total = sum(np.exp(np.asarray(d.log_prob(jnp.full(2, x, jnp.float32)))) for x in v)
    np.testing.assert_allclose(total, 1.0, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(d.entropy()), -(p * np.log(p)).sum(-1), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(d.mean()), (p * v).sum(-1), rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(d.mode()), [0.75, 0.0])
    np.testing.assert_array_equal(np.asarray(d.median()), [0.75, 0.25])


def test_levels_samples_are_the_levels_at_their_probabilities():
    """100k draws of row 0: only the 5 levels occur, each at its softmax probability within
    4 standard errors."""
    n = 100_000
    d = Levels(jnp.broadcast_to(jnp.asarray(LOGITS[0]), (n, 5)))
    x = np.asarray(jax.jit(d.sample)(jax.random.PRNGKey(1)))
    v = np.linspace(0, 1, 5)
    assert np.isin(x, v.astype(np.float32)).all()
    p = np.exp(LOGITS[0]) / np.exp(LOGITS[0]).sum()
    freq = np.array([(x == np.float32(level)).mean() for level in v])
    assert np.all(np.abs(freq - p) < 4 * np.sqrt(p * (1 - p) / n))
