"""A PettingZoo `ParallelEnv` over the functional JAX environment (numpy in, numpy out)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import jax
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from uav_iscc import env as fenv
from uav_iscc import mdp, observations, scenarios
from uav_iscc.design import EnvSpec
from uav_iscc.spaces import to_gymnasium

# Module-level jits: compiled once per shape (static params fields), shared by instances.
_reset = jax.jit(fenv.reset)
_step_env = jax.jit(fenv.step_env)
_split = jax.jit(jax.random.split)
_flat = jax.jit(lambda obs: (observations.flat(obs.mu), observations.flat(obs.uav)))

MU_INFO_KEYS = ("e_mu", "latency", "latency_violation", "offloads")
UAV_INFO_KEYS = ("e_uav", "r_rad", "radar_violation", "collision", "boundary_violation")


def _check_seed(seed: Any) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer):
        raise ValueError(f"seed = {seed!r} is invalid; allowed: an integer or None")
    return int(seed)


class UavIsccParallelEnv(ParallelEnv):
    """The multi-UAV ISCC network as a PettingZoo parallel environment.

    Agents: `mu_0 … mu_{K-1}` (mobile users) and `uav_0 … uav_{M-1}`. Every slot all
    agents act at once:

    * MU action: `{"assoc": int in 0..M (0 = compute locally, m = offload to UAV m-1),
      "rho": [1] in [0, 1] (offloaded share), "eta": [1] in [0, 1] (compression share)}`;
    * UAV action: `{"accel": [2] in [-a_max, a_max] m/s^2 (the env then clips the norm to
      a_max), "cpu": [K] in [0, 1] (CPU share requested per MU; only paired MUs count)}`.

    The functional env is two-phase (MUs choose, then UAVs see the MU choices). PettingZoo
    is simultaneous, so a UAV's observation holds the *previous* slot's MU association,
    rho and eta (`state.last_mu_action`, as in `observations.observe`); after reset it shows no
    association. Observations are float32 and lie inside `observation_space(agent)`
    (values are clipped to the box only to absorb float32 rounding at its edges).

    The episode ends by truncation after `params.episode_length` slots: every agent is
    truncated at once (terminations are always False) and `agents` becomes empty.

    Randomness: a JAX key lives in the wrapper. `reset(seed=s)` sets it to
    `PRNGKey(s)`; each reset and each step then does `key, sub = split(key)` and passes
    `sub` to `env.reset` / `env.step_env` (no auto-reset). `reset()` without a seed
    continues the wrapper's key stream; the constructor's `seed` seeds the first reset.
    """

    metadata: ClassVar[dict[str, Any]] = {"name": "uav_iscc_v0", "render_modes": []}

    def __init__(
        self,
        params: EnvSpec | None = None,
        scenario: str = "default",
        seed: int | None = None,
    ) -> None:
        """Build from `params`, or else the named preset `scenario` (`uav_iscc.scenarios`)."""
        if params is not None and scenario != "default":
            raise ValueError(f"pass params or scenario, not both (scenario = {scenario!r})")
        self.params: EnvSpec = params if params is not None else scenarios.get(scenario)
        p = self.params
        self.render_mode = None
        K, M = p.num_mus, p.num_uavs
        self.mu_agents = [f"mu_{k}" for k in range(K)]
        self.uav_agents = [f"uav_{m}" for m in range(M)]
        self.possible_agents = self.mu_agents + self.uav_agents
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.mu_agents)}
        self._index.update({a: i for i, a in enumerate(self.uav_agents)})

        # Every space comes from the env's modules (`observations.flat_observation_space`,
        # `mdp.action_space`).
        mu_box, uav_box = observations.flat_observation_space(p)
        self._mu_bounds, self._uav_bounds = (mu_box.low, mu_box.high), (uav_box.low, uav_box.high)
        mu_act, uav_act = mdp.action_space(p)
        self.observation_spaces: dict[str, spaces.Space] = {}
        self.action_spaces: dict[str, spaces.Space] = {}
        for i, a in enumerate(self.mu_agents):
            self.observation_spaces[a] = to_gymnasium(mu_box, i)
            self.action_spaces[a] = to_gymnasium(mu_act, i)
        for i, a in enumerate(self.uav_agents):
            self.observation_spaces[a] = to_gymnasium(uav_box, i)
            self.action_spaces[a] = to_gymnasium(uav_act, i)
        self.state_space = spaces.Box(
            np.concatenate([mu_box.low.reshape(-1), uav_box.low.reshape(-1)]),
            np.concatenate([mu_box.high.reshape(-1), uav_box.high.reshape(-1)]),
            dtype=np.float32,
        )

        if seed is None:
            seed = int(np.random.SeedSequence().entropy % (2**32))
        self._key = jax.random.PRNGKey(_check_seed(seed))
        self._env_state: fenv.EnvState | None = None
        self._obs: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ spaces

    def observation_space(self, agent: str) -> spaces.Space:
        """The (cached) observation space of `agent`."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        """The (cached) action space of `agent`."""
        return self.action_spaces[agent]

    @property
    def env_state(self) -> fenv.EnvState | None:
        """The functional `EnvState` of the current slot (None before the first reset)."""
        return self._env_state

    # ------------------------------------------------------------------ API

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode; `options` is accepted and ignored."""
        if seed is not None:
            self._key = jax.random.PRNGKey(_check_seed(seed))
        self._key, sub = _split(self._key)
        obs, self._env_state = _reset(sub, self.params)
        self.agents = list(self.possible_agents)
        return self._obs_dict(obs), {a: {} for a in self.agents}

    def step(
        self, actions: dict[str, dict[str, Any]]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Play one slot with every live agent's action; see the class docstring."""
        if self._env_state is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over (all agents truncated); call reset()")
        acts = self._to_actions(actions)
        self._key, sub = _split(self._key)
        obs, self._env_state, rew, done, info = _step_env(sub, self._env_state, acts, self.params)
        rew_mu, rew_uav, done, mu_info, uav_info = jax.device_get(
            (
                rew.mu,
                rew.uav,
                done,
                {k: info[k] for k in MU_INFO_KEYS},
                {k: info[k] for k in UAV_INFO_KEYS},
            )
        )
        done = bool(done)
        agents = self.agents
        obs_d = self._obs_dict(obs)
        rewards = {a: float(rew_mu[i]) for i, a in enumerate(self.mu_agents)}
        rewards.update({a: float(rew_uav[i]) for i, a in enumerate(self.uav_agents)})
        infos = {a: _scalars(mu_info, i) for i, a in enumerate(self.mu_agents)}
        infos.update({a: _scalars(uav_info, i) for i, a in enumerate(self.uav_agents)})
        terminations = dict.fromkeys(agents, False)
        truncations = dict.fromkeys(agents, done)
        if done:
            self.agents = []
        return obs_d, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state S = all observations concatenated (`observations.global_state`)."""
        if self._obs is None:
            raise RuntimeError("call reset() before state()")
        return np.concatenate([self._obs[0].reshape(-1), self._obs[1].reshape(-1)])

    def render(self) -> None:
        """No render modes."""
        return None

    def close(self) -> None:
        """Nothing to release."""

    # ------------------------------------------------------------------ helpers

    def _obs_dict(self, obs: observations.Observations) -> dict[str, np.ndarray]:
        mu, uav = jax.device_get(_flat(obs))
        mu = np.clip(np.asarray(mu, np.float32), *self._mu_bounds)
        uav = np.clip(np.asarray(uav, np.float32), *self._uav_bounds)
        self._obs = (mu, uav)
        out = {a: mu[i].copy() for i, a in enumerate(self.mu_agents)}
        out.update({a: uav[i].copy() for i, a in enumerate(self.uav_agents)})
        return out

    def _to_actions(self, actions: dict[str, dict[str, Any]]) -> fenv.Actions:
        """Validate the action dict and stack it into the functional `Actions`."""
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions)}")
        unknown = sorted(set(actions) - set(self.agents), key=str)
        if unknown:
            raise ValueError(f"actions given for unknown or dead agent(s) {unknown}")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"no action for live agent(s) {missing}; every live agent must act")
        p = self.params
        K, M = p.num_mus, p.num_uavs
        assoc = np.zeros(K, np.int32)
        rho = np.zeros(K, np.float32)
        eta = np.zeros(K, np.float32)
        accel = np.zeros((M, 2), np.float32)
        cpu = np.zeros((M, K), np.float32)
        for a in self.mu_agents:
            act = _fields(a, actions[a], ("assoc", "rho", "eta"))
            i = self._index[a]
            assoc[i] = _integer(a, "assoc", act["assoc"], M)
            rho[i] = _box(a, "rho", act["rho"], (1,), 0.0, 1.0)[0]
            eta[i] = _box(a, "eta", act["eta"], (1,), 0.0, 1.0)[0]
        space = self.action_spaces[self.uav_agents[0]]["accel"]
        lo, hi = float(space.low[0]), float(space.high[0])
        for a in self.uav_agents:
            act = _fields(a, actions[a], ("accel", "cpu"))
            i = self._index[a]
            accel[i] = _box(a, "accel", act["accel"], (2,), lo, hi)
            cpu[i] = _box(a, "cpu", act["cpu"], (K,), 0.0, 1.0)
        return fenv.Actions(fenv.MUAction(assoc, rho, eta), fenv.UAVAction(accel, cpu))


def _scalars(info: dict[str, np.ndarray], i: int) -> dict[str, float | bool]:
    out: dict[str, float | bool] = {}
    for k, v in info.items():
        x = v[i]
        out[k] = bool(x) if v.dtype == np.bool_ else float(x)
    return out


def _fields(agent: str, action: Any, names: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(action, dict):
        raise ValueError(
            f"action for agent {agent!r} must be a dict with fields {list(names)}, "
            f"got {type(action).__name__}"
        )
    missing = [n for n in names if n not in action]
    extra = sorted(set(action) - set(names), key=str)
    if missing or extra:
        raise ValueError(
            f"action for agent {agent!r}: missing field(s) {missing}, unknown field(s) "
            f"{extra}; allowed fields: {list(names)}"
        )
    return action


def _integer(agent: str, field: str, value: Any, n_max: int) -> int:
    """An integer in 0..n_max (NaN, non-integers and out-of-range values rejected)."""
    allowed = f"an integer in 0..{n_max}"
    try:
        x = np.asarray(value)
    except Exception as e:  # pragma: no cover - exotic inputs
        raise ValueError(f"agent {agent!r}: field {field!r} = {value!r}; allowed: {allowed}") from e
    if x.size != 1 or not (np.issubdtype(x.dtype, np.number) or x.dtype == np.bool_):
        raise ValueError(f"agent {agent!r}: field {field!r} = {value!r}; allowed: {allowed}")
    v = x.reshape(()).item()
    if isinstance(v, float) and math.isnan(v):
        raise ValueError(f"agent {agent!r}: field {field!r} = nan is NaN; allowed: {allowed}")
    if isinstance(v, complex) or not math.isfinite(v) or v != math.floor(v) or not 0 <= v <= n_max:
        raise ValueError(
            f"agent {agent!r}: field {field!r} = {v!r} is out of range; allowed: {allowed}"
        )
    return int(v)


def _box(
    agent: str, field: str, value: Any, shape: tuple[int, ...], lo: float, hi: float
) -> np.ndarray:
    """A float array of `shape` (a scalar is accepted for shape (1,)) inside [lo, hi]."""
    allowed = f"[{lo:g}, {hi:g}]"
    try:
        x = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(
            f"agent {agent!r}: field {field!r} = {value!r} is not numeric; allowed: {allowed}"
        ) from e
    if x.shape == () and shape == (1,):
        x = x.reshape(1)
    if x.shape != shape:
        raise ValueError(
            f"agent {agent!r}: field {field!r} has shape {x.shape}, expected {shape} "
            f"with values in {allowed}"
        )
    for j, v in enumerate(x.reshape(-1)):
        where = field if shape == (1,) else f"{field}[{j}]"
        if math.isnan(v):
            raise ValueError(f"agent {agent!r}: field {where!r} = nan is NaN; allowed: {allowed}")
        if not lo <= v <= hi:
            raise ValueError(
                f"agent {agent!r}: field {where!r} = {v!r} is out of range; allowed: {allowed}"
            )
    return x.astype(np.float32)
