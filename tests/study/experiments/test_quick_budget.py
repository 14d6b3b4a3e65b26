"""The quick profile trains the paper's budget: every learned run it plans has 10,000 episodes."""

from __future__ import annotations

from dataclasses import replace

import pytest

from unav_core.config import get_profile
from unav_core.study.experiments.fidelity import deviation_specs
from unav_core.study.experiments.mechanisms import LADDERS, ladder_runs
from unav_core.study.experiments.profile_estimate import notebook_runs
from unav_core.study.registry.methods import get_method
from unav_core.study.registry.overrides import build_configs
from unav_core.study.runs.kinds import generalization_specs, study_specs
from unav_core.study.runs.worlds import Study

PAPER_EPISODES = 10_000
"""The paper's training budget (Section 5: 10,000 episodes), not ours to change."""


def _study(name: str = "quick", **fields) -> Study:
    return Study(replace(get_profile(name), **fields), ("baghdad", "mosul", "erbil"), {})


FULL_BREADTH = {"table8_cities": None, "generalization_cities": None, "ladders": None, "one_switch": True}
"""The quick profile with what it moves to the paper profile put back: every kind of run, at quick's scale."""


@pytest.mark.parametrize("breadth", [{}, FULL_BREADTH], ids=["quick", "quick-full-breadth"])
def test_every_learned_run_the_quick_study_plans_trains_the_papers_10000_episodes(breadth):
    study = _study(**breadth)
    planned = notebook_runs(study)
    learned = [s for specs in planned.values() for s in specs if get_method(s.method).learned]
    kinds = {s.kind for s in learned}
    assert {"train_eval", "budget", "loco", "spatial"} <= kinds
    if breadth:
        assert planned["07_ablation.ipynb"] and planned["14_mechanisms.ipynb"]
    for spec in learned:
        train = build_configs(get_method(spec.method), study.profile, overrides=spec.overrides).train
        assert train.total_episodes == PAPER_EPISODES, (spec, train.total_episodes)


def test_the_quick_breadth_keeps_tables_5_to_7_the_one_switch_study_and_baghdads_hold_outs_and_moves_the_rest():
    study = _study()
    grid = study_specs(study)
    for method in ("proposed", "proposed_engineered", "ppo", "ppo_lstm", "sac"):  # Tables 5-7: 3 cities x 3 seeds
        assert {(s.city, s.seed) for s in grid if s.method == method} == {
            (c, sd) for c in study.cities for sd in (0, 1, 2)}, method
    assert not [s for s in grid if s.method in ("no_lstm", "no_curriculum", "distance_only", "no_shaping")]
    held_out = generalization_specs(study)  # Baghdad held out: leave-one-city-out and spatial, 3 seeds each
    assert sorted((s.kind, s.city, s.seed) for s in held_out) == sorted(
        (k, "baghdad", sd) for k in ("loco", "spatial") for sd in (0, 1, 2))
    switches = deviation_specs(study)  # the engineered model and its 6 switches x 3 seeds, on Baghdad
    assert len(switches) == 7 * 3 and {s.city for s in switches} == {"baghdad"}
    assert [key for key in LADDERS if ladder_runs(study, key)] == ["budget"]  # snapshots of the main runs


def test_the_paper_profile_trains_every_ablation_city_and_ladder():
    paper = _study("paper")
    grid = study_specs(paper)
    assert {s.city for s in grid if s.method == "no_shaping"} == set(paper.cities)
    assert {s.city for s in generalization_specs(paper)} == set(paper.cities)
    assert paper.profile.ladders is None and paper.profile.train_episodes == PAPER_EPISODES
    assert len(deviation_specs(paper)) == 7 * 3  # the engineered model and its 6 switches x 3 seeds
