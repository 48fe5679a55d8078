"""Action distributions over boxes [low, high], as pure functions of network outputs.

Beta (ATB-/Beta-MAPPO, Chou et al. 2017): alpha, beta = softplus(.) + 1 so the density is
unimodal; samples live in [0, 1] and map affinely to each action's bounds. Samples and
log-probs use one shared clamp EPS, so the log-prob stays finite at the bounds.
Gaussian (Pure-MAPPO): mean from the network, state-independent log-std; the env action
is the sample clipped to the bounds, the log-prob is that of the unclipped sample.
Categorical: the association head. ZeroInflated: a gate at 0 and a Beta or Gaussian
level (the gated compression head). Levels: a categorical over evenly spaced values in
[0, 1] (the levels compression head).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array
from jax.scipy.special import betaln

from uav_iscc.agents.special import digamma

EPS = 1e-6  # shared clamp of Beta samples in (0, 1)
GAMMA_ROUNDS = 4  # Marsaglia-Tsang proposals per gamma sample


def gamma_ge1(key: Array, alpha: Array, rounds: int = GAMMA_ROUNDS) -> Array:
    """Gamma(alpha, 1) samples for alpha >= 1 by Marsaglia-Tsang with a fixed number of rounds.

    Each round accepts with probability >= 0.95 at alpha = 1 (more for larger alpha), so
    all `rounds` reject with probability <= 0.05^rounds (6e-6 for 4 rounds); the last
    proposal is then used. `jax.random.gamma` is exact but its per-element while loop costs
    seconds of compile time per call site on CPU; this is plain elementwise arithmetic.
    """
    d = alpha - 1.0 / 3.0
    c = 1.0 / jnp.sqrt(9.0 * d)
    k_x, k_u = jax.random.split(key)
    x = jax.random.normal(k_x, (rounds, *alpha.shape))
    u = jax.random.uniform(k_u, (rounds, *alpha.shape), minval=1e-12)
    v = (1.0 + c * x) ** 3
    safe_v = jnp.maximum(v, 1e-12)
    ok = (v > 0) & (jnp.log(u) < 0.5 * x**2 + d - d * safe_v + d * jnp.log(safe_v))
    first = jnp.argmax(jnp.concatenate([ok[:-1], jnp.ones_like(ok[:1])], axis=0), axis=0)
    v_pick = jnp.take_along_axis(safe_v, first[None], axis=0)[0]
    return d * v_pick


class Beta(NamedTuple):
    alpha: Array
    beta: Array

    @staticmethod
    def from_raw(raw_alpha: Array, raw_beta: Array) -> Beta:
        """alpha, beta = softplus(.) + 1 (Sec. III-C: only the concave, unimodal case)."""
        return Beta(jax.nn.softplus(raw_alpha) + 1.0, jax.nn.softplus(raw_beta) + 1.0)

    @staticmethod
    def from_mean(raw_mean: Array, raw_conc: Array, min_conc: float = 0.0) -> Beta:
        """alpha = 1 + m k, beta = 1 + (1 - m) k with m = sigmoid(raw_mean) and
        k = min_conc + softplus(raw_conc): still unimodal (alpha, beta >= 1), but the mean
        (1 + m k)/(2 + k) -> m moves with raw_mean alone, not through both shape
        parameters at once (docs/learning.md). Raw outputs 0 give alpha = beta = 1.35
        (min_conc = 0). A floor min_conc > 0 keeps k from collapsing to 0 on labels that
        no unimodal Beta fits (then the density is flat and m gets no gradient)."""
        m = jax.nn.sigmoid(raw_mean)
        k = min_conc + jax.nn.softplus(raw_conc)
        return Beta(1.0 + m * k, 1.0 + (1.0 - m) * k)

    def sample(self, key: Array) -> Array:
        """x in [EPS, 1 - EPS]."""
        k_a, k_b = jax.random.split(key)
        g_a = gamma_ge1(
            k_a,
            jnp.broadcast_to(self.alpha, jnp.broadcast_shapes(self.alpha.shape, self.beta.shape)),
        )
        g_b = gamma_ge1(k_b, jnp.broadcast_to(self.beta, g_a.shape))
        return jnp.clip(g_a / (g_a + g_b), EPS, 1.0 - EPS)

    def log_prob(self, x: Array) -> Array:
        """log f(x; alpha, beta) of eq. (60), elementwise, x clamped like the samples."""
        x = jnp.clip(x, EPS, 1.0 - EPS)
        return (
            (self.alpha - 1.0) * jnp.log(x)
            + (self.beta - 1.0) * jnp.log1p(-x)
            - betaln(self.alpha, self.beta)
        )

    def entropy(self) -> Array:
        a, b = self.alpha, self.beta
        return (
            betaln(a, b)
            - (a - 1.0) * digamma(a)
            - (b - 1.0) * digamma(b)
            + (a + b - 2.0) * digamma(a + b)
        )

    def mean(self) -> Array:
        return self.alpha / (self.alpha + self.beta)

    def mode(self) -> Array:
        """(alpha - 1)/(alpha + beta - 2), the density's peak for alpha, beta >= 1 (0.5 for
        the uniform alpha = beta = 1). With `from_mean` it is m = sigmoid(raw_mean) exactly,
        whatever the concentration, while the mean (1 + m k)/(2 + k) is pulled to 0.5."""
        s = self.alpha + self.beta - 2.0
        return jnp.where(s > 1e-6, (self.alpha - 1.0) / jnp.where(s > 1e-6, s, 1.0), 0.5)

    def median(self) -> Array:
        """Kerman's closed form (alpha - 1/3)/(alpha + beta - 2/3) of the median (J. Kerman,
        Electron. J. Statist. 5, 2011): exact at alpha = beta, within 4 % of the exact median
        for alpha, beta >= 1 (the support of these heads), and closer as both grow. It lies
        between the mean and the mode."""
        return (self.alpha - 1.0 / 3.0) / (self.alpha + self.beta - 2.0 / 3.0)


class Gaussian(NamedTuple):
    mean_: Array
    log_std: Array

    def sample(self, key: Array) -> Array:
        return self.mean_ + jnp.exp(self.log_std) * jax.random.normal(key, self.mean_.shape)

    def log_prob(self, x: Array) -> Array:
        z = (x - self.mean_) * jnp.exp(-self.log_std)
        return -0.5 * z**2 - self.log_std - 0.5 * jnp.log(2.0 * jnp.pi)

    def entropy(self) -> Array:
        return jnp.broadcast_to(0.5 + 0.5 * jnp.log(2.0 * jnp.pi) + self.log_std, self.mean_.shape)

    def mean(self) -> Array:
        return self.mean_

    def mode(self) -> Array:
        return self.mean_

    def median(self) -> Array:
        return self.mean_


class ZeroInflated(NamedTuple):
    """A gate and a level: x = 0 with probability 1 - q, else a draw of `base` (a Beta or
    Gaussian over the level), q = sigmoid(gate_logit). The MUs' compression ratio eta with
    `MAPPOConfig.compress_head = "gated"`: "compress or not" is a coin, "how much" a
    unimodal density, so one head can put some tasks at eta = 0 and others at a high eta.

    Densities are with respect to a point mass at 0 plus Lebesgue measure on the level:
    log p(0) = log(1 - q), log p(x) = log q + log base(x) for x != 0 (a Beta draw is at
    least `EPS`, a Gaussian one is 0 with probability 0, so x = 0 identifies the gate).
    Entropy H = H_b(q) + q H(base), the entropy of the pair (gate, level). The point
    summaries (mean, mode, median) take the more likely branch: 0 if q < 1/2, else the
    base's summary.
    """

    gate_logit: Array
    base: Beta | Gaussian

    def sample(self, key: Array) -> Array:
        k_gate, k_level = jax.random.split(key)
        level = self.base.sample(k_level)
        on = jax.random.uniform(k_gate, level.shape) < jax.nn.sigmoid(self.gate_logit)
        return jnp.where(on, level, 0.0)

    def log_prob(self, x: Array) -> Array:
        on = x != 0
        level = jnp.where(on, x, 0.5)  # any point of the support: the branch is masked
        return jnp.where(
            on,
            jax.nn.log_sigmoid(self.gate_logit) + self.base.log_prob(level),
            jax.nn.log_sigmoid(-self.gate_logit),
        )

    def entropy(self) -> Array:
        q = jax.nn.sigmoid(self.gate_logit)
        h_gate = -(q * jax.nn.log_sigmoid(self.gate_logit)) - (1.0 - q) * jax.nn.log_sigmoid(
            -self.gate_logit
        )
        return h_gate + q * self.base.entropy()

    def _on(self, point: Array) -> Array:
        return jnp.where(self.gate_logit >= 0.0, point, 0.0)

    def mean(self) -> Array:
        return self._on(self.base.mean())

    def mode(self) -> Array:
        return self._on(self.base.mode())

    def median(self) -> Array:
        return self._on(self.base.median())


class Levels(NamedTuple):
    """A categorical over n evenly spaced values v_i = i / (n - 1) of [0, 1], n = the
    logits' last axis: the MUs' compression ratio eta with `MAPPOConfig.compress_head =
    "levels"`, on energy-min's own grid of eta (`heuristics.ETA_GRID` for n = 5), so that
    "no compression for most tasks, full compression for a few" is one head's choice.

    Probabilities are with respect to counting measure on the levels: log p(x) is the
    log-softmax at the level nearest x. The entropy is the categorical's; mean sum_i p_i v_i,
    mode the likeliest level, median the least level whose CDF reaches 1/2.
    """

    logits: Array

    def _values(self) -> Array:
        return jnp.linspace(0.0, 1.0, self.logits.shape[-1])

    def _pick(self, index: Array) -> Array:
        return self._values()[index]

    def index(self, x: Array) -> Array:
        """The level nearest each x."""
        n = self.logits.shape[-1]
        return jnp.clip(jnp.round(x * (n - 1)), 0, n - 1).astype(jnp.int32)

    def sample(self, key: Array) -> Array:
        return self._pick(jax.random.categorical(key, self.logits))

    def log_prob(self, x: Array) -> Array:
        logp = jax.nn.log_softmax(self.logits)
        return jnp.take_along_axis(logp, self.index(x)[..., None], axis=-1)[..., 0]

    def entropy(self) -> Array:
        return Categorical(self.logits).entropy()

    def mean(self) -> Array:
        return jnp.sum(jax.nn.softmax(self.logits) * self._values(), axis=-1)

    def mode(self) -> Array:
        return self._pick(jnp.argmax(self.logits, axis=-1))

    def median(self) -> Array:
        cdf = jnp.cumsum(jax.nn.softmax(self.logits), axis=-1)
        return self._pick(jnp.argmax(cdf >= 0.5, axis=-1))


class Pair(NamedTuple):
    """Two independent distributions over the last axis (size 2) of an action: log-probs,
    entropies, samples and points per component, stacked."""

    first: Beta | Gaussian | ZeroInflated | Levels
    second: Beta | Gaussian | ZeroInflated | Levels

    def _both(self, name: str, *args: Array) -> Array:
        return jnp.stack([getattr(self.first, name)(*args), getattr(self.second, name)(*args)], -1)

    def sample(self, key: Array) -> Array:
        k1, k2 = jax.random.split(key)
        return jnp.stack([self.first.sample(k1), self.second.sample(k2)], axis=-1)

    def log_prob(self, x: Array) -> Array:
        return jnp.stack([self.first.log_prob(x[..., 0]), self.second.log_prob(x[..., 1])], -1)

    def entropy(self) -> Array:
        return self._both("entropy")

    def mean(self) -> Array:
        return self._both("mean")

    def mode(self) -> Array:
        return self._both("mode")

    def median(self) -> Array:
        return self._both("median")


class Categorical(NamedTuple):
    logits: Array

    def sample(self, key: Array) -> Array:
        return jax.random.categorical(key, self.logits)

    def log_prob(self, x: Array) -> Array:
        logp = jax.nn.log_softmax(self.logits)
        return jnp.take_along_axis(logp, x[..., None].astype(jnp.int32), axis=-1)[..., 0]

    def entropy(self) -> Array:
        logp = jax.nn.log_softmax(self.logits)
        return -jnp.sum(jnp.exp(logp) * logp, axis=-1)

    def mode(self) -> Array:
        return jnp.argmax(self.logits, axis=-1)


def to_box(x: Array, low: Array, high: Array) -> Array:
    """Affine map of a [0, 1] Beta sample to [low, high]."""
    return low + (high - low) * x


def from_box(a: Array, low: Array, high: Array) -> Array:
    """Inverse of `to_box`."""
    return (a - low) / (high - low)
