"""The experiments declared as data: one `Figure` per paper figure or table of Sec. IV
(`FIGURES`), and the studies of docs/learning.md, the ablation and the ranking (`STUDIES`).

A figure is a grid of trials (method x sweep point x variant x seed), a kind of plot and
the trend the paper (or our study) states, written as checks (`Trend`) that the report
evaluates on our numbers. A `Trial` is one training run plus its evaluation (learned
methods) or one evaluation (heuristic schemes). Trials are identified by a hash of
everything that determines their result except the seed, so figures that need the same
run share it.

Budgets: `paper` is Table III's training length (300 episodes of 200 slots, 10
environments per update); `quick` is a smoke-test budget sized so that `--figure all`
finishes in minutes on two cores. Sweep points are listed per budget; docs/reproduction.md
says why they were chosen.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

import jax

from uav_iscc import algos, presets, runtime, scenarios
from uav_iscc.algos import registry
from uav_iscc.design import EnvSpec
from uav_iscc.experiments import ablation

LEARNED = registry.ALGOS  # atb-mappo, beta-mappo, pure-mappo, maddpg
# A trial is evaluated on the first episodes of an episode set (`seeds`): the test set for
# reported results (every figure of Sec. IV, the ranking), the validation set for design
# choices (the ablation). Every method and seed of a figure meets the same episodes.
EVAL_SPLIT = "test"


@dataclasses.dataclass(frozen=True)
class Budget:
    """Training and evaluation length of one reproduction."""

    name: str
    mappo: dict[str, Any]  # MAPPOConfig overrides
    maddpg: dict[str, Any]  # MADDPGConfig overrides
    eval_episodes: int
    seeds: int  # default number of seeds
    # Seeds of a learned method at the base point (the `default` scenario as it is), where
    # the figures meet and the headline claims are made: at least this many, whatever
    # --seeds says (0: --seeds).
    base_seeds: int = 0
    own_length_presets: tuple[str, ...] = ()  # presets whose own total_steps this keeps
    # XLA flags its trials run under; part of every trial's identity. A short budget's time
    # is mostly compiling: its MAPPO trainings take least time at LLVM -O0
    # (runtime.FAST_COMPILE_FLAGS), and MADDPG's trainings (hundreds of gradient steps)
    # and the heuristics' evaluations, which run longer than they compile, at -O1
    # (runtime.BALANCED_COMPILE_FLAGS; BENCHMARKS.md, "Reproduction, quick budget").
    xla_flags: tuple[str, ...] = ()
    heuristic_xla_flags: tuple[str, ...] = ()
    maddpg_xla_flags: tuple[str, ...] | None = None  # None: xla_flags

    def own(self, algo: str, preset: str = "paper") -> dict[str, Any]:
        """This budget's trainer overrides for `algo` (on-policy or replay) under `preset`."""
        mine = dict(self.maddpg if registry.uses_replay(algo) else self.mappo)
        if preset in self.own_length_presets:
            mine.pop("total_steps", None)
        return mine

    def train_overrides(self, algo: str, preset: str = "paper") -> dict[str, Any]:
        """The preset's trainer overrides, then this budget's (`own`)."""
        return {**presets.train_overrides(preset, algo), **self.own(algo, preset)}


BUDGETS: dict[str, Budget] = {
    # Table III: Mte = 300 episodes x Epl = 200 slots = 60,000 env steps; the tuned preset
    # keeps its own length (docs/learning.md).
    "paper": Budget(
        "paper", {"total_steps": 60_000}, {"total_steps": 60_000}, 20, 3, 5, ("tuned",)
    ),
    # Pipeline check: ~10 short updates; the learned policies are far from converged.
    "quick": Budget(
        "quick",
        {"num_envs": 4, "rollout_steps": 50, "total_steps": 2_000, "epochs": 2,
         "num_minibatches": 1},
        # MADDPG's rollout: 48 slots, which the tuned preset's train_every 4 divides
        {"num_envs": 4, "rollout_steps": 48, "total_steps": 2_000, "warmup_steps": 400,
         "buffer_size": 5_000, "batch_size": 128},
        2,
        2,
        xla_flags=runtime.FAST_COMPILE_FLAGS,
        heuristic_xla_flags=runtime.BALANCED_COMPILE_FLAGS,
        maddpg_xla_flags=runtime.BALANCED_COMPILE_FLAGS,
    ),
    # Install check and tests: a handful of tiny updates.
    "smoke": Budget(
        "smoke",
        {"num_envs": 2, "rollout_steps": 20, "total_steps": 80, "epochs": 2,
         "num_minibatches": 1},
        {"num_envs": 2, "rollout_steps": 20, "total_steps": 80, "warmup_steps": 40,
         "buffer_size": 200, "batch_size": 32},
        1,
        1,
        xla_flags=runtime.FAST_COMPILE_FLAGS,  # the tests' flags (tests/conftest.py)
        heuristic_xla_flags=runtime.FAST_COMPILE_FLAGS,
    ),
}  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Trial:
    """One run: `method` (a learned algorithm or a heuristic policy) on a scenario point."""

    method: str
    scenario: str
    env: tuple[tuple[str, Any], ...]  # model or design fields by name (design.spec), sorted
    seed: int
    budget: str
    preset: str = "paper"
    # Trainer overrides, sorted by name, applied last (after the preset and the budget).
    train: tuple[tuple[str, Any], ...] = ()
    split: str = EVAL_SPLIT  # the episode set it is evaluated on
    episodes: int = 0  # evaluation episodes; 0: the budget's

    @property
    def learned(self) -> bool:
        return registry.is_learned(self.method)

    @property
    def eval_episodes(self) -> int:
        return self.episodes or BUDGETS[self.budget].eval_episodes

    def env_params(self) -> EnvSpec:
        env = {**presets.design_overrides(self.preset), **dict(self.env)}
        return scenarios.get(self.scenario, **env)

    def train_config(self) -> Any:
        overrides = BUDGETS[self.budget].train_overrides(self.method, self.preset)
        return algos.make_config(self.method, **{**overrides, **dict(self.train)})

    def spec(self) -> dict[str, Any]:
        """Everything that determines the result, except the seed: the resolved
        environment and trainer configs (after scenario, preset, budget, sweep point and
        variant), the evaluation and the XLA flags. `config_hash` is its digest."""
        doc: dict[str, Any] = {
            "method": self.method,
            "env": dataclasses.asdict(self.env_params()),
            "eval_episodes": self.eval_episodes,
            "eval_split": self.split,
            "xla_flags": list(self.xla_flags),
        }
        if self.learned:
            doc["train"] = dataclasses.asdict(self.train_config())
        return doc

    @property
    def xla_flags(self) -> tuple[str, ...]:
        """The XLA flags this trial runs under (`Budget`)."""
        b = BUDGETS[self.budget]
        if not self.learned:
            return b.heuristic_xla_flags
        if registry.uses_replay(self.method) and b.maddpg_xla_flags is not None:
            return b.maddpg_xla_flags
        return b.xla_flags

    @property
    def config_hash(self) -> str:
        return _digest(self.spec())

    @property
    def trial_id(self) -> str:
        return f"{self.method}-{self.scenario}-{self.config_hash}-s{self.seed}"

    @property
    def run_id(self) -> str:
        """The name of this trial's training run: its `trial_id` with the trainer's
        evaluation-only fields at their defaults (`registry.EVAL_ONLY`), so that trials
        that differ only in how they evaluate (the ablation's deterministic point) share
        one run. A trial with those fields at their defaults has its own id."""
        doc = self.spec()
        if self.learned:
            doc["train"] = dataclasses.asdict(registry.training_config(self.train_config()))
        return f"{self.method}-{self.scenario}-{_digest(doc)}-s{self.seed}"

    @property
    def shape_key(self) -> tuple:
        """Trials with the same key share compiled code, and trials of one training run
        (`run_id`) have the same key: method, budget, preset, the params' static fields
        (their pytree structure, what a jit cache keys on) and the training config's
        compile key."""
        compiled = None
        if self.learned:
            compiled = registry.training_config(self.train_config()).compile_key()
        return (
            self.method,
            self.budget,
            self.preset,
            jax.tree_util.tree_structure(self.env_params()),
            compiled,
        )


def _digest(doc: dict[str, Any]) -> str:
    blob = json.dumps(doc, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


@dataclasses.dataclass(frozen=True)
class Trend:
    """One claim of the paper, checked on our aggregate numbers by the report
    (`checks.check`; its verdict is "yes", "**no**", "tie" or "n/a" for no data).

    kind, for each of `methods` (default: the figure's) unless said otherwise; "the
    points" are a sweep's x values ascending, or a study's variants as declared; a 95 %
    interval is `stats.difference_interval`'s, of a difference of means over seeds:
    - "increases" / "decreases": the mean over seeds moves in the stated direction at
      every step between adjacent points; with `significant` each step's interval must
      also exclude 0, else a tie. The evidence names the first failing step.
    - "lowest" / "highest": the first method's mean beats every other's (`methods[1:]`,
      or else the figure's others) at every point (a sweep's x values, the end of
      training: each seed's mean over the last fifth of its curve, or the seeds of a
      ranking), and the interval of each difference excludes 0; beaten in the means is a
      fail, an interval holding 0 a tie. With one seed the interval is the point.
    - "rises": the mean curve's last fifth above its first fifth.
    - "converges": the spread over seeds in the last fifth below that in the first.
    - "equals": the mean within 10 % of `target(x)` at every point.
    - "faster": the first method's mean curve reaches 90 % of the way from its first value
      to its final value (the mean of its last fifth) in fewer env steps than each other
      method's (`checks.convergence_step`); as many steps is a tie.
    - "convex": the slopes between adjacent points grow at every step (growth faster at
      larger x).
    - "gap_widens" / "gap_narrows": the gap |mean of m - mean of the first method| grows /
      shrinks at every step between adjacent points, for each other method m.
    - "level": a study's variant named `target` against its last one (each of `methods`),
      on a cost: its mean at most `tolerance` (a fraction of the last one's mean) above,
      a tie where only the 95 % interval of the difference reaches that far (the budget
      study: the preset's length against twice as long).
    - "hovers": in each scenario of the figure, the UAVs end near the MUs they are
      nearest to (`checks.hover_distance` within `checks.hover_threshold`; Fig. 11).
    """

    text: str
    kind: str
    metric: str
    methods: tuple[str, ...] = ()
    target: str = ""  # "x_times_M": x times the number of UAVs (Fig. 8); "level": a variant
    significant: bool = False  # "increases" / "decreases": each step beyond the seeds
    tolerance: float = 0.0  # "level": the allowed excess, a fraction of the reference


# The kinds of docs/learning.md's studies (`STUDIES`): a table of their rows (variants, or
# else methods) beside those rows' training curves; their statement is ours, not the paper's.
STUDY_KINDS = ("ablation", "ranking", "budget")


@dataclasses.dataclass(frozen=True)
class Variant:
    """A named row of a figure: EnvSpec and trainer overrides on top of its preset (the
    ablation's rows). A budget's trainer fields win over a variant's, as over a preset's,
    so a short budget shortens every row alike."""

    name: str
    env: dict[str, Any] = dataclasses.field(default_factory=dict)
    train: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Figure:
    """A declared experiment: which trials, which plot, which trends."""

    id: str
    title: str
    # "curves" | "sweep" | "seeds" | "trajectories" | "cost" (Sec. IV); "ablation" (a table
    # of its variants, mean +- std over seeds) | "ranking" (a table of its methods with 95 %
    # intervals, and the differences of means of `comparisons`) | "budget" (the ablation's
    # table for each of its methods)
    kind: str
    methods: tuple[str, ...]
    metrics: tuple[str, ...]
    paper_trend: str  # the paper's statement; for a study of `STUDIES`, ours
    trends: tuple[Trend, ...] = ()
    scenarios: tuple[str, ...] = ("default",)
    x: str = ""  # the swept model or design field
    points: dict[str, tuple] = dataclasses.field(default_factory=dict)  # budget -> x values
    x_label: str = ""
    log_x: bool = False
    max_seeds: int = 0  # 0: all seeds; else at most this many
    budget_methods: dict[str, tuple[str, ...]] = dataclasses.field(default_factory=dict)
    variants: tuple[Variant, ...] = ()  # rows, each of every method; () : one row, no name
    preset: str = ""  # the preset of every trial; "": the reproduction's --preset
    eval_split: str = EVAL_SPLIT
    eval_episodes: dict[str, int] = dataclasses.field(default_factory=dict)  # budget -> n
    # budget -> trainer overrides of every learned trial, after the budget's (a length)
    train: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)
    curves: tuple[str, ...] = ()  # kinds "ablation" / "ranking": training curves drawn
    comparisons: tuple[tuple[str, str], ...] = ()  # kind "ranking": (a, b): mean a - mean b

    @property
    def heading(self) -> str:
        """How the figure and the report name it: "Fig. <id>: <title>", Table I (kind
        "cost") "Table I: <title>", a study its title."""
        if self.kind in STUDY_KINDS:
            return self.title
        return f"Table I: {self.title}" if self.kind == "cost" else f"Fig. {self.id}: {self.title}"

    def methods_for(self, budget: str) -> tuple[str, ...]:
        """The methods run under `budget` (a budget may run a subset to save compiles)."""
        return self.budget_methods.get(budget, self.methods)

    def trials(self, budget: str, seeds: int, preset: str = "paper") -> list[Trial]:
        return [t for _, t in self.variant_trials(budget, seeds, preset)]

    def variant_trials(
        self, budget: str, seeds: int, preset: str = "paper"
    ) -> list[tuple[str, Trial]]:
        """(variant name, trial) of every trial ("" without variants), in declared order."""
        preset = self.preset or preset
        episodes = self.eval_episodes.get(budget, 0)
        out = []
        for scenario in self.scenarios:
            base = scenarios.get(scenario)
            for x in self.points.get(budget, (None,)):
                # The scenario's own value is the base point: no override, a shared trial.
                same = x is None or getattr(base, self.x) == x
                point = {} if same else {self.x: x}
                for v in self.variants or (Variant(""),):
                    env = tuple(sorted({**v.env, **point}.items()))
                    for method in self.methods_for(budget):
                        train = self._train(v, method, budget, preset)
                        out += [
                            (v.name, Trial(method, scenario, env, s, budget, preset, train,
                                           self.eval_split, episodes))
                            for s in range(self.seeds_of(method, scenario, env, budget, seeds))
                        ]  # fmt: skip
        return out

    def seeds_of(self, method: str, scenario: str, env: tuple, budget: str, seeds: int) -> int:
        """How many seeds `method` runs at one point. A heuristic scheme's result does not
        depend on the seed (every seed meets the same episodes), so it runs once; a learned
        method runs `seeds`, at least the budget's `base_seeds` at the base point, and at
        most `max_seeds`."""
        if not registry.is_learned(method):
            return 1
        if self.kind not in STUDY_KINDS and scenario == "default" and not env:
            seeds = max(seeds, BUDGETS[budget].base_seeds)
        return min(seeds, self.max_seeds) if self.max_seeds else seeds

    def _train(self, v: Variant, method: str, budget: str, preset: str) -> tuple:
        """A learned trial's trainer overrides: the variant's, less the fields the budget
        sets (`Budget.own`), then the figure's own for the budget."""
        if not registry.is_learned(method):
            return ()
        own = BUDGETS[budget].own(method, preset)
        train = dict(v.train)
        if "total_steps" in train:  # a length: `method`'s own schedules scale with it
            train = {**presets.length_overrides(preset, method, train["total_steps"]), **train}
        # A variant's fields that `method`'s trainer has.
        mine = {f.name for f in dataclasses.fields(registry.config_class(method))}
        fields = {k: val for k, val in train.items() if k not in own and k in mine}
        return tuple(sorted({**fields, **self.train.get(budget, {})}.items()))


_CONVERGENCE = "default: M = 5 UAVs, K = 25 MUs"
# The quick budget sweeps one learned scheme beside energy-min, not four: every new (K, M)
# point costs a trainer and an evaluation per scheme to trace and compile, about 25 s of
# CPU under the quick budget's flags, and compilation dominates a quick run on two cores.
_QUICK_SWEEP = ("atb-mappo", "energy-min")


def _learned_sweep(
    fid: str,
    title: str,
    metrics: tuple[str, ...],
    paper_trend: str,
    trend: Trend,
    lowest: Trend,
    extra: tuple[Trend, ...] = (),
    **sweep: Any,
) -> Figure:
    """Figs. 5-7: the four learned schemes and energy-min along one sweep; the paper's
    trend holds for every scheme (`trend`, and any of `extra` without methods) and
    ATB-MAPPO is the lowest of the learned ones (`lowest`, its methods set here)."""
    methods = (*LEARNED, "energy-min")
    every = tuple(t if t.methods else dataclasses.replace(t, methods=methods) for t in extra)
    return Figure(
        fid,
        title,
        "sweep",
        methods,
        metrics,
        paper_trend,
        (
            dataclasses.replace(trend, methods=methods),
            dataclasses.replace(lowest, kind="lowest", methods=LEARNED),
            *every,
        ),
        budget_methods={"quick": _QUICK_SWEEP},
        **sweep,
    )


_MAPPO = ("atb-mappo", "beta-mappo", "pure-mappo")


def _convergence_trends(metric: str) -> tuple[Trend, ...]:
    """Figs. 3-4, the paragraph on both: the rewards rise; ATB-MAPPO converges faster than
    Beta-MAPPO and ends higher than Pure-MAPPO; each MAPPO scheme converges faster and
    ends higher than MADDPG."""
    vs_maddpg = [
        t
        for m in _MAPPO
        for t in (
            Trend(f"{m} converges faster than MADDPG: \"significantly improved convergence "
                  "speed\"", "faster", metric, (m, "maddpg")),
            Trend(f"{m} ends above MADDPG: \"[significantly improved] rewards\"",
                  "highest", metric, (m, "maddpg")),
        )
    ]  # fmt: skip
    return (
        Trend('"the rewards of all schemes gradually ascend"', "rises", metric, LEARNED),
        Trend(
            '"ATB-MAPPO scheme exhibits a faster convergence rate than Beta-MAPPO"',
            "faster",
            metric,
            ("atb-mappo", "beta-mappo"),
        ),
        Trend(
            '"[ATB-MAPPO] achieves higher rewards than Pure-MAPPO"',
            "highest",
            metric,
            ("atb-mappo", "pure-mappo"),
        ),
        *vs_maddpg,
    )


_FIG34 = (
    "With the training steps the rewards of all schemes gradually ascend; ATB-MAPPO "
    "converges faster than Beta-MAPPO and achieves higher rewards than Pure-MAPPO; the "
    "on-policy MAPPO schemes show significantly improved convergence speed and rewards "
    "over the off-policy MADDPG."
)


FIGURES: dict[str, Figure] = {
    f.id: f
    for f in [
        Figure(
            "3",
            "MU reward during training (" + _CONVERGENCE + ")",
            "curves",
            LEARNED,
            ("charts/reward_mu",),
            _FIG34,
            _convergence_trends("charts/reward_mu"),
        ),
        Figure(
            "4",
            "UAV reward during training (" + _CONVERGENCE + ")",
            "curves",
            LEARNED,
            ("charts/reward_uav",),
            "As Fig. 3, for the UAV agents (the paper's paragraph covers both figures).",
            _convergence_trends("charts/reward_uav"),
        ),
        _learned_sweep(
            "5",
            "Weighted energy per slot against the number of MUs (M = 5)",
            ("weighted_energy_per_slot",),
            "An increase in the number of MUs brings a corresponding augmentation of the "
            "weighted energy; ATB-MAPPO outperforms the MADDPG and MAPPO-based schemes by a "
            "significant margin; as more MUs are added, the performance gap between adjacent "
            "settings tends to widen.",
            Trend(
                '"an increase in the number of MUs brings about a corresponding augmentation '
                'in the weighted energy consumption"',
                "increases",
                "weighted_energy_per_slot",
            ),
            Trend(
                '"ATB-MAPPO ... outperforming both the MADDPG and MAPPO-based schemes by a '
                'significant margin"',
                "lowest",
                "weighted_energy_per_slot",
            ),
            (
                Trend(
                    '"the performance gap between adjacent settings tends to widen": the '
                    "growth per MU grows with K",
                    "convex",
                    "weighted_energy_per_slot",
                ),
                Trend(
                    "ATB-MAPPO's margin over each learned scheme widens with K",
                    "gap_widens",
                    "weighted_energy_per_slot",
                    LEARNED,
                ),
            ),
            x="num_mus",
            points={"paper": (15, 20, 25, 30, 35), "quick": (15, 25, 35)},
            x_label="number of MUs K",
        ),
        _learned_sweep(
            "6",
            "Weighted energy per slot against the number of UAVs (K = 25)",
            ("weighted_energy_per_slot", "mu_energy_per_slot_J"),
            "With the growing number of UAVs the MUs' energy decreases noticeably (more edge "
            "CPU); the gap between the MADDPG and MAPPO-based schemes narrows with M; the "
            "proposed scheme consistently outperforms the benchmarks.",
            Trend(
                '"a noticeable decrease in the average weighted energy consumption of MUs" with M',
                "decreases",
                "mu_energy_per_slot_J",
                significant=True,
            ),
            Trend(
                '"the proposed scheme consistently outperforms the benchmark schemes"',
                "lowest",
                "weighted_energy_per_slot",
            ),
            (
                Trend(
                    '"the performance gap between the MADDPG and MAPPO-based schemes '
                    'gradually narrows with an increasing number of UAVs"',
                    "gap_narrows",
                    "weighted_energy_per_slot",
                    ("maddpg", *_MAPPO),
                ),
            ),
            x="num_uavs",
            points={"paper": (3, 4, 5, 6, 7), "quick": (3, 5, 7)},
            x_label="number of UAVs M",
        ),
        _learned_sweep(
            "7",
            "UAV energy per slot against the required radar rate R_min",
            ("uav_energy_per_slot_J",),
            "The UAVs' weighted energy increases with the required estimation rate (more "
            "time sensing, more flight); ATB-MAPPO keeps a significant gap to the MAPPO-based "
            "and MADDPG schemes.",
            Trend(
                '"the average weighted energy consumption increases with an increase in the '
                'required estimation information rate"',
                "increases",
                "uav_energy_per_slot_J",
            ),
            Trend(
                '"ATB-MAPPO ... maintaining a significant performance gap compared to '
                'MAPPO-based and MADDPG schemes"',
                "lowest",
                "uav_energy_per_slot_J",
            ),
            x="r_rad_min_bps",
            points={"paper": (1e4, 1.6e4, 2.2e4, 2.8e4, 3.4e4), "quick": (1e4, 2.2e4, 3.4e4)},
            x_label="required radar rate R_min (bit/s)",
        ),
        Figure(
            "8",
            "Total accuracy level (sum of radar rates) against the threshold R_min",
            "sweep",
            ("accuracy-max", "energy-min", "no-computation"),
            ("total_radar_rate_bps",),
            "Total accuracy grows with the threshold; accuracy-max is highest; the other two "
            "schemes (energy-min, without computation) sit at the sum of the thresholds "
            "(M R_min).",
            (
                Trend(
                    '"For all schemes, the total accuracy level increases as the minimum '
                    'accuracy threshold rises"',
                    "increases",
                    "total_radar_rate_bps",
                    ("accuracy-max", "energy-min", "no-computation"),
                ),
                Trend(
                    '"Across all minimum accuracy threshold settings, the accuracy '
                    'maximization scheme consistently achieves a higher total accuracy level"',
                    "highest",
                    "total_radar_rate_bps",
                    ("accuracy-max", "energy-min", "no-computation"),
                ),
                Trend(
                    '"In the other two schemes, the total accuracy level is equivalent and '
                    'equal to the sum of the minimum accuracy thresholds" (M x R_min)',
                    "equals",
                    "total_radar_rate_bps",
                    ("energy-min", "no-computation"),
                    target="x_times_M",
                ),
            ),
            x="r_rad_min_bps",
            points={"paper": (1e4, 1.6e4, 2.2e4, 2.8e4, 3.4e4), "quick": (1e4, 2.2e4, 3.4e4)},
            x_label="minimum accuracy threshold R_min (bit/s)",
        ),
        Figure(
            "9",
            "ATB-MAPPO convergence across training seeds",
            "seeds",
            ("atb-mappo",),
            ("charts/reward_mu", "charts/reward_uav"),
            "An initial discrepancy in reward values between training seeds; once "
            "convergence is achieved the rewards stabilize within similar ranges.",
            (
                Trend(
                    '"the agents with different seeds converge within the same range" (MU)',
                    "converges",
                    "charts/reward_mu",
                ),
                Trend(
                    '"the agents with different seeds converge within the same range" (UAV)',
                    "converges",
                    "charts/reward_uav",
                ),
            ),
        ),
        Figure(
            "10",
            "MU and UAV energy against the weight factor omega",
            "sweep",
            ("atb-mappo", "energy-min"),
            ("mu_energy_per_slot_J", "uav_energy_per_slot_J"),
            "An increase in omega leads to a gradual rise in the MUs' energy, while the "
            "UAVs' energy decreases.",
            (
                Trend(
                    '"an increase in omega leads to a gradual rise in the energy consumption '
                    'of MUs"',
                    "increases",
                    "mu_energy_per_slot_J",
                    ("atb-mappo", "energy-min"),
                ),
                Trend(
                    '"while the energy consumption of UAVs decreases"',
                    "decreases",
                    "uav_energy_per_slot_J",
                    ("atb-mappo", "energy-min"),
                ),
            ),
            x="omega",
            points={"paper": (1e-4, 3e-4, 1e-3, 3e-3, 1e-2), "quick": (1e-4, 1e-3, 1e-2)},
            x_label="weight factor omega",
            log_x=True,
        ),
        Figure(
            "11",
            "UAV trajectories of ATB-MAPPO in the four scenarios",
            "trajectories",
            ("atb-mappo",),
            (),
            "(a) The trained UAVs navigate closer to MUs, hovering near the crowded areas; "
            "(b) UAVs swiftly approach the spread-out MUs from the lower-left corner and "
            "serve their associated MUs; (c)-(d) the UAVs navigate towards regions with a "
            "higher concentration of MUs.",
            (
                Trend(
                    '"UAVs adeptly navigate closer to MUs, hovering near the crowded areas" '
                    '... "navigate towards regions with a higher concentration of MUs": each '
                    "UAV's last-fifth distance to its nearest MUs' centroid, mean over UAVs",
                    "hovers",
                    "uav_mu_distance_m",
                ),
            ),
            scenarios=("s1-random", "s2-fixed", "s3-random", "s4-fixed"),
            max_seeds=1,
        ),
        Figure(
            "table1",
            "Measured cost of training and of one decision",
            "cost",
            LEARNED,
            (),
            "ATB-MAPPO: O(Mte (Pec I^2 V + Epl sum_i (C_{i-1} C_i + C_i C_{i+1}))); at K = "
            "10, W = 8 the WMMSE-based and SCA-based algorithms cost 500 and 6.4e4 times "
            "as much, CNN-LSTM-Net about 20 times (Table I; ours: the formulas' ratios "
            "beside the measured cost).",
            max_seeds=1,
        ),
    ]
}


# The studies of docs/learning.md, run and reported as the figures are.
_ROW_CURVES = ("env/objective", "env/latency_violation", "env/radar_violation")
STUDIES: dict[str, Figure] = {
    f.id: f
    for f in [
        Figure(
            "ablation",
            "Ablation: from the `paper` preset to `tuned`, one change at a time "
            "(ATB-MAPPO, default)",
            "ablation",
            ("atb-mappo",),
            (
                "weighted_energy_per_slot",
                "latency_violation_pct",
                "radar_violation_pct",
                "mu_reward_per_slot",
                "uav_reward_per_slot",
            ),
            "Each row adds one group of the tuned preset's fields to the row above; from "
            "the paper's design to `tuned` the weighted energy and the late tasks fall, "
            "most of it at the structured actors and at the kickstart (docs/learning.md).",
            (
                Trend(
                    "weighted energy falls from `paper` to `tuned`",
                    "decreases",
                    "weighted_energy_per_slot",
                ),
                Trend(
                    "late tasks fall from `paper` to `tuned`", "decreases", "latency_violation_pct"
                ),
            ),
            variants=tuple(Variant(name, env, train) for name, env, train in ablation.rows()),
            preset="paper",  # the rows start from it; the last row is `tuned`
            eval_split="validation",  # a design tool: it never looks at the test set
            eval_episodes={"paper": 10},
            # Every row at the tuned preset's length (30 updates), as docs/learning.md's table.
            train={"paper": {"total_steps": presets.TUNED_MAPPO["total_steps"]}},
            curves=_ROW_CURVES,
        ),
        Figure(
            "ranking",
            "Ranking under `tuned`: the learned schemes beside the heuristics (default)",
            "ranking",
            (*LEARNED, "energy-min", "energy-min-le", "nearest-offload", "local-only"),
            ("weighted_energy_per_slot", "latency_violation_pct", "radar_violation_pct"),
            "The paper's order of the learned schemes: ATB-MAPPO, then Beta-MAPPO, "
            "Pure-MAPPO and MADDPG; every learner under the same `tuned` help.",
            (
                Trend(
                    "ATB-MAPPO lowest weighted energy of the learned schemes",
                    "lowest",
                    "weighted_energy_per_slot",
                    LEARNED,
                ),
                Trend(
                    "ATB-MAPPO fewest late tasks of the learned schemes",
                    "lowest",
                    "latency_violation_pct",
                    LEARNED,
                ),
            ),
            preset="tuned",
            eval_episodes={"paper": 50},  # the headline's test episodes
            curves=_ROW_CURVES,
            comparisons=(
                ("atb-mappo", "beta-mappo"),  # the critic
                ("beta-mappo", "pure-mappo"),  # the actor
                ("atb-mappo", "pure-mappo"),
                ("atb-mappo", "maddpg"),
            ),
        ),
    ]
}


def _length(steps: int) -> Variant:
    """The tuned preset at `steps` env steps, each trainer's schedules scaled with it
    (`presets.length_overrides`, applied per method by `Figure._train`)."""
    return Variant(f"{steps // 1000}k env steps", {}, {"total_steps": steps})


# The training lengths of the budget study; the middle one is the preset's.
LENGTHS = (24_000, presets.TUNED_MAPPO["total_steps"], 96_000)
# A length has converged when each scheme's held-out cost is within this fraction of its
# cost at the longest: Fig. 3's notion of convergence, "90 % of the final
# value" (docs/reproduction.md, "Budgets and sweep points").
CONVERGED = 0.10


def _level(method: str) -> Trend:
    """`method` at the preset's length within `CONVERGED` of the longest (kind "level")."""
    mid, last = _length(LENGTHS[1]).name, _length(LENGTHS[-1]).name
    text = f"{method}: {mid} within {100 * CONVERGED:.0f} % of {last}"
    return Trend(text, "level", "weighted_energy_per_slot", (method,), target=mid,
                 tolerance=CONVERGED)  # fmt: skip


STUDIES["budget"] = Figure(
    "budget",
    "Training length under `tuned`: each learned scheme at 24k, 48k and 96k env steps (default)",
    "budget",
    LEARNED,
    ("weighted_energy_per_slot", "latency_violation_pct", "radar_violation_pct"),
    "The reproduction's budget, the preset's 48k env steps, has converged: each learned "
    "scheme's held-out weighted energy is within 10 % of its value at twice the length "
    '(docs/reproduction.md, "Budgets and sweep points").',
    tuple(_level(m) for m in LEARNED),
    variants=tuple(_length(n) for n in LENGTHS),
    preset="tuned",
    eval_split="validation",  # a design choice: it never looks at the test set
    eval_episodes={"paper": 10},
    curves=_ROW_CURVES,
)


def select(figures: str) -> list[Figure]:
    """`"all"` (every figure of Sec. IV), one id of `FIGURES` or `STUDIES`, or a
    comma-separated list of ids."""
    if figures == "all":
        return list(FIGURES.values())
    known = {**FIGURES, **STUDIES}
    out = []
    for fid in figures.split(","):
        if fid not in known:
            raise ValueError(f"unknown figure {fid!r}; allowed: all, {', '.join(known)}")
        out.append(known[fid])
    return out


def plan(figures: list[Figure], budget: str, seeds: int, preset: str = "paper") -> list[Trial]:
    """The distinct trials of `figures`, grouped so trials sharing compiled code are adjacent."""
    if budget not in BUDGETS:
        raise ValueError(f"unknown budget {budget!r}; allowed: {', '.join(BUDGETS)}")
    if seeds < 1:
        raise ValueError(f"seeds = {seeds}; allowed: an integer >= 1")
    presets.design_overrides(preset)  # ValueError naming the presets
    seen: dict[str, Trial] = {}
    for f in figures:
        for t in f.trials(budget, seeds, preset):
            seen.setdefault(t.trial_id, t)
    return sorted(seen.values(), key=lambda t: (str(t.shape_key), t.trial_id))
