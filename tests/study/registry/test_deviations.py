"""The deviation register: every entry restores what it says, every paper value is matched or explained."""

from __future__ import annotations

from dataclasses import replace

import pytest

from unav_core.config import get_profile
from unav_core.report.deviation_report import NOT_MEASURED, register_frame, write_deviations
from unav_core.study.experiments.fidelity import (
    artifact_value,
    deviation_specs,
    paper_value_rows,
    uncovered_paper_values,
)
from unav_core.study.grid.runner import run_key
from unav_core.study.registry.deviations import (
    DEVIATIONS,
    ENGINEERED,
    PAPER_VALUES,
    Deviation,
    PaperValue,
    as_written_settings,
    get_deviation,
    one_switch_deviations,
)
from unav_core.study.registry.methods import get_method
from unav_core.study.registry.overrides import build_configs
from unav_core.study.registry.spec import RunSpec
from unav_core.study.runs.worlds import Study

QUICK = get_profile("quick")


@pytest.mark.parametrize("dev", [d for d in DEVIATIONS if d.restore], ids=lambda d: d.key)
def test_every_restoring_override_validates_changes_the_configs_and_the_run_key(dev):
    method = get_method(dev.method)
    assert build_configs(method, QUICK, overrides=dev.restore) != build_configs(method, QUICK)
    base = RunSpec("train_eval", dev.method, "erbil", 0, profile="quick")
    restored = RunSpec("train_eval", dev.method, "erbil", 0, profile="quick", overrides=dev.restore)
    assert run_key(restored) != run_key(base)


def test_the_register_covers_the_issues_list():
    keys = {d.key for d in DEVIATIONS}
    assert {"state_position", "local_map", "update_schedule", "batch_size_reading", "memory_length",
            "curriculum_signal", "shaping_form", "reward_constants", "wait_action", "step_limit_terminal",
            "greedy_evaluation", "reward_scale", "sac_standard", "road_slots", "sensor_model", "study_areas",
            "mesoscopic_sumo", "no_carla"} <= keys
    assert len(keys) == len(DEVIATIONS)
    assert {d.key for d in one_switch_deviations()} == {"state_position", "local_map", "update_schedule",
                                                       "memory_length", "curriculum_signal", "shaping_form"}
    assert get_deviation("no_carla").not_restorable.startswith("not possible here")
    with pytest.raises(ValueError, match="unknown deviation 'carla'"):
        get_deviation("carla")


def test_every_paper_value_matches_the_defaults_or_has_a_register_entry():
    assert uncovered_paper_values() == []
    rows = paper_value_rows().set_index("key")
    assert rows.loc["ppo.learning_rate", "matches"] and rows.loc["ppo.gamma", "matches"]
    assert rows.loc["train.total_episodes", "matches"]  # the quick profile trains the paper's 10,000 episodes
    assert rows.loc["profile.train_episodes", "artifact"] == 10_000 and rows.loc["profile.train_episodes", "matches"]
    assert get_deviation("quick_breadth").not_restorable  # breadth is the profile's, never the episodes
    assert rows.loc["optimizer", "artifact"] == "Adam" and rows.loc["optimizer", "matches"]
    assert not rows.loc["env.observe_position", "matches"]  # the engineered default is off
    assert not rows.loc["curriculum.window", "matches"]  # named without a value: always explained


def test_the_paper_value_rule_fails_without_the_entry_that_explains_a_value():
    without = [d for d in DEVIATIONS if d.key != "curriculum_constants"]
    assert {"curriculum.window", "curriculum.threshold", "difficulty.n_levels"} <= set(
        uncovered_paper_values(register=without))
    changed = [PaperValue("ppo.learning_rate", 1e-3, "a paper that says 1e-3")]
    assert uncovered_paper_values(changed) == ["ppo.learning_rate"]
    assert uncovered_paper_values([PaperValue("ppo.learning_rate", 3e-4, "Training configuration")]) == []


def test_paper_values_read_the_artifacts_fields_or_fail_clearly():
    assert artifact_value(PaperValue("sac.batch_size", 64, "x", method="sac")) == 64
    assert artifact_value(PaperValue("difficulty.n_levels", None, "x")) == 5
    with pytest.raises(ValueError, match="PPOConfig has no field 'learnin_rate'"):
        artifact_value(PaperValue("ppo.learnin_rate", 3e-4, "x"))
    with pytest.raises(ValueError, match="unknown section 'sac' for method 'proposed_engineered'"):
        artifact_value(PaperValue("sac.gamma", 0.99, "x"))
    assert {v.key for v in PAPER_VALUES} >= {"ppo.learning_rate", "ppo.gamma", "ppo.batch_size",
                                             "train.total_episodes", "optimizer", "curriculum.window",
                                             "curriculum.threshold", "difficulty.n_levels"}


def test_the_as_written_model_is_every_switch_on_the_engineered_model():
    settings = as_written_settings()
    for d in one_switch_deviations():
        assert d.restore.items() <= settings.items()
    proposed, engineered = get_method("proposed").settings, get_method(ENGINEERED).settings
    assert proposed == {**engineered, **settings}


def test_an_entry_needs_a_restore_or_a_reason():
    with pytest.raises(ValueError, match="either the overrides"):
        Deviation("x", "t", "p", "a", "w")
    with pytest.raises(ValueError, match="either the overrides"):
        Deviation("x", "t", "p", "a", "w", {"env.sensor_miss_rate": 0.0}, not_restorable="no")
    with pytest.raises(ValueError, match="one-switch deviation needs"):
        Deviation("x", "t", "p", "a", "w", not_restorable="no", one_switch=True)


def test_the_rendered_register_has_one_row_per_entry_and_the_effects(tmp_path):
    frame = register_frame({"shaping_form": "success 50.0 [40.0, 60.0] (n=3)"})
    assert list(frame["id"]) == [d.key for d in DEVIATIONS]
    effect = frame.set_index("id")["measured_effect"]
    assert effect["shaping_form"].startswith("success 50.0")
    assert effect["local_map"] == NOT_MEASURED
    with pytest.raises(ValueError, match="unknown deviations"):
        register_frame({"nope": "x"})
    _, md = write_deviations(tmp_path)
    text = md.read_text()
    assert "| state_position |" in text and "not possible here" in text and "env.observe_position" in text


def test_deviation_specs_flip_one_switch_at_a_time():
    assert deviation_specs(Study(replace(QUICK, one_switch=False), ("erbil", "baghdad"), {})) == []  # switched off
    study = Study(QUICK, ("erbil", "baghdad"), {})  # the quick profile trains it
    specs = deviation_specs(study, seeds=(0, 1, 2))
    assert len(specs) == 3 * (1 + len(one_switch_deviations()))
    assert deviation_specs(study) == specs  # by default the profile's first 3 seeds, as notebook 7 runs it
    assert {s.city for s in specs} == {"baghdad"} and {s.method for s in specs} == {ENGINEERED}
    assert [s.overrides for s in specs[::3]] == [{}] + [d.restore for d in one_switch_deviations()]
    assert len({run_key(s) for s in specs}) == len(specs)
    with pytest.raises(ValueError, match="at least 3 seeds"):
        deviation_specs(study, seeds=(0, 1))
    smoke = Study(get_profile("smoke"), ("baghdad",), {})  # one seed: the CI-sized profile runs with all it has
    assert len(deviation_specs(smoke, seeds=(0,))) == 1 + len(one_switch_deviations())
    with pytest.raises(ValueError, match="city 'mosul' has no data"):
        deviation_specs(study, city="mosul")
