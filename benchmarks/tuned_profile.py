"""Where a `tuned` MAPPO update's time goes, on `default` (M = 5, K = 25).

    python benchmarks/tuned_profile.py [--repeats 5] [--preset tuned] [--scenario default]

Times, each jitted on its own and the median of --repeats calls after a first one:

* the whole update, its rollout alone (`Trainer.rollout`) and so the epochs (the rest);
* one rollout slot's pieces for the config's `num_envs` states, as the rollout calls them:
  the MU observation, the UAV observation (lagged and phase 2), the MU actor's sample
  (with `assoc = "sequential"` the association round), the teacher's labels, the critics'
  values, and the env step; each times `rollout_steps` for its share of a rollout (the
  teacher's times the slots it labels, `kickstart.labelled_slots`);
* XLA's FLOP count of the update and of the rollout (a loop's body counted once, so the
  rollout's is scaled by `rollout_steps` and the epochs' by epochs x minibatches; loops
  inside the rollout's body, the teacher's sweeps, stay counted once).

The pieces timed alone do not add up to the rollout exactly: inside the rollout's scan
XLA fuses across them.
"""

from __future__ import annotations

import argparse
import json
import os

import jax

from uav_iscc import env, evaluation, observations, presets, scenarios
from uav_iscc.algos import association, heads, kickstart, mappo, mappo_config


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--preset", default="tuned", choices=presets.NAMES)
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--algo", default="atb-mappo", choices=mappo_config.ALGOS)
    args = ap.parse_args()
    p = scenarios.get(args.scenario, **presets.design_overrides(args.preset))
    cfg = mappo.MAPPOConfig(**presets.train_overrides(args.preset, args.algo), algo=args.algo)
    tr = mappo.make_trainer(cfg, p)
    N, T = cfg.num_envs, cfg.rollout_steps
    runner = jax.jit(tr.init)(jax.random.PRNGKey(0))
    reps = args.repeats
    out: dict[str, float] = {"cores": os.cpu_count(), "num_envs": N, "rollout_steps": T}

    update, rollout = jax.jit(tr.update), jax.jit(tr.rollout)
    out["update_s"] = evaluation.median_wall_s(update, runner, reps=reps)
    out["rollout_s"] = evaluation.median_wall_s(rollout, runner, reps=reps)
    out["epochs_s"] = out["update_s"] - out["rollout_s"]
    bodies = cfg.epochs * cfg.num_minibatches
    up_flops = evaluation.xla_flops(update.lower(runner).compile())
    ro_flops = evaluation.xla_flops(rollout.lower(runner).compile())
    out["rollout_gflop"] = ro_flops * T / 1e9
    out["epochs_gflop"] = max(up_flops - ro_flops, 0.0) * bodies / 1e9
    out["env_steps_per_s"] = N * T / out["update_s"]

    w, states = runner.weights, runner.env_state
    key = jax.random.PRNGKey(1)
    v_mu_obs = jax.jit(jax.vmap(observations.mu_observation, in_axes=(0, None)))
    v_uav_obs = jax.jit(jax.vmap(observations.uav_observation, in_axes=(0, 0, None)))
    mu_obs = v_mu_obs(states, p)
    sample = jax.jit(lambda w, o, k: association.mu_sample(cfg, tr.nets, w, o, p, k))
    mu = sample(w["actor_mu"], mu_obs, key)
    mu_act = mappo.mu_action(cfg, mu.raw)
    uav_obs = v_uav_obs(states, mu_act, p)
    teach = jax.jit(kickstart.teacher(cfg, p))
    critics = jax.jit(lambda w, a, b, c: mappo.critic_values(tr.nets, cfg, w, a, b, c))
    uav_out = tr.nets.actor_uav.apply(w["actor_uav"], *heads.uav_inputs(cfg, uav_obs))
    uav = heads.uav_policy(cfg, uav_out, uav_obs.mus.served, key)
    actions = env.Actions(mu_act, mappo.uav_action(cfg, uav.raw, uav_obs, p))
    step = jax.jit(lambda k, s, a: env.batch_step_states(k, s, a, p))
    pieces = {
        "mu_observation": (v_mu_obs, states, p),
        "uav_observation_x2": (
            lambda s, a: (v_uav_obs(s, a, p), v_uav_obs(s, a, p)),
            states,
            mu_act,
        ),
        "mu_actor_sample": (sample, w["actor_mu"], mu_obs, key),
        "teacher_labels": (teach, states, mu_act, key, jax.numpy.bool_(True)),
        "critic_values": (critics, w, mu_obs, uav_obs, uav_obs),
        "env_step": (step, key, states, actions),
    }
    labelled = len(kickstart.labelled_slots(cfg))  # the slots the teacher labels
    out["labelled_slots"] = labelled
    for name, (f, *a) in pieces.items():
        slots = labelled if name == "teacher_labels" else T
        out[f"{name}_per_rollout_s"] = slots * evaluation.median_wall_s(f, *a, reps=reps)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
