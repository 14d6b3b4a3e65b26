"""The mechanism ladders of issue 21: when do memory, map knowledge, dynamics, tuning and budget matter?

Each ladder is data: a named list of :class:`Condition` (a label, the run-config overrides that
make it, the methods it trains), one *reference* condition the others are compared with, and the
scale its runs train at (:class:`LadderScale`). :func:`mechanism_specs` turns a ladder into
:class:`~unav_core.study.registry.spec.RunSpec` s of the existing run grid (no new training code);
:func:`mechanism_study` runs the missing ones and returns their evaluation episodes, which
:mod:`unav_core.report.tables.mechanism_tables` turns into a table and one sentence.

Scale (stated on every table by :func:`scale_statement`), from the profile's fields: its first
``Profile.ladder_seeds`` seeds, on its budget city alone (``Profile.ladders_on_budget_city``: the
``quick`` profile, × 3 seeds) or on all its cities with data (``paper``: × all seeds); every run at the
profile's training episodes (the paper's 10,000 in ``quick`` and ``paper``). Every condition of a
ladder trains at that one scale, so its comparison stays fair. A profile trains only the ladders of
its ``Profile.ladders`` (:func:`ladder_runs`); the others are listed with their size and where they run. The budget
ladder is the budget curve (``budget`` runs, :func:`~unav_core.study.runs.kinds.budget_specs`) at the
profile's budget. A smaller crop of the city (issue 21 suggests 2.5 km) is *not* possible
here: the study area is a property of the profile (``Profile.radius_m``), not an override.

The dynamics ladder's rate levels re-sample a world's events at multiplied rates (run-config
section ``events``, :class:`~unav_core.world_building.EventRates`) on the same task set; its
planners run in the per-step conditions (a time cost changes no planner's route).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from ..grid.runner import grid_workers, load_results, run_grid
from ..registry.methods import ENGINEERED, get_method
from ..registry.overrides import build_configs
from ..registry.spec import RunSpec
from ..runs.kinds import budget_city, budget_specs, run_spec
from ..runs.worlds import Study, get_study

ORACLE_RUNG_PREFIX = "oracle information:"
"""How the information ladder labels its privileged rung: an upper bound on what more information could
give, never a method (no method's settings and no table of the paper's may switch it on)."""
VALIDATION_PER_SCENARIO = 10
"""Training tasks per scenario the fair-baselines ladder keeps out of training to select its
configurations on (60 of the city's training tasks; a few per cent of them in every profile)."""
RATE_LEVELS = ((1.0, 1.0), (3.0, 10.0), (10.0, 30.0))
"""The dynamics ladder's (obstacle, closure) rate multipliers (issue 21: today's, ×3 / ×10, ×10 / ×30),
:class:`~unav_core.world_building.EventRates`."""
TIME_COST_PER_S = 0.005
"""``reward.time_cost_per_s`` of the dynamics ladder: the step cost (0.05) per 10 s, so a typical
road (10–20 s) costs once or twice a step; chosen from the reward's own scale, not from results."""


@dataclass(frozen=True)
class Condition:
    """One rung of a ladder.

    Parameters
    ----------
    label
        How tables name it.
    overrides
        Run-config overrides (``{"section.field": value}``, :func:`~unav_core.study.registry.overrides.build_configs`).
    methods
        Method keys trained (or, for planners, evaluated) in this condition; empty: the ladder's.
    removes
        The one-switch deviation (``study.registry.deviations``) this rung takes out of the as-written
        model alone, if it is such a leave-one-out rung (:func:`leave_one_out_rung`).
    """

    label: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    methods: tuple[str, ...] = ()
    removes: str | None = None


@dataclass(frozen=True)
class Ladder:
    """A named list of conditions, the methods they train and the reference they are read against.

    Parameters
    ----------
    key, question
        File-stem name (``mechanism_<key>``) and the question the ladder answers.
    conditions
        The rungs; the first is the reference (today's settings unless stated).
    methods
        Methods of a condition that names none.
    kind
        ``"train_eval"`` (each condition trained and evaluated) or ``"budget"`` (the budget curve).
    compare_within
        The ladder compares only within itself (its conditions against its reference).
    contrast
        ``(a, b)``: also compare method ``a`` with method ``b`` within each condition that trains
        both (the memory ladder: the LSTM against the memoryless policy).
    select_on_validation
        Every condition keeps a validation split out of training
        (``sampler.validation_per_scenario``); each method's configuration is chosen on it
        (:func:`~unav_core.report.tables.mechanism_tables.selection_table`), never on the
        held-out tasks the tables report.
    """

    key: str
    question: str
    conditions: tuple[Condition, ...]
    methods: tuple[str, ...]
    kind: str = "train_eval"
    compare_within: bool = True
    contrast: tuple[str, str] | None = None
    select_on_validation: bool = False

    def __post_init__(self) -> None:
        labels = [c.label for c in self.conditions]
        if not labels or len(set(labels)) != len(labels):
            raise ValueError(f"ladder {self.key!r}: condition labels must be given and distinct, got {labels}")
        if self.kind not in ("train_eval", "budget"):
            raise ValueError(f"ladder {self.key!r}: kind must be 'train_eval' or 'budget', got {self.kind!r}")

    @property
    def reference(self) -> Condition:
        """The condition every other is compared with (the first)."""
        return self.conditions[0]

    def methods_of(self, condition: Condition) -> tuple[str, ...]:
        """Methods trained in ``condition``."""
        return condition.methods or self.methods


AS_WRITTEN = "proposed"
"""The reference of the leave-one-out ladders: the Proposed Method as the paper writes it."""

OPTIMISATION_FIELDS = ("ppo.schedule", "ppo.update_epochs", "ppo.episode_minibatch", "ppo.batch_size",
                       "ppo.rollout_steps", "ppo.learning_rate")
"""The settings that fix how many gradient steps a run takes per episode and how large: the
leave-one-out ladders never switch them, so a rung differs from its reference in what it learns
from, not in how much optimisation it gets (the old ``memory_length`` rung, ``bptt_steps = 0`` under
the rollout schedule, also cut 16 gradient steps per update to 4)."""


def _memory() -> Ladder:
    return Ladder("memory", "Does the as-written model's memory matter, and does its length?", (
        Condition("as written: whole-episode memory (Algorithm 1)"),
        Condition("8-step truncated BPTT", {"ppo.bptt_steps": 8}, removes="memory_length"),
        Condition("no memory (MLP core)", {"ppo.use_lstm": False}),
    ), (AS_WRITTEN,))


def _information() -> Ladder:
    return Ladder("information", "How much of the as-written model's success comes from what it sees?", (
        Condition("as written: one hop + position (Eq. 2) + local map"),
        Condition("one hop + position (no local map)", {"env.local_map": "none"}, removes="local_map"),
        Condition("one hop alone", {"env.local_map": "none", "env.observe_position": False}),
        Condition(f"{ORACLE_RUNG_PREFIX} + privileged remaining route length",
                  {"env.privileged_route_length": True}),
    ), (AS_WRITTEN,))


def _shaping() -> Ladder:
    return Ladder("shaping", "Does literal Eq. 5 shaping pay the agent to end early?", (
        Condition("as written: literal Eq. 5 (-tau d_geo every step)"),
        Condition("potential-based (Ng et al. 1999)", {"reward.shaping_mode": "potential"}, removes="shaping_form"),
        Condition("no shaping", {"reward.shaping_tau": 0.0}),
    ), (AS_WRITTEN,))


def _curriculum() -> Ladder:
    return Ladder("curriculum", "Does the curriculum help, and does its signal matter?", (
        Condition("as written: curriculum on Eq. 27's evaluation signal"),
        Condition("curriculum on the training episodes' signal", {"curriculum.signal": "training"},
                  removes="curriculum_signal"),
        Condition("no curriculum (uniform goals)", {"sampler.kind": "uniform"}),
    ), (AS_WRITTEN,))


NO_LEAVE_ONE_OUT_RUNG: dict[str, str] = {
    "state_position": "no rung: the information ladder takes Eq. 2's position away only with the local map "
                      "(its 'one hop alone')",
    "update_schedule": "no rung: the schedule fixes how much a run optimises (OPTIMISATION_FIELDS), which no "
                       "leave-one-out rung switches",
}
"""Why a one-switch deviation has no leave-one-out rung (every other names its rung by ``Condition.removes``)."""


def _dynamics() -> Ladder:
    planners = ("astar", "astar_replan")
    learners = ("proposed", "no_lstm", "no_curriculum")
    conditions = []
    for obstacles, closures in RATE_LEVELS:
        rates = ({} if (obstacles, closures) == (1.0, 1.0) else
                 {"events.obstacle_multiplier": obstacles, "events.closure_multiplier": closures})
        level = f"obstacles x{obstacles:g}, closures x{closures:g}" if rates else "today's rates"
        conditions += [Condition(f"{level}, per-step reward", rates, learners + planners),
                       Condition(f"{level}, + time cost", {**rates, "reward.time_cost_per_s": TIME_COST_PER_S})]
    return Ladder("dynamics", "Where, as obstacles and closures grow and time costs, does static A* fall below "
                  "the learners?", tuple(conditions), learners, contrast=("proposed", "astar"))


def _fair_baselines() -> Ladder:
    held = {"sampler.validation_per_scenario": VALIDATION_PER_SCENARIO}
    grid = [(lr, ent) for lr in (1e-4, 1e-3) for ent in (0.003, 0.03)]  # around the defaults 3e-4, 0.01
    ppo = tuple(Condition(f"PPO-family lr {lr:g}, ent {ent:g}",
                          {**held, "ppo.learning_rate": lr, "ppo.ent_coef": ent}, ("ppo", "ppo_lstm", ENGINEERED))
                for lr, ent in grid)
    sac = tuple(Condition(f"SAC lr {lr:g}, target entropy x{te:g}",
                          {**held, "sac.learning_rate": lr, "sac.target_entropy_scale": te}, ("sac",))
                for lr in (1e-4, 1e-3) for te in (0.2, 0.8))
    return Ladder("fair_baselines", "Is SAC worst at the same small tuning budget as every learner?",
                  (Condition("defaults", held),) + ppo + sac, ("ppo", "ppo_lstm", ENGINEERED, "sac"),
                  select_on_validation=True)


def _budget() -> Ladder:
    return Ladder("budget", "Where does each method plateau, per episode and per env step?",
                  (Condition("budget curve"),), (ENGINEERED, "proposed", "ppo", "ppo_lstm"), kind="budget",
                  compare_within=False)


LADDERS: dict[str, Ladder] = {lad.key: lad for lad in (_memory(), _information(), _shaping(), _curriculum(),
                                                       _dynamics(), _fair_baselines(), _budget())}
"""The ladders, by key: four leave-one-out ladders from the as-written model (memory, information, shaping,
curriculum: each rung one component switched, :data:`OPTIMISATION_FIELDS` never), the dynamics ladder,
the fair-baselines ladder and the budget curve."""


def leave_one_out_rung(deviation: str) -> tuple[Ladder, Condition] | str:
    """The ladder and rung that take the one-switch ``deviation`` alone out of the as-written model
    (``Condition.removes``), or why there is none (:data:`NO_LEAVE_ONE_OUT_RUNG`)."""
    for ladder in LADDERS.values():
        for condition in ladder.conditions:
            if condition.removes == deviation:
                return ladder, condition
    return NO_LEAVE_ONE_OUT_RUNG[deviation]


def get_ladder(key: str) -> Ladder:
    """The ladder ``key``; ``KeyError`` naming the known ones otherwise."""
    if key not in LADDERS:
        raise KeyError(f"unknown mechanism ladder {key!r}; known: {', '.join(LADDERS)}")
    return LADDERS[key]


# -------------------------------------------------------------------------------------- scale
@dataclass(frozen=True)
class LadderScale:
    """Where and how long a ladder's runs train (the same for all its conditions)."""

    cities: tuple[str, ...]
    seeds: tuple[int, ...]
    episodes: int
    """Training episodes per run (the budget ladder: its longest curve)."""


def ladder_scale(study: Study, ladder: Ladder, *, cities: Sequence[str] | None = None) -> LadderScale:
    """The scale of ``ladder`` in ``study`` (module docstring); ``cities`` replaces the scale's
    cities (train-eval ladders; each must have data).

    Raises
    ------
    ValueError
        If the study has no city with data, a given city has none, or fewer seeds than ``Profile.min_seeds``.
    """
    prof = study.profile
    missing = [c for c in cities or () if c not in study.cities]
    if missing:
        raise ValueError(f"mechanism ladder {ladder.key!r}: {', '.join(missing)} has no data in the {study.name!r} "
                         f"study (available: {', '.join(study.cities)})")
    if not study.cities:
        raise ValueError(f"mechanism ladder {ladder.key!r}: the {study.name!r} study has no city with data")
    if ladder.kind == "budget":
        return LadderScale((budget_city(study),), tuple(prof.seeds[:prof.budget_seeds]), prof.budget_episodes)
    seeds = tuple(prof.seeds[:prof.ladder_seeds])  # [:None]: every seed
    if len(seeds) < prof.min_seeds:
        raise ValueError(f"mechanism ladder {ladder.key!r}: needs at least {prof.min_seeds} seeds, the {study.name!r} "
                         f"profile has {list(prof.seeds)}")
    cities = tuple(cities) if cities else (budget_city(study),) if prof.ladders_on_budget_city else study.cities
    return LadderScale(cities, seeds, prof.train_episodes)


def ladder_runs(study: Study, key: str) -> bool:
    """Whether ``study``'s profile trains the ladder ``key`` (its ``Profile.ladders``; ``None``: every ladder)."""
    get_ladder(key)
    return study.profile.ladders is None or key in study.profile.ladders


def ladder_conditions(study: Study, ladder: Ladder) -> tuple[Condition, ...]:
    """The conditions ``study`` runs: the first ``Profile.ladder_conditions`` (``None``: all)."""
    return ladder.conditions[:study.profile.ladder_conditions]


def scale_statement(study: Study, ladder: Ladder, *, cities: Sequence[str] | None = None) -> str:
    """One line for every table: profile, cities, seeds, episodes per run, study area."""
    s = ladder_scale(study, ladder, cities=cities)
    area = f"{study.profile.radius_m:g} m radius" if study.profile.radius_m else "the registry's city cores"
    what = "budget curve to" if ladder.kind == "budget" else "trained"
    shown = len(ladder_conditions(study, ladder))
    subset = f" ({shown} of {len(ladder.conditions)} conditions)" if shown < len(ladder.conditions) else ""
    return (f"Scale: profile {study.name!r}{subset}, {', '.join(s.cities)}, seeds {list(s.seeds)}, "
            f"{what} {s.episodes:,} episodes per run, study area {area}; every condition at this scale.")


# -------------------------------------------------------------------------------------- specs
def condition_overrides(study: Study, ladder: Ladder, condition: Condition, method: str, *,
                        overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The overrides of one (condition, method) run: ``overrides`` (every run's), then the
    condition's, plus the ladder's episode budget where it differs from the profile's (learners only)."""
    out = {**(overrides or {}), **condition.overrides}
    episodes = ladder_scale(study, ladder).episodes
    if ladder.kind == "train_eval" and get_method(method).learned and episodes != study.profile.train_episodes:
        out["train.total_episodes"] = episodes
    return out


def mechanism_specs(study: Study, ladder: Ladder | str, *, cities: Sequence[str] | None = None,
                    overrides: Mapping[str, Any] | None = None) -> list[RunSpec]:
    """The runs of ``ladder``: every condition × its methods × the scale's cities and seeds
    (planners evaluated with ``plan_eval``; the budget ladder through
    :func:`~unav_core.study.runs.kinds.budget_specs`, on its own city). ``overrides`` go to every run
    under the condition's own. Every spec's overrides are validated.

    Raises
    ------
    ValueError
        If a condition's override names no config field or a value its config rejects.
    """
    ladder = get_ladder(ladder) if isinstance(ladder, str) else ladder
    if ladder.kind == "budget":
        return budget_specs(study, ladder.methods, overrides=overrides)
    scale = ladder_scale(study, ladder, cities=cities)
    specs = []
    for cond in ladder_conditions(study, ladder):
        for method in ladder.methods_of(cond):
            m = get_method(method)
            run_overrides = condition_overrides(study, ladder, cond, method, overrides=overrides)
            build_configs(m, study.profile, overrides=run_overrides)  # validates every key and value
            kind = "train_eval" if m.learned else "plan_eval"
            seeds = scale.seeds if m.learned else scale.seeds[:1] if m.seeds == "one" else scale.seeds
            specs += [RunSpec(kind, method, city, int(s), study.scenario_keys, study.name, run_overrides)
                      for city in scale.cities for s in seeds]
    return specs


def condition_of(ladder: Ladder, study: Study, episodes: pd.DataFrame, *,
                 overrides: Mapping[str, Any] | None = None) -> pd.Series:
    """Label of the condition each episode of ``load_results(mechanism_specs(...))`` belongs to
    (read back from its run's overrides; None for an episode of no condition)."""
    label = {}
    for cond in ladder.conditions:
        for method in ladder.methods_of(cond):
            run_overrides = condition_overrides(study, ladder, cond, method, overrides=overrides)
            label[(method, json.dumps(run_overrides, sort_keys=True))] = cond.label
    keys = zip(episodes["method"], episodes["overrides"])
    return pd.Series([label.get(k) for k in keys], index=episodes.index, name="condition")


def mechanism_study(profile: str, ladder: Ladder | str, *, cities: Sequence[str] | None = None,
                    overrides: Mapping[str, Any] | None = None, workers: int | None = None,
                    executor: str = "local", address: str | None = None, progress: bool = True) -> pd.DataFrame:
    """Run the missing runs of ``ladder`` for ``profile``'s study (``cities``, ``overrides``: as
    in :func:`mechanism_specs`) and return their evaluation episodes with a ``condition`` column.

    Raises
    ------
    unav_core.study.grid.runner.GridError
        If a run failed (its error is recorded; the next call retries it).
    """
    study = get_study(profile)
    study.prepare()
    lad = get_ladder(ladder) if isinstance(ladder, str) else ladder
    specs = mechanism_specs(study, lad, cities=cities, overrides=overrides)
    run_grid(specs, run_spec, workers=grid_workers(study.profile, workers, executor), progress=progress,
             executor=executor, address=address).raise_on_failure()
    episodes = load_results(specs)
    return episodes.assign(condition=condition_of(lad, study, episodes, overrides=overrides))


def ladder_sizes(study: Study, ladders: Sequence[str] = tuple(LADDERS)) -> pd.DataFrame:
    """Runs and episodes per run of each ladder in ``study`` (what the notebook will train)."""
    rows = []
    for key in ladders:
        lad = get_ladder(key)
        specs = mechanism_specs(study, lad)
        s = ladder_scale(study, lad)
        rows.append({"ladder": key, "conditions": len(ladder_conditions(study, lad)), "runs": len(specs),
                     "trained_runs": sum(get_method(sp.method).learned for sp in specs),
                     "episodes_per_run": s.episodes, "cities": len(s.cities), "seeds": len(s.seeds)})
    return pd.DataFrame(rows)
