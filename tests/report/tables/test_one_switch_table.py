"""The one-switch table's statistics at 3 runs a side (hand-computed): the shared cell interval, exact p, Holm."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from unav_core.study.experiments.fidelity import BASELINE, measured_effects, one_switch_table
from unav_core.study.registry.deviations import ENGINEERED, get_deviation


def _episodes(overrides: dict, seed: int, successes: list[int], collisions: list[int]) -> pd.DataFrame:
    return pd.DataFrame({
        "method": ENGINEERED, "city": "erbil", "seed": seed, "overrides": json.dumps(overrides, sort_keys=True),
        "eval_city": "erbil", "eval_set": "held_out", "action_mode": "greedy", "success": successes,
        "collision": collisions, "path_length_m": 100.0, "shortest_length_m": 100.0, "travel_time_s": 10.0})


def _frames() -> list[pd.DataFrame]:
    """Engineered: 1/4, 2/4, 3/4 successes over 3 seeds; the shaping switch: all succeed, none collides."""
    switch = get_deviation("shaping_form").restore
    frames = []
    for seed in range(3):
        frames.append(_episodes({}, seed, [1] * (seed + 1) + [0] * (3 - seed), [0] * (seed + 1) + [1] * (3 - seed)))
        frames.append(_episodes(switch, seed, [1, 1, 1, 1], [0, 0, 0, 0]))
    return frames


def test_three_switched_runs_above_three_are_p_one_tenth_and_holm_two_tenths():
    table = one_switch_table(pd.concat(_frames(), ignore_index=True)).set_index("variant")
    row = table.loc["shaping_form"]
    # all 3 runs at 100 % of 4 tasks: the mean, widened to the Wilson interval of 4/4, [51.0, 100]
    assert (row["estimator"], row["success_rate_pct"]) == ("mean", 100.0)
    assert row["success_rate_pct_lo"] == pytest.approx(100 * 4 / (4 + 1.959964**2), abs=1e-3)
    # P(better) = 1 from 3 runs against 3: no interval, exact p 0.10; two comparisons: Holm 0.20 each
    assert row["p_better_success"] == 1.0 and np.isnan(row["p_better_success_lo"])
    assert row["p_better_success_p"] == pytest.approx(0.10) and row["p_fewer_collisions_p"] == pytest.approx(0.10)
    assert row["p_better_success_p_holm"] == pytest.approx(0.20) and row["p_fewer_collisions_p_holm"] == \
        pytest.approx(0.20)
    assert np.isnan(table.loc[BASELINE, "p_better_success_p"])
    effect = measured_effects(table.reset_index())["shaping_form"]
    assert effect.startswith("success 100.0 [51.0, 100.0] (n=3) vs engineered 50.0; P(better) 1.00 (n=3), p = 0.1, "
                             "Holm 0.2")


def test_the_one_switch_table_compares_each_switch_with_the_engineered_model():
    frames = _frames()
    table = one_switch_table(pd.concat(frames, ignore_index=True)).set_index("variant")
    assert list(table.index) == [BASELINE, "shaping_form"]
    assert table.loc[BASELINE, "success_rate_pct"] == pytest.approx(50.0)  # IQM of 3 runs = their mean
    assert table.loc["shaping_form", "success_rate_pct"] == pytest.approx(100.0)
    assert table.loc["shaping_form", "p_better_success"] == pytest.approx(1.0)
    assert table.loc["shaping_form", "p_fewer_collisions"] == pytest.approx(1.0)
    assert np.isnan(table.loc[BASELINE, "p_better_success"]) and table.loc["shaping_form", "n_runs"] == 3
    effects = measured_effects(table.reset_index())
    assert set(effects) == {"shaping_form"} and effects["shaping_form"].startswith(
        # the cell interval at 3 runs: Student t over the run means, widened to the Wilson interval of the
        # 4 tasks of one run (4 / (4 + 1.96^2) = 0.510), never the zero-width [100, 100] of the old bootstrap
        "success 100.0 [51.0, 100.0] (n=3) vs engineered 50.0; P(better) 1.00 (n=3), p = 0.1, Holm 0.2")
    with pytest.raises(ValueError, match="no runs of the engineered model"):
        one_switch_table(pd.concat(frames[1::2], ignore_index=True))
