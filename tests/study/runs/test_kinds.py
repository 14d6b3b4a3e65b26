"""What one run of each kind does, end to end on the tiny real study of ``conftest.py`` (two cities, 800 m,
a few episodes)."""

from __future__ import annotations

import uuid
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from unav_core import config
from unav_core.agents.train import train, train_population
from unav_core.study.grid import versioning
from unav_core.study.grid.runner import load_results, run_grid
from unav_core.study.registry.methods import PLANNER_KINDS, get_method
from unav_core.study.registry.spec import RUN_KINDS, SPEC_COLUMNS, RunSpec
from unav_core.study.runs import kinds
from unav_core.study.runs.worlds import get_study


def test_the_study_resolves_its_cities_once_and_builds_worlds(tiny):
    assert tiny.cities == ("mosul", "erbil") and tiny.no_data == {}
    assert tiny.world("erbil") is tiny.world("erbil")
    with pytest.raises(ValueError, match="'basra' has no world in the 'tiny' study"):
        tiny.world("basra")
    specs = kinds.study_specs(tiny)
    assert len({s.method for s in specs}) == len(kinds.trained_methods()) + len(kinds.planner_methods())
    assert sum(s.method == "oracle" for s in specs) == 2  # one seed per city: it is deterministic
    assert {s.kind for s in kinds.generalization_specs(tiny)} == {"loco", "spatial"}


def test_each_method_is_evaluated_with_its_own_reward(tiny, monkeypatch):
    seen = []
    real = kinds.evaluate_scenarios

    def spy(world, policy, **kw):
        seen.append(kw["reward"])
        return real(world, policy, **kw)

    monkeypatch.setattr(kinds, "evaluate_scenarios", spy)
    spec = RunSpec("train_eval", "no_shaping", "erbil", 0, ("congestion",), "tiny")
    out = kinds.run_spec(spec)
    assert len(out) == kinds.evaluation_episodes(spec)  # greedy and stochastic; no transfer cities
    assert seen and all(r.shaping_tau == 0.0 for r in seen)
    assert set(out["action_mode"]) == {"greedy", "stochastic"} and set(out["eval_set"]) == {"held_out"}
    for col in ("collapsed", "wait_fraction", "final_train_success", "convergence_episodes", "train_episodes",
                "train_budget_episodes"):
        assert out[col].nunique(dropna=False) == 1, col
    # the configured budget (the tiny profile's 40), which a batched rollout's last episodes can overshoot
    assert out["train_budget_episodes"].iloc[0] == 40 and out["train_episodes"].iloc[0] >= 40


def test_a_validation_split_is_kept_out_of_training_and_evaluated_after_it(tiny):
    spec = RunSpec("train_eval", "ppo", "erbil", 0, ("congestion",), "tiny",
                   overrides={"sampler.validation_per_scenario": 2})
    tasks = tiny.world("erbil").tasks
    validation = kinds.validation_tasks(tasks, 2)
    assert len(validation) == 2 * 6 and set(tasks.split[validation]) == {"train"}
    trained_on = kinds.training_env(spec, kinds.run_configs(spec)).sampler.indices
    assert not set(validation) & set(trained_on)
    assert len(trained_on) + len(validation) == len(tasks.indices(split="train"))
    out = kinds.run_spec(spec)
    assert (out["eval_set"] == "validation").sum() == len(validation)
    assert len(out) == kinds.evaluation_episodes(spec)


def test_event_rate_overrides_reach_the_world_a_run_drives(tiny):
    today = RunSpec("plan_eval", "astar", "erbil", 0, (), "tiny")
    busy = replace(today, overrides={"events.obstacle_multiplier": 10.0, "events.closure_multiplier": 30.0})
    assert tiny.world("erbil", kinds.run_configs(busy).events) is not tiny.world("erbil")
    a, b = kinds.run_spec(today), kinds.run_spec(busy)
    assert len(a) == len(b) == kinds.evaluation_episodes(busy)  # the same tasks
    assert b["collision"].mean() > a["collision"].mean()  # the static plan meets ten times the obstacles


def test_leave_one_city_out_trains_on_the_other_cities_and_evaluates_on_the_held_out_one(tiny):
    spec = RunSpec("loco", "proposed", "erbil", 0, ("congestion",), "tiny")
    env = kinds.training_env(spec, kinds.run_configs(spec))
    assert env.cities == ("mosul",)
    out = kinds.run_spec(spec)
    assert set(out["eval_city"]) == {"erbil"} and set(out["eval_set"]) == {"unseen_city"}
    assert len(out) == kinds.evaluation_episodes(spec)  # the estimate's count of its evaluation


def test_spatial_hold_out_run(tiny):
    spec = RunSpec("spatial", "proposed", "erbil", 0, (), "tiny")
    out = kinds.run_spec(spec)
    assert set(out["eval_set"]) == {"seen_area", "unseen_area"} and len(out) == kinds.evaluation_episodes(spec)


def test_budget_points_are_the_main_runs_snapshots_and_only_the_rest_is_trained(tiny, monkeypatch):
    # the main run trains 40 episodes; the budget curve asks for 20, 40 (within it) and 60 (beyond it).
    # A profile of its own name: run keys hash the profile's name, not its fields, so under "tiny" a
    # main run another test trained (without the snapshot at 40) would be found in the cache.
    monkeypatch.setitem(config.PROFILES, "tiny_budget",
                        replace(tiny.profile, name="tiny_budget", budget_checkpoints=(20, 40, 60)))
    get_study.cache_clear()
    study = get_study("tiny_budget")
    spec = kinds.budget_specs(study, ["ppo"])[0]
    main = RunSpec("train_eval", "ppo", "mosul", 0, study.scenario_keys, "tiny_budget")
    assert kinds.budget_city(study) == "mosul" and kinds.main_run(spec) == main  # no Baghdad here: the first city
    assert kinds.run_configs(main).train.snapshot_episodes == (20, 40)
    assert kinds.run_configs(replace(main, city="erbil")).train.snapshot_episodes == ()  # only what the curve uses
    assert kinds.own_training_episodes(spec) == 20  # 40 -> 60; the first 40 are the main run's
    own = kinds.run_spec(main)
    main_ckpt = kinds.train_dir(main) / "checkpoint.pt"
    trained_at = main_ckpt.stat().st_mtime_ns
    budget = kinds.run_spec(spec)
    assert main_ckpt.stat().st_mtime_ns == trained_at  # the main run is not trained again
    assert sorted(budget["budget_episodes"].unique()) == [20, 40, 60] and np.all(budget["train_episodes"] >= 60)
    assert (budget["train_budget_episodes"] == 60).all() and len(budget) == kinds.evaluation_episodes(spec)
    # the point at the main run's budget is the main run itself: the same episodes, outcome for outcome
    cols = ["task_index", "scenario_key", "success", "collision", "steps", "return", "path_length_m"]
    at_main = budget[budget["budget_episodes"] == 40][cols].reset_index(drop=True)
    pd.testing.assert_frame_equal(at_main, own[own["action_mode"] == "greedy"][cols].reset_index(drop=True))
    # the continuation starts from the main run's last checkpoint: its log begins with the main run's episodes
    main_log = pd.read_parquet(kinds.train_dir(main) / "episodes.parquet")
    longer = pd.read_parquet(kinds.train_dir(spec) / "episodes.parquet")
    pd.testing.assert_frame_equal(longer.iloc[:len(main_log)], main_log)
    assert not (kinds.train_dir(spec) / "snapshot_20.pt").exists()  # nothing within the main run is re-made


def test_every_run_kind_has_one_function_and_every_planner_a_class():
    assert set(kinds.RUN_KIND_FUNCTIONS) == set(RUN_KINDS)
    assert set(kinds.PLANNER_CLASSES) == set(PLANNER_KINDS)
    assert {get_method(m).builder for m in kinds.planner_methods()} <= set(kinds.PLANNER_CLASSES)
    with pytest.raises(ValueError, match="RunSpec.kind must be one of train_eval, plan_eval, loco, spatial, budget"):
        RunSpec("evaluate", "ppo", "erbil", 0)


def test_sac_seeds_train_as_one_population_and_each_stays_its_own_run(tiny, tmp_path, monkeypatch):
    fresh = uuid.uuid4().hex  # fresh run keys: a run store that already holds this test's runs is not reused
    monkeypatch.setattr(versioning, "code_version", lambda: f"population-test-{fresh}")
    overrides = {"sac.learning_starts": 64, "sac.batch_size": 16}  # gradient steps within the tiny runs
    specs = [RunSpec("train_eval", "sac", "erbil", s, ("congestion",), "tiny", overrides) for s in tiny.profile.seeds]
    assert kinds.population_key(specs[0]) == kinds.population_key(specs[1]) is not None
    proposed = replace(specs[0], method="proposed", overrides={})  # Algorithm 1: an episode-synchronous population
    assert kinds.population_key(proposed) == kinds.population_key(replace(proposed, seed=1)) is not None
    assert kinds.envs_per_run(tiny.profile, kinds.run_configs(proposed)) == 1  # one env per run, as Algorithm 1
    assert kinds.envs_per_run(tiny.profile, kinds.run_configs(specs[0])) == tiny.profile.num_envs
    assert kinds.population_key(replace(specs[0], method="ppo", overrides={})) is not None  # PPO's rollout schedule
    on_budget_city = [replace(s, city=kinds.budget_city(tiny)) for s in specs]  # seed 0 keeps the budget snapshots
    assert kinds.run_configs(on_budget_city[0]).train.snapshot_episodes != \
        kinds.run_configs(on_budget_city[1]).train.snapshot_episodes
    assert kinds.population_key(on_budget_city[0]) != kinds.population_key(on_budget_city[1])
    assert kinds.population_key(replace(specs[0], kind="budget")) is None
    populations = []
    monkeypatch.setattr(kinds, "train_population", lambda members, *a, **k: populations.append(len(members)) or
                        train_population(members, *a, **k))
    report = run_grid(specs, kinds.run_spec, workers=1, progress=False)
    assert report.ok and len(report.computed) == 2 and populations == [2]  # one unit: both seeds in one process
    stored = load_results(specs)
    for spec in specs:
        configs = kinds.run_configs(spec)
        env = kinds.training_env(spec, configs)
        alone = train(env, configs.learner, config=configs.train, out_dir=tmp_path / str(spec.seed),
                      evaluations=kinds.training_evaluations(spec, configs, env))
        assert alone.updates > 1 and len(alone.log.groupby("update")) > 1
        member_dir = kinds.train_dir(spec)
        pd.testing.assert_frame_equal(pd.read_parquet(member_dir / "episodes.parquet"), alone.log, check_exact=True)
        pd.testing.assert_frame_equal(pd.read_csv(member_dir / "evaluations.csv"),
                                      pd.read_csv(tmp_path / str(spec.seed) / "evaluations.csv"), check_exact=True)
        # its result row is the one the run gives alone; its finished checkpoint is not trained again
        solo = kinds.run_spec(spec)
        assert (solo["train_wall_s"] == 0).all()
        row = stored[stored["seed"] == spec.seed].drop(columns=[*SPEC_COLUMNS, "train_wall_s"]).reset_index(drop=True)
        pd.testing.assert_frame_equal(row, solo.drop(columns="train_wall_s"), check_exact=True)
