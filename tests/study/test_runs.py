"""What one run of each kind does, end to end on the tiny real study of ``conftest.py`` (two cities, 800 m,
a few episodes)."""

from __future__ import annotations

import numpy as np
import pytest

from unav_core.study import runs
from unav_core.study.grid import RunSpec


def test_the_study_resolves_its_cities_once_and_builds_worlds(tiny):
    assert tiny.cities == ("mosul", "erbil") and tiny.no_data == {}
    assert tiny.world("erbil") is tiny.world("erbil")
    with pytest.raises(ValueError, match="'basra' has no world in the 'tiny' study"):
        tiny.world("basra")
    specs = runs.study_specs(tiny)
    assert len({s.method for s in specs}) == len(runs.trained_methods()) + len(runs.planner_methods())
    assert sum(s.method == "oracle" for s in specs) == 2  # one seed per city: it is deterministic
    assert {s.kind for s in runs.generalization_specs(tiny)} == {"loco", "spatial"}


def test_each_method_is_evaluated_with_its_own_reward(tiny, monkeypatch):
    seen = []
    real = runs.evaluate_scenarios

    def spy(world, policy, **kw):
        seen.append(kw["reward"])
        return real(world, policy, **kw)

    monkeypatch.setattr(runs, "evaluate_scenarios", spy)
    out = runs.run_spec(RunSpec("train_eval", "no_shaping", "erbil", 0, ("congestion",), "tiny"))
    assert seen and all(r.shaping_tau == 0.0 for r in seen)
    assert set(out["action_mode"]) == {"greedy", "stochastic"} and set(out["eval_set"]) == {"held_out"}
    for col in ("collapsed", "wait_fraction", "final_train_success", "convergence_episodes", "train_episodes"):
        assert out[col].nunique(dropna=False) == 1, col


def test_leave_one_city_out_trains_on_the_other_cities_and_evaluates_on_the_held_out_one(tiny):
    spec = RunSpec("loco", "proposed", "erbil", 0, ("congestion",), "tiny")
    env = runs.training_env(spec, runs.run_configs(spec))
    assert env.cities == ("mosul",)
    out = runs.run_spec(spec)
    assert set(out["eval_city"]) == {"erbil"} and set(out["eval_set"]) == {"unseen_city"}


def test_spatial_hold_out_and_budget_runs(tiny):
    out = runs.run_spec(RunSpec("spatial", "proposed", "erbil", 0, (), "tiny"))
    assert set(out["eval_set"]) == {"seen_area", "unseen_area"}
    budget = runs.run_spec(RunSpec("budget", "ppo", "erbil", 0, ("congestion",), "tiny"))
    assert sorted(budget["budget_episodes"].unique()) == [20, 60]
    assert np.all(budget["train_episodes"] >= 60)
