"""The method registry and overrides: every method builds, aliases resolve, overrides reach the configs."""

from __future__ import annotations

import pytest

from unav_core.agents.ppo import PPOConfig
from unav_core.agents.sac import SACConfig
from unav_core.config import get_profile
from unav_core.env import EnvConfig, RewardConfig
from unav_core.study.grid.runner import run_key
from unav_core.study.registry.deviations import ENGINEERED
from unav_core.study.registry.methods import (
    METHODS,
    aliases,
    get_method,
    method_label,
    methods_in,
    planner_methods,
    trained_methods,
)
from unav_core.study.registry.overrides import build_configs
from unav_core.study.registry.spec import RunSpec
from unav_core.tasks.difficulty import DISTANCE_ONLY

QUICK = get_profile("quick")


@pytest.mark.parametrize("key", list(METHODS))
def test_every_method_builds_its_configs(key):
    method = get_method(key)
    cfg = build_configs(method, QUICK, seed=3)
    if method.learned:
        assert isinstance(cfg.learner, PPOConfig if method.builder == "ppo" else SACConfig)
        assert cfg.train.total_episodes == QUICK.train_episodes and cfg.train.seed == 3
    else:
        assert cfg.learner is None


def test_the_paper_configurations():
    proposed = build_configs(get_method("proposed"), QUICK)
    assert proposed.learner.use_lstm and proposed.sampler.kind == "curriculum"
    assert proposed.learner.learning_rate == 3e-4 and proposed.learner.gamma == 0.99
    assert proposed.learner.batch_size == 64
    # the Proposed Method is the model as written: every switch of the paper's reading on
    assert proposed.env.observe_position and proposed.env.local_map == "ego_graph"
    assert proposed.reward.shaping_mode == "paper"
    assert (proposed.learner.schedule, proposed.learner.bptt_steps, proposed.curriculum.signal) == \
        ("episode", 0, "evaluation")
    engineered = build_configs(get_method(ENGINEERED), QUICK)
    assert engineered.learner == PPOConfig() and engineered.env == EnvConfig()
    assert engineered.reward == RewardConfig() and engineered.sampler.kind == "curriculum"
    assert method_label(ENGINEERED) == "Proposed (engineered defaults)"
    ppo = build_configs(get_method("ppo"), QUICK)
    assert not ppo.learner.use_lstm and ppo.sampler.kind == "uniform"
    assert build_configs(get_method("sac"), QUICK).sampler.kind == "uniform"


def test_ablations_are_the_proposed_method_with_one_setting_changed():
    base = build_configs(get_method("proposed"), QUICK)
    assert not build_configs(get_method("no_lstm"), QUICK).learner.use_lstm
    assert build_configs(get_method("no_shaping"), QUICK).reward.shaping_tau == 0.0
    assert base.reward.shaping_tau > 0
    assert build_configs(get_method("distance_only"), QUICK).sampler.difficulty_weights == DISTANCE_ONLY
    assert build_configs(get_method("no_curriculum"), QUICK).sampler.kind == "uniform"
    for key in ("no_lstm", "no_curriculum", "no_shaping", "distance_only"):
        changed = {k for k, v in get_method(key).settings.items() if get_method("proposed").settings.get(k) != v}
        assert len(changed) == 1 and get_method("proposed").settings.keys() <= get_method(key).settings.keys(), key


def test_without_curriculum_is_its_own_trained_method():
    assert aliases() == {}
    assert get_method("no_curriculum").trained_as == "no_curriculum"
    no_curriculum = build_configs(get_method("no_curriculum"), QUICK)
    assert no_curriculum != build_configs(get_method("ppo_lstm"), QUICK)
    assert no_curriculum.env.local_map == "ego_graph"  # the as-written model without its curriculum
    assert {"no_curriculum", "ppo_lstm", ENGINEERED} <= set(trained_methods())


def test_tables_and_labels_come_from_the_registry():
    assert methods_in("table8") == ("proposed", ENGINEERED, "no_lstm", "no_curriculum", "distance_only",
                                    "no_shaping")
    assert methods_in("table6")[:6] == ("astar", "ppo", "ppo_lstm", "sac", "proposed", ENGINEERED)
    assert ENGINEERED in methods_in("table7") and ENGINEERED not in methods_in("closed_loop")
    assert set(planner_methods()) == {"astar", "astar_replan", "oracle"}
    assert method_label("proposed", table="table8") == "Full proposed model"
    assert method_label("ppo_lstm", table="table7") == "DRL-LSTM"
    assert method_label("no_lstm") == "Without LSTM"
    with pytest.raises(ValueError, match="unknown method 'ppo2': expected one of astar, ppo"):
        get_method("ppo2")


def test_overrides_reach_the_configs_and_the_run_key():
    cfg = build_configs(get_method("proposed"), QUICK, overrides={
        "ppo.learning_rate": 1e-4, "curriculum.threshold": 0.6, "reward.shaping_tau": 0.0,
        "env.sensor_miss_rate": 0.1, "ppo.net.core_dim": 64, "train.total_episodes": 500})
    assert cfg.learner.learning_rate == 1e-4 and cfg.curriculum.threshold == 0.6
    assert cfg.reward.shaping_tau == 0.0 and cfg.env.sensor_miss_rate == 0.1
    assert cfg.learner.net.core_dim == 64 and cfg.train.total_episodes == 500
    base = RunSpec("train_eval", "proposed", "erbil", 0, profile="quick")
    tuned = RunSpec("train_eval", "proposed", "erbil", 0, profile="quick", overrides={"ppo.learning_rate": 1e-4})
    assert run_key(base) != run_key(tuned)


@pytest.mark.parametrize(("overrides", "message"), [
    ({"ppo.learnin_rate": 1e-4}, "PPOConfig has no field 'learnin_rate'.*allowed: use_lstm, learning_rate"),
    ({"sac.learning_rate": 1e-4}, "unknown config section 'sac'; this run has curriculum, env, events, ppo"),
    ({"learning_rate": 1e-4}, "unknown config section 'learning_rate'"),
    ({"curriculum.threshold": 1.5}, "'curriculum.threshold' = 1.5: CurriculumConfig.threshold must be in"),
    ({"ppo.use_lstm": 1}, "'ppo.use_lstm' = 1: expected bool"),
    ({"ppo.net": 3}, "ppo.net is a config"),
])
def test_bad_overrides_fail_with_the_key_and_the_allowed_ones(overrides, message):
    with pytest.raises(ValueError, match=message):
        build_configs(get_method("proposed"), QUICK, overrides=overrides)
