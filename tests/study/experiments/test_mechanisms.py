"""The mechanism ladders (issue 21): conditions as validated overrides at one scale, and their findings."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from unav_core.config import get_profile
from unav_core.report.tables.mechanism_tables import (
    BETTER,
    NO_DIFFERENCE,
    WORSE,
    finding_sentence,
    mechanism_figure,
    mechanism_table,
    selection_sentence,
    selection_table,
)
from unav_core.study.experiments.mechanisms import (
    AS_WRITTEN,
    LADDERS,
    OPTIMISATION_FIELDS,
    ORACLE_RUNG_PREFIX,
    Condition,
    Ladder,
    condition_of,
    get_ladder,
    ladder_scale,
    ladder_sizes,
    mechanism_specs,
    scale_statement,
)
from unav_core.study.grid.runner import run_key
from unav_core.study.registry.methods import get_method
from unav_core.study.registry.overrides import build_configs
from unav_core.study.runs.kinds import study_specs
from unav_core.study.runs.worlds import Study

QUICK, PAPER = get_profile("quick"), get_profile("paper")


def _study(profile=QUICK) -> Study:
    return Study(profile, ("erbil", "baghdad"), {})


@pytest.mark.parametrize("key", list(LADDERS))
def test_every_condition_validates_and_changes_the_run_key(key):
    study, ladder = _study(), get_ladder(key)
    specs = mechanism_specs(study, ladder)
    assert len({run_key(s) for s in specs}) == len(specs)  # no two runs alike
    ref = ladder.reference
    for cond in ladder.conditions[1:]:
        for method in set(ladder.methods_of(cond)) & set(ladder.methods_of(ref)):
            a = [s for s in specs if s.method == method and s.overrides.items() >= cond.overrides.items()]
            b = [s for s in specs if s.method == method and dict(s.overrides) == dict(ref.overrides)]
            assert a and b and run_key(a[0]) != run_key(b[0])
            assert build_configs(get_method(method), QUICK, overrides=a[0].overrides) != \
                build_configs(get_method(method), QUICK, overrides=b[0].overrides)


@pytest.mark.parametrize("key", [k for k, lad in LADDERS.items() if lad.kind == "train_eval"])
def test_within_a_ladder_every_condition_trains_at_one_scale(key):
    for profile in (QUICK, PAPER):
        study = _study(profile)
        specs = [s for s in mechanism_specs(study, key) if get_method(s.method).learned]
        episodes = {build_configs(get_method(s.method), profile, overrides=s.overrides).train.total_episodes
                    for s in specs}
        scale = ladder_scale(study, get_ladder(key))
        assert episodes == {scale.episodes}
        for cond in get_ladder(key).conditions:
            own = [s for s in specs if condition_of(get_ladder(key), study, _frame(s)).iloc[0] == cond.label]
            assert {(s.city, s.seed) for s in own} == {(c, sd) for c in scale.cities for sd in scale.seeds}
    quick = ladder_scale(_study(), get_ladder(key))
    assert quick.cities == ("baghdad",) and quick.seeds == (0, 1, 2) and quick.episodes == 10_000  # the paper's
    assert ladder_scale(_study(PAPER), get_ladder(key)).episodes == PAPER.train_episodes
    assert "10,000 episodes per run" in scale_statement(_study(), get_ladder(key))


def _frame(spec) -> pd.DataFrame:
    return pd.DataFrame({"method": [spec.method], "overrides": [json.dumps(dict(spec.overrides), sort_keys=True)]})


def test_the_dynamics_ladder_crosses_three_rate_levels_with_and_without_a_time_cost():
    ladder = get_ladder("dynamics")
    assert len(ladder.conditions) == 6
    levels = set()
    for cond in ladder.conditions:
        configs = build_configs(get_method("proposed"), QUICK, overrides=cond.overrides)
        levels.add((configs.events.obstacle_multiplier, configs.events.closure_multiplier))
        timed = configs.reward.time_cost_per_s > 0
        assert timed == cond.label.endswith("+ time cost")
        assert ({"astar", "astar_replan"} <= set(ladder.methods_of(cond))) != timed  # planners: per-step only
    assert levels == {(1.0, 1.0), (3.0, 10.0), (10.0, 30.0)}
    assert ladder.contrast == ("proposed", "astar")


LEAVE_ONE_OUT = ("memory", "information", "shaping", "curriculum")


@pytest.mark.parametrize("key", LEAVE_ONE_OUT)
def test_a_leave_one_out_rung_switches_one_component_of_the_as_written_model_and_none_of_its_optimisation(key):
    """Every rung trains the as-written Proposed Method with its own overrides only; none touches the settings
    that fix the number and size of gradient steps, so each rung gets the reference's optimisation."""
    ladder, as_written = get_ladder(key), build_configs(get_method(AS_WRITTEN), QUICK)
    assert ladder.methods == (AS_WRITTEN,) and not ladder.reference.overrides
    for cond in ladder.conditions:
        assert ladder.methods_of(cond) == (AS_WRITTEN,)
        assert not set(cond.overrides) & set(OPTIMISATION_FIELDS), cond.label
        rung = build_configs(get_method(AS_WRITTEN), QUICK, overrides=cond.overrides)
        for name in OPTIMISATION_FIELDS:
            attr = name.split(".")[1]
            assert getattr(rung.learner, attr) == getattr(as_written.learner, attr), (cond.label, name)
        changed = {f"{s}.{f}" for s in ("env", "reward", "curriculum", "sampler", "learner")
                   for f in vars(getattr(as_written, s))
                   if getattr(getattr(rung, s), f) != getattr(getattr(as_written, s), f)}
        assert len(changed) <= 2 and (cond is ladder.reference) == (not changed), (cond.label, changed)


def test_the_oracle_rung_is_marked_and_never_in_a_table_of_the_paper():
    """The privileged route length is an upper bound: only the information ladder's rung labelled as oracle
    information switches it on; no method's settings and no run of Tables 5-8 (the paper profile's grid) do."""
    oracle = [c for lad in LADDERS.values() for c in lad.conditions if c.overrides.get("env.privileged_route_length")]
    assert [c.label.startswith(ORACLE_RUNG_PREFIX) for c in oracle] == [True]
    paper = _study(PAPER)
    for spec in study_specs(paper):
        if get_method(spec.method).learned:
            env = build_configs(get_method(spec.method), PAPER, overrides=spec.overrides).env
            assert not env.privileged_route_length, spec


def test_the_budget_ladder_is_the_budget_curve():
    specs = mechanism_specs(_study(), "budget")
    assert {s.kind for s in specs} == {"budget"} and {s.city for s in specs} == {"baghdad"}
    sizes = ladder_sizes(_study()).set_index("ladder")
    assert sizes.loc["budget", "episodes_per_run"] == QUICK.budget_episodes
    assert sizes.loc["memory", "runs"] == 3 * 3  # 3 rungs of the as-written model × 3 seeds on Baghdad


def test_a_bad_override_names_its_key():
    bad = Ladder("bad", "?", (Condition("ref"), Condition("typo", {"env.observe_visted": True})), ("ppo",))
    with pytest.raises(ValueError, match="observe_visted"):
        mechanism_specs(_study(), bad)
    with pytest.raises(ValueError, match="distinct"):
        Ladder("dup", "?", (Condition("a"), Condition("a")), ("ppo",))
    with pytest.raises(KeyError, match="known: memory"):
        get_ladder("nope")


TOY = Ladder("toy", "Does the flag help?", (Condition("ref"), Condition("flag", {"env.observe_visited": True})),
             ("ppo",))


def _episodes(condition: str, seed: int, successes: int) -> pd.DataFrame:
    return pd.DataFrame({
        "method": "ppo", "city": "baghdad", "seed": seed, "condition": condition, "eval_city": "baghdad",
        "eval_set": "held_out", "action_mode": "greedy", "success": [1] * successes + [0] * (4 - successes),
        "collision": 0, "path_length_m": 100.0, "shortest_length_m": 100.0, "travel_time_s": 10.0})


def _table(ref: list[int], flag: list[int]) -> pd.DataFrame:
    frames = [_episodes("ref", s, k) for s, k in enumerate(ref)] + [_episodes("flag", s, k) for s, k in enumerate(flag)]
    return mechanism_table(pd.concat(frames, ignore_index=True), TOY, scale="Scale: toy.")


def test_a_gap_a_loss_and_a_coin_flip_give_three_findings():
    gap, loss = _table([1, 1, 2, 1, 2], [3, 4, 4, 3, 4]), _table([3, 4, 4, 3, 4], [1, 1, 2, 1, 2])
    flip = _table([1, 2, 3], [3, 2, 1])
    assert gap.set_index("condition").loc["flag", "p_better_success"] == pytest.approx(1.0)
    assert gap.set_index("condition").loc["flag", "p_better_success_p"] == pytest.approx(2 / 252)  # exact, 5 vs 5
    assert gap.set_index("condition").loc["flag", "difference"] == BETTER
    assert loss.set_index("condition").loc["flag", "difference"] == WORSE
    assert flip.set_index("condition").loc["flag", "p_better_success"] == pytest.approx(0.5)
    assert flip.set_index("condition").loc["flag", "difference"] == NO_DIFFERENCE
    sentences = [finding_sentence(t) for t in (gap, loss, flip)]
    assert sentences[0].startswith("Toy ladder: flag beats 'ref'") and "(n=5)" in sentences[0]
    assert "loses to it" in sentences[1]
    assert "no difference found" in sentences[2]
    assert len(set(sentences)) == 3
    assert gap.loc[0, "success_rate_pct"] == pytest.approx(100 * (4 / 12))  # IQM of 5 runs: the middle 3
    # 3 runs all above 3: the two-sided exact p cannot go below 2 / 20 = 0.10, so no finding at n = 3
    few = _table([1, 1, 2], [3, 4, 4]).set_index("condition").loc["flag"]
    assert few["p_better_success"] == pytest.approx(1.0) and few["p_better_success_p"] == pytest.approx(0.10)
    assert few["difference"] == NO_DIFFERENCE
    assert "Scale: toy." in gap.attrs["header"]
    gap.attrs["ladder"] = "fair_baselines"  # a two-word ladder key is named as words
    assert finding_sentence(gap).startswith("Fair baselines ladder: flag beats 'ref'")
    mechanism_figure(gap)


def test_one_run_per_city_gives_no_interval_and_no_finding():
    one = _table([1], [4])  # the flag wins its single pair of runs: no run-to-run spread to resample
    row = one.set_index("condition").loc["flag"]
    assert row["p_better_success"] == pytest.approx(1.0) and np.isnan(row["p_better_success_lo"])
    assert row["difference"] == NO_DIFFERENCE
    assert "no finding — fewer than 2 runs per city" in finding_sentence(one)


SELECT = Ladder("select", "Which configuration?", (Condition("defaults"), Condition("a", {}, ("ppo",)),
                                                    Condition("b", {}, ("sac",))), ("ppo", "sac"),
                select_on_validation=True)


def _selection_episodes(runs: dict[tuple[str, str], tuple[list[int], list[int]]]) -> pd.DataFrame:
    frames = [_episodes(cond, seed, k).assign(method=method, eval_set=eval_set)
              for (method, cond), sets in runs.items()
              for eval_set, successes in zip(("validation", "held_out"), sets) for seed, k in enumerate(successes)]
    return pd.concat(frames, ignore_index=True)


def test_the_selection_reads_validation_only_then_reports_held_out():
    episodes = _selection_episodes({
        ("ppo", "defaults"): ([1] * 5, [1, 1, 2, 1, 2]), ("ppo", "a"): ([3] * 5, [3, 4, 4, 3, 4]),
        # b wins on the held-out tasks but loses on validation: a held-out selection would pick it
        ("sac", "defaults"): ([2] * 5, [1] * 5), ("sac", "b"): ([1] * 5, [4] * 5)})
    selected = selection_table(episodes, SELECT)
    table = selected.set_index("method")
    assert table.loc["ppo", "condition"] == "a" and table.loc["sac", "condition"] == "defaults"
    assert table.loc["ppo", "validation_success_pct"] == pytest.approx(75.0)
    assert table.loc["ppo", "success_rate_pct"] == pytest.approx(100 * 11 / 12)  # IQM of 5 runs: the middle 3
    assert table.loc["ppo", "difference"] == BETTER and table.loc["sac", "difference"] == NO_DIFFERENCE
    assert table.loc["sac", "success_rate_pct"] == pytest.approx(25.0)
    sentence = selection_sentence(selected)
    assert "lowest after selection: SAC, below PPO" in sentence and "(n=5)" in sentence
    # the defaults arm says why it is not the main grid's cell: it holds the validation tasks back too
    assert "'defaults' is not the main grid's runs" in selected.attrs["header"]
    assert "10 training tasks per scenario back" in selected.attrs["header"]
    tie = _selection_episodes({("ppo", "defaults"): ([2, 2, 2], [1, 1, 1]), ("ppo", "a"): ([2, 2, 2], [4, 4, 4])})
    assert selection_table(tie, SELECT).loc[0, "condition"] == "defaults"  # a tie keeps the first in ladder order
    with pytest.raises(ValueError, match="no validation episodes"):
        selection_table(episodes[episodes["eval_set"] == "held_out"], SELECT)


def test_a_table_without_its_reference_is_refused():
    with pytest.raises(ValueError, match="reference condition 'ref'"):
        mechanism_table(pd.concat([_episodes("flag", s, 2) for s in range(3)], ignore_index=True), TOY)
    only_ref = _table([1, 2, 3], [])
    assert np.isnan(only_ref.loc[0, "p_better_success"])
    with pytest.raises(ValueError, match="no row is compared"):
        finding_sentence(only_ref)


def test_the_smoke_profile_runs_two_conditions_of_each_ladder_and_says_so():
    study = _study(get_profile("smoke"))
    specs = mechanism_specs(study, "memory")
    labels = set(condition_of(get_ladder("memory"), study, pd.concat([_frame(s) for s in specs])))
    assert labels == {c.label for c in get_ladder("memory").conditions[:2]}
    assert "(2 of 3 conditions)" in scale_statement(study, get_ladder("memory"))


def test_a_ladder_trains_through_the_run_grid_and_ends_in_a_finding(monkeypatch):
    """End to end on the tiny real study (two cities, 800 m, 40 episodes), 3 seeds: the visited flag
    and per-step misses train through PPO, and the table and sentence come from the real runs."""
    from dataclasses import replace

    from conftest import TINY

    from unav_core import config
    from unav_core.study.experiments.mechanisms import mechanism_study
    from unav_core.study.runs.worlds import get_study

    monkeypatch.setitem(config.PROFILES, "tiny3", replace(TINY, name="tiny3", seeds=(0, 1, 2)))
    get_study.cache_clear()
    try:
        ladder = Ladder("toy", "Do visits and per-step misses change anything?", (
            Condition("ref"), Condition("visited, misses per step",
                                        {"env.observe_visited": True, "env.sensor_miss_redraw": "step"})), ("ppo",))
        episodes = mechanism_study("tiny3", ladder, cities=("erbil",), workers=1, progress=False)
        table = mechanism_table(episodes, ladder, scale=scale_statement(get_study("tiny3"), ladder, cities=("erbil",)))
    finally:
        get_study.cache_clear()
    assert list(table["condition"]) == ["ref", "visited, misses per step"] and set(table["n_runs"]) == {3}
    assert table["success_rate_pct"].between(0, 100).all()
    sentence = finding_sentence(table)
    assert sentence.startswith("Toy ladder:") and "(n=3)" in sentence
    assert "erbil, seeds [0, 1, 2], trained 40 episodes" in table.attrs["header"]


def test_the_contrast_compares_two_methods_within_each_condition():
    from unav_core.report.tables.mechanism_tables import contrast_sentence

    pair = Ladder("pair", "?", (Condition("ref"), Condition("flag", {"env.observe_visited": True})),
                  ("ppo_lstm", "ppo"), contrast=("ppo_lstm", "ppo"))

    def eps(method, condition, ks):
        return pd.concat([_episodes(condition, s, k).assign(method=method) for s, k in enumerate(ks)])

    frames = [eps("ppo_lstm", "ref", [1, 2, 3, 2, 2]), eps("ppo", "ref", [3, 2, 1, 2, 2]),
              eps("ppo_lstm", "flag", [3, 4, 4, 3, 4]), eps("ppo", "flag", [1, 1, 2, 1, 2])]
    table = mechanism_table(pd.concat(frames, ignore_index=True), pair).set_index(["condition", "method"])
    assert table.loc[("flag", "ppo_lstm"), "contrast_p_better"] == pytest.approx(1.0)
    assert table.loc[("ref", "ppo_lstm"), "contrast_p_better"] == pytest.approx(0.5)
    assert np.isnan(table.loc[("ref", "ppo"), "contrast_p_better"])
    sentence = contrast_sentence(mechanism_table(pd.concat(frames, ignore_index=True), pair))
    assert sentence.startswith("PPO-LSTM vs PPO: PPO-LSTM beats PPO where flag;") and "other 1 of 2" in sentence
    with pytest.raises(ValueError, match="no condition trains both"):
        contrast_sentence(_table([1, 2, 3], [3, 2, 1]))
