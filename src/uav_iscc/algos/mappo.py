"""MAPPO for the two agent types (Sec. III-B/C, Algorithm 1): ATB-, Beta- and Pure-MAPPO.

One shared actor per type (MU, UAV) and one critic per type; training is centralised,
execution decentralised (each actor sees only its agent's observation). The variants are
configurations of this one trainer:

    atb-mappo   Beta actor + attention critic
    beta-mappo  Beta actor + MLP critic on the global state
    pure-mappo  Gaussian actor (clipped to the bounds) + MLP critic

`make_train(config)` returns `train(key)`, jitted once: the rollout is a `lax.scan` over N
vectorised environments, GAE is a reverse scan, and PPO epochs and minibatches are scans.
`make_trainer` exposes the same pieces chunk-wise (init / update) for checkpointing.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax import Array

from uav_iscc import env
from uav_iscc.agents.distributions import Beta, Categorical, Gaussian, to_box
from uav_iscc.agents.networks import Actor, AttentionCritic, MLPCritic
from uav_iscc.algos.heuristics import Policy
from uav_iscc.params import EnvParams

ALGOS = ("atb-mappo", "beta-mappo", "pure-mappo")


@dataclasses.dataclass(frozen=True)
class MAPPOConfig:
    """Trainer settings. Table III values where the paper gives them (docs/model.md)."""

    algo: str = "atb-mappo"
    num_envs: int = 10
    rollout_steps: int = 200  # one episode per environment per update (Algorithm 1)
    total_steps: int = 60_000  # Table III: 300 episodes x 200 slots
    epochs: int = 5  # PPO epochs (MAPPO usual range 5-15; 5 for CPU time)
    num_minibatches: int = 2
    gamma: float = 0.98  # Table III
    gae_lambda: float = 0.95
    clip: float = 0.2
    ent_coef: float = 0.01
    actor_lr: float = 5e-4  # Table III
    critic_lr: float = 5e-4
    max_grad_norm: float = 10.0
    hidden: tuple[int, ...] = (64, 128)  # Table III: 2 hidden layers of 64 and 128
    features: int = 64  # Table III: feature length
    heads: int = 4  # Table III: attention heads
    value_norm: bool = True
    adv_norm: bool = True
    huber_delta: float = 10.0
    gaussian_log_std: float = -1.0  # initial log-std of Pure-MAPPO in [0, 1] action units

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"MAPPOConfig.algo = {self.algo!r}; allowed: {', '.join(ALGOS)}")
        for name in ("num_envs", "rollout_steps", "total_steps", "epochs", "num_minibatches"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"MAPPOConfig.{name} = {v!r}; allowed: an integer >= 1")
        if (self.num_envs * self.rollout_steps) % self.num_minibatches:
            raise ValueError(
                f"MAPPOConfig.num_minibatches = {self.num_minibatches} must divide "
                f"num_envs * rollout_steps = {self.num_envs * self.rollout_steps}"
            )
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"MAPPOConfig.{name} = {getattr(self, name)}; allowed: [0, 1]")
        for name in ("clip", "actor_lr", "critic_lr", "max_grad_norm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MAPPOConfig.{name} = {getattr(self, name)}; allowed: > 0")

    @property
    def num_updates(self) -> int:
        return max(1, self.total_steps // (self.num_envs * self.rollout_steps))

    @property
    def dist(self) -> str:
        return "gaussian" if self.algo == "pure-mappo" else "beta"


# ----------------------------------------------------------------------------- networks


class Nets(NamedTuple):
    """One actor and one critic per agent type (MADDPG uses the same container)."""

    actor_mu: Any
    actor_uav: Any
    critic_mu: Any
    critic_uav: Any


def make_nets(cfg: MAPPOConfig, params: EnvParams) -> Nets:
    """MU actor: association (M+1 choices) + (rho, eta); UAV actor: 2-D acceleration + K shares."""
    M, K = params.num_uavs, params.num_mus
    a_mu = Actor(cfg.hidden, M + 1, 2, cfg.dist, cfg.gaussian_log_std)
    a_uav = Actor(cfg.hidden, 0, 2 + K, cfg.dist, cfg.gaussian_log_std)
    if cfg.algo == "atb-mappo":
        c_mu = AttentionCritic(cfg.hidden, cfg.features, cfg.heads, "mu")
        c_uav = AttentionCritic(cfg.hidden, cfg.features, cfg.heads, "uav")
    else:
        c_mu, c_uav = MLPCritic(cfg.hidden), MLPCritic(cfg.hidden)
    return Nets(a_mu, a_uav, c_mu, c_uav)


def critic_values(
    nets: Nets, cfg: MAPPOConfig, p: dict, mu_obs: Array, uav_lag: Array, uav_obs: Array
) -> tuple[Array, Array]:
    """Normalised values of every MU [.., K] and UAV [.., M].

    The MU critic sees the slot's state before the MUs act (UAV observations with the
    previous MU actions); the UAV critic sees it after (with this slot's rho, eta).
    """
    if cfg.algo == "atb-mappo":
        return (
            nets.critic_mu.apply(p["critic_mu"], mu_obs, uav_lag),
            nets.critic_uav.apply(p["critic_uav"], mu_obs, uav_obs),
        )
    flat = lambda x: x.reshape(*x.shape[:-2], -1)  # noqa: E731
    s_mu = jnp.concatenate([flat(mu_obs), flat(uav_lag)], axis=-1)
    s_uav = jnp.concatenate([flat(mu_obs), flat(uav_obs)], axis=-1)
    return (
        nets.critic_mu.apply(p["critic_mu"], s_mu, mu_obs),
        nets.critic_uav.apply(p["critic_uav"], s_uav, uav_obs),
    )


def _continuous(out: dict, cfg: MAPPOConfig) -> Beta | Gaussian:
    if cfg.dist == "beta":
        return Beta.from_raw(out["raw_alpha"], out["raw_beta"])
    return Gaussian(0.5 + out["mean"], out["log_std"])


def _unit(x: Array, cfg: MAPPOConfig) -> Array:
    """A continuous sample in [0, 1] action units (Gaussian samples are clipped)."""
    return x if cfg.dist == "beta" else jnp.clip(x, 0.0, 1.0)


class Sampled(NamedTuple):
    raw: Any  # what the log-prob is evaluated on
    logp: Array
    entropy: Array


def mu_policy(cfg: MAPPOConfig, out: dict, key: Array | None, raw: Any = None) -> Sampled:
    """Joint log-prob of (association, rho, eta) per MU; samples when key is given,
    evaluates `raw` = (assoc, x) otherwise."""
    cat, cont = Categorical(out["logits"]), _continuous(out, cfg)
    if raw is None:
        k1, k2 = jax.random.split(key)
        raw = (cat.sample(k1), cont.sample(k2))
    assoc, x = raw
    logp = cat.log_prob(assoc) + jnp.sum(cont.log_prob(x), axis=-1)
    ent = cat.entropy() + jnp.sum(cont.entropy(), axis=-1)
    return Sampled(raw, logp, ent)


def uav_policy(
    cfg: MAPPOConfig, out: dict, served: Array, key: Array | None, raw: Any = None
) -> Sampled:
    """Log-prob of (acceleration, CPU shares) per UAV. Shares of MUs the UAV does not serve
    have no effect, so they are masked out of the log-prob and entropy (served: [.., M, K])."""
    cont = _continuous(out, cfg)
    if raw is None:
        raw = cont.sample(key)
    mask = jnp.concatenate([jnp.ones_like(served[..., :2]), served], axis=-1)
    return Sampled(
        raw, jnp.sum(mask * cont.log_prob(raw), axis=-1), jnp.sum(mask * cont.entropy(), axis=-1)
    )


def mu_action(cfg: MAPPOConfig, raw: Any) -> env.MUAction:
    assoc, x = raw
    x = _unit(x, cfg)
    return env.MUAction(assoc.astype(jnp.int32), x[..., 0], x[..., 1])


def uav_action(cfg: MAPPOConfig, raw: Array, params: EnvParams) -> env.UAVAction:
    x = _unit(raw, cfg)
    return env.UAVAction(to_box(x[..., :2], -params.a_max_mps2, params.a_max_mps2), x[..., 2:])


def served_mask(uav_obs: Array, params: EnvParams) -> Array:
    """The association mask slots of UAV observations: [.., M, K]."""
    base = env.UAV_OBS_BASE + 2 * (params.num_uavs - 1)
    slots = uav_obs[..., base:].reshape(*uav_obs.shape[:-1], params.num_mus, env.UAV_OBS_PER_MU)
    return slots[..., 0]


# ----------------------------------------------------------------------------- value norm


class ValueNorm(NamedTuple):
    """Running mean / second moment of returns with debiasing (MAPPO's ValueNorm)."""

    mean: Array
    mean_sq: Array
    debias: Array

    @staticmethod
    def init() -> ValueNorm:
        z = jnp.zeros(())
        return ValueNorm(z, z, z)

    def stats(self) -> tuple[Array, Array]:
        d = jnp.maximum(self.debias, 1e-5)
        mu = self.mean / d
        var = jnp.maximum(self.mean_sq / d - mu**2, 1e-2)
        return mu, jnp.sqrt(var)

    def update(self, x: Array, beta: float = 0.99999) -> ValueNorm:
        return ValueNorm(
            beta * self.mean + (1 - beta) * jnp.mean(x),
            beta * self.mean_sq + (1 - beta) * jnp.mean(x**2),
            beta * self.debias + (1 - beta),
        )

    def normalize(self, x: Array) -> Array:
        mu, sd = self.stats()
        return (x - mu) / sd

    def denormalize(self, x: Array) -> Array:
        mu, sd = self.stats()
        return x * sd + mu


# ----------------------------------------------------------------------------- GAE


def gae(
    rewards: Array, values: Array, dones: Array, last_value: Array, gamma: float, lam: float
) -> tuple[Array, Array]:
    """Generalised advantage estimation by a reverse scan.

    rewards, values: [T, ...]; dones: [T, ...] (1 where the slot ended its episode, so the
    next value belongs to a new episode); last_value: [...] value after the last slot.
    Returns (advantages, returns = advantages + values).
    """

    def body(carry: tuple[Array, Array], x: tuple[Array, Array, Array]):
        adv_next, v_next = carry
        r, v, d = x
        nonterminal = 1.0 - d
        delta = r + gamma * v_next * nonterminal - v
        adv = delta + gamma * lam * nonterminal * adv_next
        return (adv, v), adv

    _, adv = jax.lax.scan(
        body, (jnp.zeros_like(last_value), last_value), (rewards, values, dones), reverse=True
    )
    return adv, adv + values


# ----------------------------------------------------------------------------- trainer


class RunnerState(NamedTuple):
    params: dict
    opt_state: Any
    vnorm_mu: ValueNorm
    vnorm_uav: ValueNorm
    env_state: env.EnvState
    key: Array
    update: Array


class Transition(NamedTuple):
    mu_obs: Array
    uav_lag: Array
    uav_obs: Array
    mu_raw: Any
    uav_raw: Array
    logp_mu: Array
    logp_uav: Array
    value_mu: Array
    value_uav: Array
    reward_mu: Array
    reward_uav: Array
    done: Array
    metrics: dict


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


def init_envs(key: Array, params: EnvParams, n: int) -> tuple[tuple, env.EnvState, Array, Array]:
    """Trainer start: (4 network-init keys + the runner key), n reset environments, and one
    environment's MU and UAV observations to size the networks with."""
    k_env, k_a1, k_a2, k_c1, k_c2, key = jax.random.split(key, 6)
    _, env_state = env.batch_reset(k_env, params, n)
    _, s0 = env.reset(k_env, params)
    mu0 = env.mu_observation(s0, params)
    uav0 = env.uav_observation(s0, s0.last_mu_action, params)
    return (k_a1, k_a2, k_c1, k_c2, key), env_state, mu0, uav0


class Trainer(NamedTuple):
    config: MAPPOConfig
    params: EnvParams
    nets: Nets
    init: Any  # key -> RunnerState
    update: Any  # RunnerState -> (RunnerState, metrics)


def make_trainer(cfg: MAPPOConfig, params: EnvParams) -> Trainer:
    """The pieces of `make_train`: `init(key)` and one `update(runner)` (rollout + PPO)."""
    nets = make_nets(cfg, params)
    N, T = cfg.num_envs, cfg.rollout_steps
    tx_actor = optax.chain(
        optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.actor_lr, eps=1e-5)
    )
    tx_critic = optax.chain(
        optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.critic_lr, eps=1e-5)
    )
    tx = optax.multi_transform(
        {"actor": tx_actor, "critic": tx_critic},
        {"actor_mu": "actor", "actor_uav": "actor", "critic_mu": "critic", "critic_uav": "critic"},
    )
    v_mu_obs = jax.vmap(env.mu_observation, in_axes=(0, None))
    v_uav_obs = jax.vmap(env.uav_observation, in_axes=(0, 0, None))

    def init(key: Array) -> RunnerState:
        (k_a1, k_a2, k_c1, k_c2, key), env_state, mu0, uav0 = init_envs(key, params, N)
        p = {
            "actor_mu": nets.actor_mu.init(k_a1, mu0),
            "actor_uav": nets.actor_uav.init(k_a2, uav0),
        }
        if cfg.algo == "atb-mappo":
            p["critic_mu"] = nets.critic_mu.init(k_c1, mu0, uav0)
            p["critic_uav"] = nets.critic_uav.init(k_c2, mu0, uav0)
        else:
            g = jnp.concatenate([mu0.reshape(-1), uav0.reshape(-1)])
            p["critic_mu"] = nets.critic_mu.init(k_c1, g, mu0)
            p["critic_uav"] = nets.critic_uav.init(k_c2, g, uav0)
        return RunnerState(
            p,
            tx.init(p),
            ValueNorm.init(),
            ValueNorm.init(),
            env_state,
            key,
            jnp.zeros((), jnp.int32),
        )

    def rollout_step(carry: tuple, key: Array) -> tuple[tuple, Transition]:
        p, env_state = carry
        k_mu, k_uav, k_env = jax.random.split(key, 3)
        # Phase 1: MUs observe and act.
        mu_obs = v_mu_obs(env_state, params)
        uav_lag = v_uav_obs(env_state, env_state.last_mu_action, params)
        mu = mu_policy(cfg, nets.actor_mu.apply(p["actor_mu"], mu_obs), k_mu)
        mu_act = mu_action(cfg, mu.raw)
        # Phase 2: UAVs observe their MUs' rho and eta, then act.
        uav_obs = v_uav_obs(env_state, mu_act, params)
        served = served_mask(uav_obs, params)
        uav = uav_policy(cfg, nets.actor_uav.apply(p["actor_uav"], uav_obs), served, k_uav)
        v_mu, v_uav = critic_values(nets, cfg, p, mu_obs, uav_lag, uav_obs)
        actions = env.Actions(mu_act, uav_action(cfg, uav.raw, params))
        _, env_state, rew, done, info = env.batch_step(k_env, env_state, actions, params)
        metrics = {k: jnp.mean(info[k].astype(jnp.float32)) for k in LOGGED_INFO}
        metrics["e_mu"] = jnp.mean(jnp.sum(info["e_mu"], -1))
        metrics["e_uav"] = jnp.mean(jnp.sum(info["e_uav"], -1))
        tr = Transition(
            mu_obs,
            uav_lag,
            uav_obs,
            mu.raw,
            uav.raw,
            mu.logp,
            uav.logp,
            v_mu,
            v_uav,
            rew.mu,
            rew.uav,
            done.astype(jnp.float32),
            metrics,
        )
        return (p, env_state), tr

    def losses(
        p: dict, batch: Transition, adv_mu: Array, adv_uav: Array, tgt_mu: Array, tgt_uav: Array
    ) -> tuple[Array, dict]:
        mu = mu_policy(cfg, nets.actor_mu.apply(p["actor_mu"], batch.mu_obs), None, batch.mu_raw)
        served = served_mask(batch.uav_obs, params)
        uav = uav_policy(
            cfg, nets.actor_uav.apply(p["actor_uav"], batch.uav_obs), served, None, batch.uav_raw
        )
        v_mu, v_uav = critic_values(nets, cfg, p, batch.mu_obs, batch.uav_lag, batch.uav_obs)

        def ppo(logp: Array, old: Array, adv: Array) -> Array:
            ratio = jnp.exp(logp - old)
            clipped = jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip)
            return -jnp.mean(jnp.minimum(ratio * adv, clipped * adv))

        def value_loss(v: Array, old: Array, tgt: Array) -> Array:
            v_clip = old + jnp.clip(v - old, -cfg.clip, cfg.clip)
            l1 = optax.huber_loss(v, tgt, delta=cfg.huber_delta)
            l2 = optax.huber_loss(v_clip, tgt, delta=cfg.huber_delta)
            return jnp.mean(jnp.maximum(l1, l2))

        pi_mu = ppo(mu.logp, batch.logp_mu, adv_mu)
        pi_uav = ppo(uav.logp, batch.logp_uav, adv_uav)
        ent_mu, ent_uav = jnp.mean(mu.entropy), jnp.mean(uav.entropy)
        vl_mu = value_loss(v_mu, batch.value_mu, tgt_mu)
        vl_uav = value_loss(v_uav, batch.value_uav, tgt_uav)
        total = pi_mu + pi_uav - cfg.ent_coef * (ent_mu + ent_uav) + vl_mu + vl_uav
        return total, {
            "losses/policy_mu": pi_mu,
            "losses/policy_uav": pi_uav,
            "losses/value_mu": vl_mu,
            "losses/value_uav": vl_uav,
            "losses/entropy_mu": ent_mu,
            "losses/entropy_uav": ent_uav,
        }

    def update(runner: RunnerState) -> tuple[RunnerState, dict]:
        key, k_roll, k_perm = jax.random.split(runner.key, 3)
        (_, env_state), traj = jax.lax.scan(
            rollout_step, (runner.params, runner.env_state), jax.random.split(k_roll, T)
        )
        # Bootstrap values after the last slot.
        last_mu = v_mu_obs(env_state, params)
        last_lag = v_uav_obs(env_state, env_state.last_mu_action, params)
        lv_mu, lv_uav = critic_values(nets, cfg, runner.params, last_mu, last_lag, last_lag)
        vn_mu, vn_uav = runner.vnorm_mu, runner.vnorm_uav
        den = (lambda vn, v: vn.denormalize(v)) if cfg.value_norm else (lambda vn, v: v)
        adv_mu, ret_mu = gae(
            traj.reward_mu,
            den(vn_mu, traj.value_mu),
            traj.done[..., None],
            den(vn_mu, lv_mu),
            cfg.gamma,
            cfg.gae_lambda,
        )
        adv_uav, ret_uav = gae(
            traj.reward_uav,
            den(vn_uav, traj.value_uav),
            traj.done[..., None],
            den(vn_uav, lv_uav),
            cfg.gamma,
            cfg.gae_lambda,
        )
        if cfg.value_norm:
            vn_mu, vn_uav = vn_mu.update(ret_mu), vn_uav.update(ret_uav)
            tgt_mu, tgt_uav = vn_mu.normalize(ret_mu), vn_uav.normalize(ret_uav)
        else:
            tgt_mu, tgt_uav = ret_mu, ret_uav
        if cfg.adv_norm:
            adv_mu = (adv_mu - adv_mu.mean()) / (adv_mu.std() + 1e-8)
            adv_uav = (adv_uav - adv_uav.mean()) / (adv_uav.std() + 1e-8)

        data = (traj._replace(metrics={}), adv_mu, adv_uav, tgt_mu, tgt_uav)
        flat = jax.tree_util.tree_map(lambda x: x.reshape(T * N, *x.shape[2:]), data)
        n_mb = cfg.num_minibatches

        def epoch(carry: tuple, k: Array) -> tuple[tuple, dict]:
            perm = jax.random.permutation(k, T * N)
            mbs = jax.tree_util.tree_map(
                lambda x: x[perm].reshape(n_mb, (T * N) // n_mb, *x.shape[1:]), flat
            )

            def minibatch(carry: tuple, mb: tuple) -> tuple[tuple, dict]:
                p, opt = carry
                (_, aux), grads = jax.value_and_grad(losses, has_aux=True)(p, *mb)
                upd, opt = tx.update(grads, opt, p)
                return (optax.apply_updates(p, upd), opt), aux

            return jax.lax.scan(minibatch, carry, mbs)

        (p, opt), aux = jax.lax.scan(
            epoch, (runner.params, runner.opt_state), jax.random.split(k_perm, cfg.epochs)
        )
        metrics = {f"env/{k}": jnp.mean(v) for k, v in traj.metrics.items()}
        metrics.update({k: jnp.mean(v) for k, v in aux.items()})
        metrics["charts/reward_mu"] = jnp.mean(traj.reward_mu)
        metrics["charts/reward_uav"] = jnp.mean(traj.reward_uav)
        metrics["charts/episode_return_mu"] = jnp.mean(traj.reward_mu) * params.episode_length
        metrics["charts/episode_return_uav"] = jnp.mean(traj.reward_uav) * params.episode_length
        new = RunnerState(p, opt, vn_mu, vn_uav, env_state, key, runner.update + 1)
        return new, metrics

    return Trainer(cfg, params, nets, init, update)


def make_train(cfg: MAPPOConfig, params: EnvParams):
    """PureJaxRL-style: `train(key) -> (final RunnerState, metrics [num_updates])`, jitted once.

    vmap it over keys to train several seeds in one call.
    """
    tr = make_trainer(cfg, params)

    def train(key: Array) -> tuple[RunnerState, dict]:
        return jax.lax.scan(lambda r, _: tr.update(r), tr.init(key), None, cfg.num_updates)

    return train


def greedy_policy(cfg: MAPPOConfig, params: EnvParams, p: dict) -> Policy:
    """The deterministic policy (Beta/Gaussian mean, most likely association) as a Policy."""
    nets = make_nets(cfg, params)

    def mu(key: Array, state: env.EnvState, prm: EnvParams) -> env.MUAction:
        out = nets.actor_mu.apply(p["actor_mu"], env.mu_observation(state, prm))
        return mu_action(cfg, (Categorical(out["logits"]).mode(), _continuous(out, cfg).mean()))

    def uav(key: Array, state: env.EnvState, m: env.MUAction, prm: EnvParams) -> env.UAVAction:
        out = nets.actor_uav.apply(p["actor_uav"], env.uav_observation(state, m, prm))
        return uav_action(cfg, _continuous(out, cfg).mean(), prm)

    return Policy(mu, uav)


def sampling_policy(cfg: MAPPOConfig, params: EnvParams, p: dict) -> Policy:
    """The trained stochastic policy (the distributions the rollouts sample) as a Policy."""
    nets = make_nets(cfg, params)

    def mu(key: Array, state: env.EnvState, prm: EnvParams) -> env.MUAction:
        out = nets.actor_mu.apply(p["actor_mu"], env.mu_observation(state, prm))
        return mu_action(cfg, mu_policy(cfg, out, key).raw)

    def uav(key: Array, state: env.EnvState, m: env.MUAction, prm: EnvParams) -> env.UAVAction:
        obs = env.uav_observation(state, m, prm)
        out = nets.actor_uav.apply(p["actor_uav"], obs)
        return uav_action(cfg, uav_policy(cfg, out, served_mask(obs, prm), key).raw, prm)

    return Policy(mu, uav)
