"""The study's runs: which runs a profile makes, and what one run does (train, then evaluate).

Run kinds (:data:`~unav_core.study.registry.spec.RunKind`; one function each in :data:`RUN_KIND_FUNCTIONS`)
------------------------------------------------------------------------------------------------
``train_eval``
    Train a learned method (:mod:`unav_core.study.registry.methods`) on one city's training tasks, then
    evaluate it on the held-out tasks of every scenario of that city; the methods of
    :data:`TRANSFER_METHODS` are also evaluated on every other available city (the transfer
    matrix). On the budget curve's city and seeds the run keeps snapshots at the profile's
    ``budget_checkpoints`` within its length. With ``sampler.validation_per_scenario`` it trains
    without its validation split and is evaluated on it too (``eval_set="validation"``).
``plan_eval``
    Evaluate a planner on the city's held-out tasks.
``loco``
    Leave one city out, as the paper means it: ONE model trained on all other available
    cities at once (:class:`~unav_core.env.multi.MultiWorldVectorEnv`), evaluated on the
    held-out city ``spec.city``.
``spatial``
    A spatial hold-out inside ``spec.city``: trained on tasks whose start and goal lie outside
    a held-out area of the city, evaluated on held-out tasks inside it (``eval_set``
    ``unseen_area``) and on as many outside it of the same scenario, difficulty level and about
    the same route length (``seen_area``); :func:`unav_core.tasks.holdout.spatial_split`.
``budget``
    Held-out success against training budget at the profile's ``budget_checkpoints``. Nothing is
    trained twice: the budgets within the main run's (the ``train_eval`` run of the same method,
    city, seed and overrides) are that run's own snapshots; only the episodes beyond it up to
    ``budget_episodes`` are trained, continuing the main run from its last checkpoint with its
    shaping schedule (``TrainConfig.schedule_episodes``).

Evaluation
----------
Every method is evaluated with its own reward and env configs (the r_{t−1} input of a
recurrent policy sees what it saw in training). The action mode is *greedy* — the most likely
valid action, as SB3's deterministic evaluation — for every learner; ``train_eval`` runs also
evaluate the stochastic policy (actions sampled, as in training) on their own city, reported as
a sensitivity column (``action_mode``). Planners are deterministic (``greedy``).

The world of a city (SUMO traffic, events, tasks) is built once with
:data:`~unav_core.world_building.WORLD_SEED`; seeds vary the learner and the episodes, not the city.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ...agents.astar import AStarPlanner, OraclePlanner, ReplanningAStar
from ...agents.ppo.config import PPOConfig
from ...agents.train import (
    Member,
    TrainConfig,
    TrainResult,
    load_snapshot,
    train,
    train_population,
)
from ...agents.train_evals import Evaluations, yardstick_tasks
from ...cache import cache_dir
from ...config import Profile
from ...env import NavVectorEnv, NavWorld
from ...env.multi import MultiWorldVectorEnv
from ...tasks.curriculum import CurriculumSampler, UniformSampler
from ...tasks.scenario_types import SCENARIOS
from ...tasks.tasksets import TaskSet
from ..grid.executors import Populations
from ..grid.runner import run_key
from ..registry.methods import Method, aliases, get_method, planner_methods, trained_methods
from ..registry.overrides import RunConfigs, build_configs
from ..registry.spec import RunKind, RunSpec
from .evaluate import evaluate_scenarios, held_out_tasks, run_episodes
from .health import run_health
from .worlds import Study, get_study

PLANNER_CLASSES = {"astar": AStarPlanner, "astar_replan": ReplanningAStar, "oracle": OraclePlanner}
"""The planner class of each planner builder of the method registry (:data:`~unav_core.study.registry.methods.PLANNER_KINDS`)."""

PROPOSED_METHOD = "proposed"
"""The paper's method: the one of the leave-one-city-out, spatial hold-out and budget-curve runs."""

TRANSFER_METHODS: tuple[str, ...] = (PROPOSED_METHOD,)
"""Methods whose ``train_eval`` runs are also evaluated on every other available city (the transfer matrix)."""


# ----------------------------------------------------------------------------- specs
def study_specs(study: Study, *, methods: tuple[str, ...] | None = None,
                overrides: Mapping[str, Any] | None = None) -> list[RunSpec]:
    """The main grid: every trained method and planner × available city × seed (``overrides``
    reach every run, e.g. ``{"ppo.learning_rate": 1e-4}``)."""
    methods = methods if methods is not None else trained_methods() + planner_methods()
    specs = []
    for city in study.cities:
        for key in methods:
            method = get_method(get_method(key).trained_as)
            if not trains_on(study, method, city):
                continue
            kind = "train_eval" if method.learned else "plan_eval"
            seeds = study.profile.seeds if method.seeds == "all" else study.profile.seeds[:1]
            specs += [RunSpec(kind, method.key, city, int(s), study.scenario_keys, study.name, dict(overrides or {}))
                      for s in seeds]
    return list(dict.fromkeys(specs))


def trains_on(study: Study, method: Method, city: str) -> bool:
    """Whether the main grid runs ``method`` on ``city``: Table 8's own ablations only on the profile's
    ``table8_cities`` (every method of another table on every city)."""
    cities = study.profile.table8_cities
    return cities is None or method.tables != {"table8"} or city in cities


def generalization_cities(study: Study) -> tuple[str, ...]:
    """The cities that leave-one-city-out and spatial hold-out runs hold out: the profile's
    ``generalization_cities`` that have data (every city with data by default)."""
    wanted = study.profile.generalization_cities
    return study.cities if wanted is None else tuple(c for c in study.cities if c in wanted)


def generalization_specs(study: Study, *, overrides: Mapping[str, Any] | None = None) -> list[RunSpec]:
    """Leave-one-city-out runs (needs two cities with data) and spatial hold-out runs of
    :data:`PROPOSED_METHOD`, holding out each of :func:`generalization_cities`."""
    specs = []
    for city in generalization_cities(study):
        kinds = ("loco", "spatial") if len(study.cities) > 1 else ("spatial",)
        specs += [RunSpec(kind, PROPOSED_METHOD, city, int(s), study.scenario_keys, study.name,
                          dict(overrides or {}))
                  for kind in kinds for s in study.profile.seeds]
    return specs


def budget_specs(study: Study, methods: Sequence[str], *, overrides: Mapping[str, Any] | None = None) -> list[RunSpec]:
    """The training-budget runs: ``methods`` × the first ``budget_seeds`` seeds on the budget city.

    Raises
    ------
    ValueError
        If a method is unknown or a planner (a budget run trains).
    """
    planners = [m for m in methods if not get_method(m).learned]
    if planners:
        raise ValueError(f"budget runs train a learned method; {', '.join(planners)} is a planner")
    return [RunSpec("budget", m, budget_city(study), int(s), study.scenario_keys, study.name, dict(overrides or {}))
            for m in methods for s in budget_seeds(study)]


def budget_city(study: Study) -> str:
    """The city of the budget curve: the profile's ``budget_city``, or the first available city."""
    wanted = study.profile.budget_city
    return wanted if wanted in study.cities or not study.cities else study.cities[0]


def budget_seeds(study: Study) -> tuple[int, ...]:
    """The seeds of the budget curve: the profile's first ``budget_seeds``."""
    return tuple(study.profile.seeds[:study.profile.budget_seeds])


def main_run(spec: RunSpec) -> RunSpec:
    """The main grid's ``train_eval`` run whose training a ``budget`` run ``spec`` reuses."""
    return replace(spec, kind="train_eval")


# ---------------------------------------------------------------------- building
def run_configs(spec: RunSpec) -> RunConfigs:
    """The configs of ``spec``: its method's settings and its overrides on the paper's defaults;
    the ``train_eval`` runs a budget curve reuses (its city and seeds) keep snapshots at the budget
    checkpoints within their length, ``budget`` runs continue them to ``budget_episodes``
    (snapshots at the checkpoints beyond)."""
    study = get_study(spec.profile)
    prof = study.profile
    configs = build_configs(get_method(spec.method), prof, seed=spec.seed, overrides=spec.overrides)
    main_episodes = configs.train.total_episodes
    if spec.kind == "train_eval" and spec.city == budget_city(study) and spec.seed in budget_seeds(study):
        return _with_train(configs, snapshot_episodes=tuple(n for n in prof.budget_checkpoints if n <= main_episodes))
    if spec.kind == "budget":
        return _with_train(configs, total_episodes=max(prof.budget_episodes, main_episodes),
                           schedule_episodes=main_episodes,
                           snapshot_episodes=tuple(n for n in prof.budget_checkpoints if n > main_episodes))
    return configs


def own_training_episodes(spec: RunSpec) -> int:
    """Episodes ``spec`` trains that no other run trains: a ``budget`` run only those beyond its
    main run (none if its checkpoints lie within it), a planner none."""
    if not get_method(spec.method).learned:
        return 0
    train_config = run_configs(spec).train
    if spec.kind == "budget":
        return train_config.total_episodes - train_config.schedule_episodes if train_config.snapshot_episodes else 0
    return train_config.total_episodes


def _with_train(configs: RunConfigs, **fields) -> RunConfigs:
    return replace(configs, train=replace(configs.train, **fields))


def task_env(world: NavWorld, configs: RunConfigs, *, num_envs: int, indices: np.ndarray | None = None) -> NavVectorEnv:
    """A batched training env on ``world``: the configs' sampler over ``indices`` (default: the
    training split), reward and env settings."""
    if configs.sampler.difficulty_weights is not None:
        world = world.with_tasks(world.tasks.reweighted(configs.sampler.difficulty_weights))
    if indices is None:
        idx = np.setdiff1d(world.tasks.indices(split="train"),
                           validation_tasks(world.tasks, configs.sampler.validation_per_scenario))
    else:
        idx = np.asarray(indices)
    sampler = (CurriculumSampler(world.tasks, idx, config=configs.curriculum) if configs.sampler.kind == "curriculum"
               else UniformSampler(idx))
    return NavVectorEnv(num_envs, world=world, sampler=sampler, config=configs.env, reward=configs.reward)


def validation_tasks(tasks: TaskSet, per_scenario: int) -> np.ndarray:
    """The validation split: the first ``per_scenario`` training tasks of each scenario, kept out of
    training (:func:`task_env`) and driven after it (``eval_set="validation"``); empty for 0."""
    return np.concatenate([tasks.indices(split="train", scenario=sc.key)[:per_scenario] for sc in SCENARIOS])


def envs_per_run(profile: Profile, configs: RunConfigs) -> int:
    """Vehicles a run drives at once: the profile's ``num_envs``, or under PPO's episode schedule
    Algorithm 1's one (one per world of a leave-one-city-out run; its seeds train as one
    episode-synchronous population, :mod:`unav_core.agents.ppo`)."""
    learner = configs.learner
    return 1 if isinstance(learner, PPOConfig) and learner.schedule == "episode" else profile.num_envs


def training_env(spec: RunSpec, configs: RunConfigs) -> NavVectorEnv | MultiWorldVectorEnv:
    """The env a run trains in (see the module docstring for what each kind trains on)."""
    study = get_study(spec.profile)
    n = envs_per_run(study.profile, configs)
    if spec.kind == "loco":
        others = [c for c in study.cities if c != spec.city]
        if not others:
            raise ValueError(f"leave-one-city-out on {spec.city!r} needs another city with data; "
                             f"the {study.name!r} study has only {', '.join(study.cities)}")
        per = max(1, n // len(others))
        return MultiWorldVectorEnv([task_env(study.world(c, configs.events), configs, num_envs=per) for c in others])
    world = study.world(spec.city, configs.events)
    if spec.kind == "spatial":
        return task_env(world, configs, num_envs=n, indices=study.spatial_split(spec.city).train)
    return task_env(world, configs, num_envs=n)


def train_dir(spec: RunSpec) -> Path:
    """Folder of a run's training log (``episodes.parquet``), checkpoint and snapshots."""
    return cache_dir("train", run_key(spec))


def train_method(spec: RunSpec, *, progress: bool = False) -> TrainResult:
    """Train ``spec`` (resuming a killed run from its checkpoint)."""
    configs = run_configs(spec)
    return _train(spec, configs, training_env(spec, configs), progress=progress)


def _train(spec: RunSpec, configs: RunConfigs, env: NavVectorEnv | MultiWorldVectorEnv, *,
           progress: bool = False, start_from: Path | None = None) -> TrainResult:
    """Train ``spec`` with its ``configs`` in ``env`` (its :func:`training_env`), resuming a killed
    run from its checkpoint in :func:`train_dir` (or starting from ``start_from``, another run's)."""
    return train(env, configs.learner, config=replace(configs.train, progress=progress), out_dir=train_dir(spec),
                 resume=True, start_from=start_from, evaluations=training_evaluations(spec, configs, env))


def training_evaluations(spec: RunSpec, configs: RunConfigs, env: NavVectorEnv | MultiWorldVectorEnv) -> Evaluations:
    """The training loop's greedy evaluations: each world driven with the run's env and reward configs and
    seed, as the final evaluation does; runs trained on the city's own training split (``train_eval``,
    ``budget``) are also evaluated on its fixed yardstick (``evaluations.csv``)."""
    parts = getattr(env, "envs", [env])
    runners = tuple(partial(run_episodes, part.world, seed=spec.seed, config=configs.env, reward=configs.reward)
                    for part in parts)
    yardstick = (yardstick_tasks(parts[0].tasks, configs.train.eval_tasks)
                 if spec.kind in ("train_eval", "budget") else None)
    return Evaluations(runners, yardstick)


def planner(method: str, world: NavWorld):
    """The planner policy of ``method`` for ``world``'s graph."""
    return PLANNER_CLASSES[get_method(method).builder](world.graph)


# ------------------------------------------------------------------------ a run
@dataclass(frozen=True)
class _Run:
    """A run being executed: its spec, study and configs, and the evaluation its kind calls."""

    spec: RunSpec
    study: Study
    configs: RunConfigs
    trained: TrainResult | None = None
    """Its training, done already (as a member of a population, :func:`run_population`)."""

    def train(self) -> TrainResult:
        """The run's training: :attr:`trained`, else trained now (resuming its checkpoint)."""
        if self.trained is not None:
            return self.trained
        return _train(self.spec, self.configs, training_env(self.spec, self.configs))

    def evaluate(self, city: str, policy, *, mode: str = "greedy", eval_set: str = "held_out",
                 tasks: np.ndarray | None = None) -> pd.DataFrame:
        """Episodes of ``policy`` on ``city``'s held-out tasks of the spec's scenarios (or on ``tasks``)."""
        spec, configs, w = self.spec, self.configs, self.study.world(city, self.configs.events)
        if tasks is None:
            df = evaluate_scenarios(w, policy, scenarios=spec.scenarios or None,
                                    max_tasks=self.study.profile.n_eval_tasks, seed=spec.seed, config=configs.env,
                                    reward=configs.reward)
        else:
            df = run_episodes(w, policy, tasks, seed=spec.seed, config=configs.env, reward=configs.reward)
            df["scenario_key"] = [SCENARIOS[int(c)].key for c in df["scenario"]]
        return df.assign(eval_city=city, eval_set=eval_set, action_mode=mode)

    def greedy(self, learner):
        return learner.policy(greedy=True, seed=self.spec.seed)


RunOutput = tuple[list[pd.DataFrame], TrainResult | None]
"""What a run kind's function returns: its evaluation frames and its training (``None`` for planners)."""


def _plan_eval(run: _Run) -> RunOutput:
    city = run.spec.city
    return [run.evaluate(city, planner(run.spec.method, run.study.world(city, run.configs.events)))], None


def _train_eval(run: _Run) -> RunOutput:
    spec = run.spec
    result = run.train()
    frames = [run.evaluate(spec.city, run.greedy(result.learner)),
              run.evaluate(spec.city, result.learner.policy(greedy=False, seed=spec.seed), mode="stochastic")]
    if spec.method in TRANSFER_METHODS:
        frames += [run.evaluate(c, run.greedy(result.learner)) for c in run.study.cities if c != spec.city]
    if run.configs.sampler.validation_per_scenario:
        tasks = validation_tasks(run.study.world(spec.city).tasks, run.configs.sampler.validation_per_scenario)
        frames.append(run.evaluate(spec.city, run.greedy(result.learner), eval_set="validation", tasks=tasks))
    return frames, result


def _loco(run: _Run) -> RunOutput:
    result = run.train()
    return [run.evaluate(run.spec.city, run.greedy(result.learner), eval_set="unseen_city")], result


def _spatial(run: _Run) -> RunOutput:
    spec = run.spec
    result = run.train()
    return [run.evaluate(spec.city, run.greedy(result.learner), eval_set=eval_set, tasks=tasks)
            for eval_set, tasks in spatial_evaluation_tasks(run.study, spec.city)], result


def spatial_evaluation_tasks(study: Study, city: str) -> tuple[tuple[str, np.ndarray], ...]:
    """The two areas a ``spatial`` run is evaluated on (``eval_set``, task indices), each capped at
    as many tasks as the held-out evaluation of every scenario."""
    split, n_tasks = study.spatial_split(city), study.profile.n_eval_tasks * len(SCENARIOS)
    return ("unseen_area", split.test_matched[:n_tasks]), ("seen_area", split.seen_matched[:n_tasks])


def _budget(run: _Run) -> RunOutput:
    """Every budget checkpoint's snapshot, evaluated: the main run's own snapshots within its
    length, then the continuation's (trained only if the checkpoints reach beyond the main run)."""
    spec, configs = run.spec, run.configs
    main = main_run(spec)
    main_configs = run_configs(main)
    env = training_env(main, main_configs)
    result = _train(main, main_configs, env)  # the main grid's run: returns at once once trained
    if configs.train.snapshot_episodes:
        result = _train(spec, configs, training_env(spec, configs), start_from=train_dir(main) / "checkpoint.pt")
    frames = []
    for n in run.study.profile.budget_checkpoints:
        path = train_dir(main if n in main_configs.train.snapshot_episodes else spec) / f"snapshot_{n}.pt"
        if not path.exists():
            raise FileNotFoundError(f"{path}: no snapshot at {n:,} episodes for {spec.method} seed {spec.seed} "
                                    f"(main runs keep snapshots on the budget city {budget_city(run.study)!r} and "
                                    f"seeds {budget_seeds(run.study)}; budget_checkpoints must not exceed "
                                    "budget_episodes)")
        snapshot = load_snapshot(path, configs.learner, env, seed=spec.seed)
        frames.append(run.evaluate(spec.city, run.greedy(snapshot)).assign(budget_episodes=n))
    return frames, result


RUN_KIND_FUNCTIONS: dict[RunKind, Callable[[_Run], RunOutput]] = {
    "train_eval": _train_eval, "plan_eval": _plan_eval, "loco": _loco, "spatial": _spatial, "budget": _budget}
"""What each run kind does (see the module docstring)."""


def evaluation_episodes(spec: RunSpec) -> int:
    """Episodes the run's kind function drives after training (its result rows): the held-out
    tasks of its city, twice for ``train_eval`` (greedy and stochastic) plus the other cities for
    :data:`TRANSFER_METHODS`, once per checkpoint for ``budget``, both areas for ``spatial``.
    The training-time estimate counts evaluation with it."""
    study = get_study(spec.profile)

    def held_out(city: str) -> int:
        return len(held_out_tasks(study.world(city), scenarios=spec.scenarios or None,
                                  max_tasks=study.profile.n_eval_tasks)[1])

    if spec.kind == "train_eval":
        others = [c for c in study.cities if c != spec.city] if spec.method in TRANSFER_METHODS else []
        per_scenario = run_configs(spec).sampler.validation_per_scenario
        return (2 * held_out(spec.city) + sum(held_out(c) for c in others)
                + len(validation_tasks(study.world(spec.city).tasks, per_scenario)))
    if spec.kind == "spatial":
        return sum(len(tasks) for _, tasks in spatial_evaluation_tasks(study, spec.city))
    if spec.kind == "budget":
        return len(study.profile.budget_checkpoints) * held_out(spec.city)
    return held_out(spec.city)  # plan_eval, loco


def held_out_evaluation(spec: RunSpec, configs: RunConfigs, learner) -> pd.DataFrame:
    """``learner``'s greedy episodes on the held-out tasks of ``spec``'s city, as its run evaluates it."""
    run = _Run(spec, get_study(spec.profile), configs)
    return run.evaluate(spec.city, run.greedy(learner))


def planner_evaluation(spec: RunSpec, *, max_tasks: int) -> pd.DataFrame:
    """The planner of ``spec``'s method driven through the first ``max_tasks`` held-out tasks of each of
    its scenarios on its city (events of its overrides included), as its ``plan_eval`` run drives all of
    them: the training-time estimate's probe of a planner's run."""
    run = _Run(spec, get_study(spec.profile), run_configs(spec))
    world = run.study.world(spec.city, run.configs.events)
    tasks = held_out_tasks(world, scenarios=spec.scenarios or None, max_tasks=max_tasks)[1]
    return run.evaluate(spec.city, planner(spec.method, world), tasks=tasks)


def run_spec(spec: RunSpec) -> pd.DataFrame:
    """Run function of the grid: train (if learned) and evaluate; one row per evaluation episode.

    Columns: the env's episode fields, ``scenario_key``, ``eval_city``, ``eval_set``,
    ``action_mode``, and for learned runs the run's health (:func:`run_health`) and training size.
    Its ``populations`` attribute (:class:`~unav_core.study.grid.executors.Populations`) lets the grid train
    runs that differ only by seed together (:func:`run_population`).
    """
    return _rows(_Run(spec, get_study(spec.profile), run_configs(spec)))


def population_key(spec: RunSpec) -> tuple[RunSpec, TrainConfig] | None:
    """Runs with the same key train as one population (:func:`run_population`): one kind that trains
    and evaluates, method, city, scenarios, profile and overrides, the same training settings but the
    seed (e.g. the budget curve's snapshots are kept by some seeds only); ``None``: the run trains alone."""
    configs = run_configs(spec)
    if spec.kind not in ("train_eval", "loco", "spatial"):
        return None
    return replace(spec, seed=0), replace(configs.train, seed=0)


def run_population(specs: Sequence[RunSpec]) -> list[pd.DataFrame]:
    """The grid's run function for runs of one :func:`population_key`: their training as one
    population (:func:`~unav_core.agents.train.train_population`, each member in its own
    :func:`train_dir`, resuming its own checkpoint), then each evaluated as :func:`run_spec` would."""
    members = [_Run(spec, get_study(spec.profile), run_configs(spec)) for spec in specs]
    envs = [training_env(run.spec, run.configs) for run in members]
    trained = train_population([Member(env, run.configs.train, train_dir(run.spec),
                                       evaluations=training_evaluations(run.spec, run.configs, env))
                                for run, env in zip(members, envs)], members[0].configs.learner, resume=True)
    return [_rows(replace(run, trained=result)) for run, result in zip(members, trained)]


def probe_members(specs: Sequence[RunSpec], **train: Any) -> list[Member]:
    """The runs ``specs`` as members of one population, built as :func:`run_population` builds them (their
    envs, training configs and evaluations, no training folder), each run's ``TrainConfig`` with the fields
    ``train`` replaced: what a probe or a benchmark of the grid's unit trains (e.g. ``total_episodes=300``)."""
    members = []
    for spec in specs:
        configs = run_configs(spec)
        env = training_env(spec, configs)
        members.append(Member(env, replace(configs.train, **train),
                              evaluations=training_evaluations(spec, configs, env)))
    return members


def _population_size(spec: RunSpec) -> int:
    return len(get_study(spec.profile).profile.seeds)


run_spec.populations = Populations(population_key, _population_size, run_population)  # type: ignore[attr-defined]


def _rows(run: _Run) -> pd.DataFrame:
    """One run's result rows: the evaluation frames of its kind's function and, for learned runs, its
    health, its training size and the budget it was configured to train (``train_budget_episodes``:
    ``train_episodes`` can exceed it by the episodes a batched rollout finishes past the budget)."""
    frames, result = RUN_KIND_FUNCTIONS[run.spec.kind](run)
    out = pd.concat(frames, ignore_index=True)
    if result is not None:
        health = run_health(result.log)
        for k, v in {**health, "train_episodes": result.episodes, "train_budget_episodes":
                     run.configs.train.total_episodes, "train_env_steps": result.env_steps,
                     "train_wall_s": result.wall_s}.items():
            out[k] = v
    return out


# ------------------------------------------------------------------ reading runs
def training_logs(study: Study, *, methods: tuple[str, ...] | None = None,
                  overrides: Mapping[str, Any] | None = None) -> pd.DataFrame:
    """Per-episode training logs of the study's finished ``train_eval`` runs (``method``, ``city``,
    ``seed`` columns added, aliases repeated under their own names); runs not trained yet are left out."""
    frames = []
    for spec in study_specs(study, methods=methods or trained_methods(), overrides=overrides):
        path = train_dir(spec) / "episodes.parquet"
        if spec.kind == "train_eval" and path.exists():
            frames.append(pd.read_parquet(path).assign(method=spec.method, city=spec.city, seed=spec.seed))
    return with_aliases(pd.concat(frames, ignore_index=True)) if frames else pd.DataFrame()


def with_aliases(results: pd.DataFrame) -> pd.DataFrame:
    """Add the rows of aliased methods (e.g. ``no_curriculum`` = ``ppo_lstm``) to a results frame."""
    extra = [results[results["method"] == src].assign(method=alias) for alias, src in aliases().items()]
    return pd.concat([results, *extra], ignore_index=True)
