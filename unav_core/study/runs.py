"""The study's runs: which runs a profile makes, and what one run does (train, then evaluate).

Run kinds (:attr:`RunSpec.kind`)
--------------------------------
``train_eval``
    Train a learned method (:mod:`unav_core.study.methods`) on one city's training tasks, then
    evaluate it on the held-out tasks of every scenario of that city; the proposed method is
    also evaluated on every other available city (the transfer matrix).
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
    One long run (the profile's ``budget_episodes``) with snapshots at ``budget_checkpoints``
    episodes, each evaluated on the held-out tasks: held-out success against training budget.

Evaluation
----------
Every method is evaluated with its own reward and env configs (the r_{t−1} input of a
recurrent policy sees what it saw in training). The action mode is *greedy* — the most likely
valid action, as SB3's deterministic evaluation — for every learner; ``train_eval`` runs also
evaluate the stochastic policy (actions sampled, as in training) on their own city, reported as
a sensitivity column (``action_mode``). Planners are deterministic (``greedy``).

The world of a city (SUMO traffic, events, tasks) is built once with
:data:`~unav_core.study.worlds.WORLD_SEED`; seeds vary the learner and the episodes, not the city.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..agents.astar import AStarPlanner, OraclePlanner, ReplanningAStar
from ..agents.train import TrainResult, load_snapshot, train
from ..agents.train_evals import Evaluations, yardstick_tasks
from ..cache import cache_dir
from ..env import NavVectorEnv, NavWorld
from ..env.multi import MultiWorldVectorEnv
from ..tasks.curriculum import CurriculumSampler, UniformSampler
from ..tasks.scenario_types import SCENARIOS
from .evaluate import evaluate_scenarios, run_episodes
from .grid import RunSpec, run_key
from .methods import aliases, get_method, planner_methods, trained_methods
from .overrides import RunConfigs, build_configs
from .run_health import run_health
from .worlds import Study, get_study

PLANNERS = {"astar": AStarPlanner, "astar_replan": ReplanningAStar, "oracle": OraclePlanner}
"""Planner classes by builder kind."""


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
            kind = "train_eval" if method.learned else "plan_eval"
            seeds = study.profile.seeds if method.seeds == "all" else study.profile.seeds[:1]
            specs += [RunSpec(kind, method.key, city, int(s), study.scenario_keys, study.name, dict(overrides or {}))
                      for s in seeds]
    return list(dict.fromkeys(specs))


def generalization_specs(study: Study, *, overrides: Mapping[str, Any] | None = None) -> list[RunSpec]:
    """Leave-one-city-out runs (needs two cities with data) and spatial hold-out runs of the proposed method."""
    specs = []
    for city in study.cities:
        kinds = ("loco", "spatial") if len(study.cities) > 1 else ("spatial",)
        specs += [RunSpec(kind, "proposed", city, int(s), study.scenario_keys, study.name, dict(overrides or {}))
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
    city = study.profile.budget_city if study.profile.budget_city in study.cities else study.cities[0]
    return [RunSpec("budget", m, city, int(s), study.scenario_keys, study.name, dict(overrides or {}))
            for m in methods for s in study.profile.seeds[:study.profile.budget_seeds]]


# ---------------------------------------------------------------------- building
def run_configs(spec: RunSpec) -> RunConfigs:
    """The configs of ``spec``: its method's settings and its overrides on the paper's defaults."""
    configs = build_configs(get_method(spec.method), get_study(spec.profile).profile, seed=spec.seed,
                            overrides=spec.overrides)
    if spec.kind == "budget":
        prof = get_study(spec.profile).profile
        configs = _with_train(configs, total_episodes=prof.budget_episodes,
                              snapshot_episodes=tuple(prof.budget_checkpoints))
    return configs


def _with_train(configs: RunConfigs, **fields) -> RunConfigs:
    return replace(configs, train=replace(configs.train, **fields))


def task_env(world: NavWorld, configs: RunConfigs, *, num_envs: int, indices: np.ndarray | None = None) -> NavVectorEnv:
    """A batched training env on ``world``: the configs' sampler over ``indices`` (default: the
    training split), reward and env settings."""
    if configs.sampler.difficulty_weights is not None:
        world = world.with_tasks(world.tasks.reweighted(configs.sampler.difficulty_weights))
    idx = world.tasks.indices(split="train") if indices is None else np.asarray(indices)
    sampler = (CurriculumSampler(world.tasks, idx, config=configs.curriculum) if configs.sampler.kind == "curriculum"
               else UniformSampler(idx))
    return NavVectorEnv(num_envs, world=world, sampler=sampler, config=configs.env, reward=configs.reward)


def training_env(spec: RunSpec, configs: RunConfigs) -> NavVectorEnv | MultiWorldVectorEnv:
    """The env a run trains in (see the module docstring for what each kind trains on)."""
    study = get_study(spec.profile)
    n = study.profile.num_envs
    if spec.kind == "loco":
        others = [c for c in study.cities if c != spec.city]
        if not others:
            raise ValueError(f"leave-one-city-out on {spec.city!r} needs another city with data; "
                             f"the {study.name!r} study has only {', '.join(study.cities)}")
        per = max(1, n // len(others))
        return MultiWorldVectorEnv([task_env(study.world(c), configs, num_envs=per) for c in others])
    world = study.world(spec.city)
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
           progress: bool = False) -> TrainResult:
    """Train ``spec`` with its ``configs`` in ``env`` (its :func:`training_env`), resuming a killed
    run from its checkpoint in :func:`train_dir`."""
    return train(env, configs.learner, config=replace(configs.train, progress=progress), out_dir=train_dir(spec),
                 resume=True, evaluations=training_evaluations(spec, configs, env))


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
    return PLANNERS[get_method(method).builder](world.graph)


# ------------------------------------------------------------------------ a run
def run_spec(spec: RunSpec) -> pd.DataFrame:
    """Run function of the grid: train (if learned) and evaluate; one row per evaluation episode.

    Columns: the env's episode fields, ``scenario_key``, ``eval_city``, ``eval_set``,
    ``action_mode``, and for learned runs the run's health (:func:`run_health`) and training size.
    """
    study = get_study(spec.profile)
    configs = run_configs(spec)
    n_eval = study.profile.n_eval_tasks
    scen = spec.scenarios or None

    def evaluate(city: str, policy, *, mode: str, eval_set: str = "held_out", tasks=None) -> pd.DataFrame:
        w = study.world(city)
        if tasks is None:
            df = evaluate_scenarios(w, policy, scenarios=scen, max_tasks=n_eval, seed=spec.seed,
                                    config=configs.env, reward=configs.reward)
        else:
            df = run_episodes(w, policy, tasks, seed=spec.seed, config=configs.env, reward=configs.reward)
            df["scenario_key"] = [SCENARIOS[int(c)].key for c in df["scenario"]]
        return df.assign(eval_city=city, eval_set=eval_set, action_mode=mode)

    if spec.kind == "plan_eval":
        return evaluate(spec.city, planner(spec.method, study.world(spec.city)), mode="greedy")
    if spec.kind not in ("train_eval", "loco", "spatial", "budget"):
        raise ValueError(f"unknown run kind {spec.kind!r}: expected train_eval, plan_eval, loco, spatial or budget")
    env = training_env(spec, configs)
    result = _train(spec, configs, env)
    learner = result.learner
    frames = []
    if spec.kind == "train_eval":
        frames.append(evaluate(spec.city, learner.policy(greedy=True, seed=spec.seed), mode="greedy"))
        frames.append(evaluate(spec.city, learner.policy(greedy=False, seed=spec.seed), mode="stochastic"))
        if spec.method == "proposed":
            frames += [evaluate(c, learner.policy(greedy=True, seed=spec.seed), mode="greedy")
                       for c in study.cities if c != spec.city]
    elif spec.kind == "loco":
        frames.append(evaluate(spec.city, learner.policy(greedy=True, seed=spec.seed), mode="greedy",
                               eval_set="unseen_city"))
    elif spec.kind == "spatial":
        split = study.spatial_split(spec.city)
        frames.append(evaluate(spec.city, learner.policy(greedy=True, seed=spec.seed), mode="greedy",
                               eval_set="unseen_area", tasks=split.test_matched[: n_eval * 6]))
        frames.append(evaluate(spec.city, learner.policy(greedy=True, seed=spec.seed), mode="greedy",
                               eval_set="seen_area", tasks=split.seen_matched[: n_eval * 6]))
    else:  # budget: every snapshot of the long run, loaded for the training env's spaces
        for n in configs.train.snapshot_episodes:
            path = train_dir(spec) / f"snapshot_{n}.pt"
            if path.exists():
                snap = load_snapshot(path, configs.learner, env, seed=spec.seed)
                frames.append(evaluate(spec.city, snap.policy(greedy=True, seed=spec.seed), mode="greedy")
                              .assign(budget_episodes=n))
    out = pd.concat(frames, ignore_index=True)
    health = run_health(result.log)
    for k, v in {**health, "train_episodes": result.episodes, "train_env_steps": result.env_steps,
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
