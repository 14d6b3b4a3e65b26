"""The ladder tables' rules at small n: exact p beside P(better), Holm over the ladder's family (hand-computed)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from unav_core.report.tables.mechanism_tables import (
    BETTER,
    NO_DIFFERENCE,
    WORSE,
    difference,
    finding_sentence,
    mechanism_table,
)
from unav_core.study.experiments.mechanisms import Condition, Ladder

ONE = Ladder("one", "Does the flag help?", (Condition("ref"), Condition("flag", {"env.observe_visited": True})),
             ("ppo",))
TWO = Ladder("two", "Do the flags help?", (Condition("ref"), Condition("flag", {"env.observe_visited": True}),
                                           Condition("other", {"env.observe_visited": False})), ("ppo",))


def _episodes(condition: str, seed: int, successes: int, tasks: int = 10) -> pd.DataFrame:
    return pd.DataFrame({
        "method": "ppo", "city": "baghdad", "seed": seed, "condition": condition, "eval_city": "baghdad",
        "eval_set": "held_out", "action_mode": "greedy", "success": [1] * successes + [0] * (tasks - successes),
        "collision": 0, "path_length_m": 100.0, "shortest_length_m": 100.0, "travel_time_s": 10.0})


def _table(ladder: Ladder, runs: dict[str, list[int]]) -> pd.DataFrame:
    frames = [_episodes(cond, s, k) for cond, ks in runs.items() for s, k in enumerate(ks)]
    return mechanism_table(pd.concat(frames, ignore_index=True), ladder).set_index("condition")


def test_three_runs_above_three_are_no_finding():
    t = _table(ONE, {"ref": [1, 1, 2], "flag": [6, 7, 8]})
    row = t.loc["flag"]
    # every flag run beats every reference run: P = 1, but the exact two-sided p is 2 / C(6, 3) = 0.10
    assert row["p_better_success"] == 1.0 and row["p_better_success_p"] == pytest.approx(0.10)
    assert np.isnan(row["p_better_success_lo"])  # no [1, 1] interval from 3 runs against 3
    assert row["difference"] == NO_DIFFERENCE
    assert row["estimator"] == "mean" and row["ci_covers"].startswith("Student t over 3 run means")
    sentence = finding_sentence(t.reset_index())
    assert "no difference found" in sentence
    # and it says why: at 3 against 3 no difference of any size can be found (smallest p 0.10 > 0.05)
    assert row["smallest_possible_p"] == pytest.approx(0.10)
    assert "at n=3 runs per condition no difference of any size could have been found" in sentence
    assert "0.1 > 0.05" in sentence


def test_four_runs_above_four_differ_alone_but_not_in_a_family_of_two():
    alone = _table(ONE, {"ref": [1, 1, 2, 2], "flag": [6, 7, 8, 9]}).loc["flag"]
    # 2 of C(8, 4) = 70 relabellings as extreme: p = 0.0286 <= 0.05, one comparison: Holm leaves it
    assert alone["p_better_success_p"] == pytest.approx(2 / 70) and alone["p_better_success_p_holm"] == \
        pytest.approx(2 / 70)
    assert alone["difference"] == BETTER  # decided by the p: the fully separated runs resample to [1, 1], left blank
    assert np.isnan(alone["p_better_success_lo"])
    family = _table(TWO, {"ref": [1, 1, 2, 2], "flag": [6, 7, 8, 9], "other": [6, 7, 8, 9]})
    # two comparisons at p = 2/70 each: Holm gives 2 * 2/70 = 0.057 > 0.05 to both, so neither differs
    assert family["p_better_success_p_holm"].dropna().tolist() == pytest.approx([4 / 70, 4 / 70])
    assert set(family["difference"].drop("ref")) == {NO_DIFFERENCE}
    # five runs against five: 2 / 252 = 0.0079, Holm over two 0.016: both differ
    five = _table(TWO, {"ref": [0, 1, 1, 2, 2], "flag": [6, 7, 8, 9, 9], "other": [0, 0, 1, 1, 1]})
    assert five.loc["flag", "difference"] == BETTER and five.loc["flag", "p_better_success_p_holm"] == \
        pytest.approx(2 * 2 / 252)
    assert five.loc["other", "difference"] == NO_DIFFERENCE  # P(better) 0.26, p well above 0.05


def test_the_difference_rule_reads_the_adjusted_p():
    assert difference(0.9, 0.05) == BETTER and difference(0.1, 0.04) == WORSE
    assert difference(0.9, 0.051) == NO_DIFFERENCE and difference(0.9, float("nan")) == NO_DIFFERENCE
    assert difference(0.5, 0.01) == NO_DIFFERENCE


def test_each_component_both_ways_with_its_own_sign():
    """Added to the engineered model: variant - engineered; kept in the as-written model: as written - rung.
    A rung that beats the as-written model means the component hurts there."""
    from unav_core.report.tables.mechanism_tables import HELPS, HURTS, components_sentence, components_table
    from unav_core.study.experiments.mechanisms import LADDERS, leave_one_out_rung
    from unav_core.study.registry.deviations import one_switch_deviations

    keys = {d.key for d in one_switch_deviations()}
    removed = [c.removes for lad in LADDERS.values() for c in lad.conditions if c.removes]
    assert set(removed) <= keys and len(removed) == len(set(removed))  # one rung per component at most
    for key in keys:  # every component has its rung in an as-written ladder, or a reason
        rung = leave_one_out_rung(key)
        assert isinstance(rung, str) or (rung[0].methods == ("proposed",) and rung[1].removes == key), key
    one_switch = pd.DataFrame({
        "variant": ["engineered", "local_map", "shaping_form"], "success_rate_pct": [50.0, 60.0, 40.0],
        "n_runs": [3, 3, 3], "p_better_success": [np.nan, 1.0, 0.0], "p_better_success_p_holm": [np.nan, 0.01, 0.02]})
    shaping = pd.DataFrame({"condition": ["as written: literal Eq. 5 (-tau d_geo every step)",
                                          "potential-based (Ng et al. 1999)"],
                            "success_rate_pct": [30.0, 45.0], "reference_success_pct": [np.nan, 30.0],
                            "n_runs": [3, 3], "p_better_success_p_holm": [np.nan, 0.03],
                            "difference": [NO_DIFFERENCE, BETTER]})
    table = components_table(one_switch, {"shaping": shaping}).set_index("component")
    assert table.loc["local_map", "added_effect_pts"] == pytest.approx(10.0)
    assert table.loc["local_map", "added"] == HELPS
    assert table.loc["shaping_form", "added_effect_pts"] == pytest.approx(-10.0)
    assert table.loc["shaping_form", "added"] == HURTS
    # the rung without literal shaping beats the as-written model by 15 points: keeping literal shaping hurts
    assert table.loc["shaping_form", "kept_effect_pts"] == pytest.approx(-15.0)
    assert table.loc["shaping_form", "kept"] == HURTS
    assert table.loc["local_map", "kept_status"] == "the information ladder has no runs in this profile"
    assert table.loc["update_schedule", "added_status"].startswith("no one-switch runs")
    assert table.loc["update_schedule", "kept_status"].startswith("no rung")
    sentence = components_sentence(table.reset_index())
    assert "shaping_form: added to the engineered model -10.0 pts (hurts, n=3); kept in the as-written model " \
           "-15.0 pts (hurts, n=3)" in sentence
