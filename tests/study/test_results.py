"""Paper-table builders on hand-made evaluation episodes (no training needed)."""

from __future__ import annotations

import pandas as pd
import pytest

from unav_core.study import results

REASONS = {"basra": "no road data for Basra", "najaf": "no road data for Najaf", "diyala": "no road data"}


def _rows(method, city, seed, n_success, n=10, *, eval_city=None, collisions=0, conv=float("nan"),
          scenario="congestion"):
    return [{"method": method, "city": city, "seed": seed, "eval_city": eval_city or city, "scenario_key": scenario,
             "success": i < n_success, "collision": n_success <= i < n_success + collisions,
             "path_length_m": 1000.0, "shortest_length_m": 800.0, "travel_time_s": 120.0,
             "convergence_episodes": conv} for i in range(n)]


@pytest.fixture
def episodes() -> pd.DataFrame:
    rows = []
    for city in ("baghdad", "mosul", "erbil"):
        rows += _rows("proposed", city, 0, 9, conv=400.0) + _rows("proposed", city, 1, 7, collisions=1, conv=600.0)
        rows += _rows("astar", city, 0, 5, collisions=3) + _rows("astar", city, 1, 5, collisions=3)
        rows += _rows("ppo", city, 0, 6, conv=800.0) + _rows("ppo_lstm", city, 0, 7, conv=700.0)
    rows += _rows("proposed", "baghdad", 0, 4, eval_city="erbil")  # transfer: trained on Baghdad
    return pd.DataFrame(rows)


def test_table5_lists_every_city_and_averages_seeds(episodes):
    t5 = results.table5(episodes, REASONS)
    assert t5["city"].tolist() == ["baghdad", "mosul", "basra", "najaf", "diyala", "erbil"]
    erbil = t5.set_index("city").loc["erbil"]
    assert erbil["success_rate_pct"] == pytest.approx(80.0)  # (90 + 70) / 2, own-city episodes only
    assert erbil["collision_rate_pct"] == pytest.approx(5.0)
    assert erbil["convergence_episodes"] == pytest.approx(500.0)
    assert t5.set_index("city").loc["basra", "status"] == "no data"


def test_table6_orders_methods_and_blanks_planner_convergence(episodes):
    t6 = results.table6(episodes).set_index("method")
    assert list(t6.index) == ["astar", "ppo", "ppo_lstm", "proposed"]
    assert t6.loc["astar", "label"] == "A*"
    assert t6.loc["astar", "success_rate_pct"] == pytest.approx(50.0)
    assert t6.loc["astar", "collision_rate_pct"] == pytest.approx(30.0)
    assert pd.isna(t6.loc["astar", "convergence_episodes"])


def test_table7_has_a_row_per_city_and_method(episodes):
    t7 = results.table7(episodes, REASONS)
    assert set(t7.loc[t7.city == "najaf", "status"]) == {"no data"}
    assert len(t7[t7.city == "najaf"]) == len(results.TABLE7_METHODS)
    row = t7[(t7.city == "mosul") & (t7.method == "ppo")].iloc[0]
    assert row["success_rate_pct"] == pytest.approx(60.0) and row["label"] == "DRL"


def test_generalization_uses_only_unseen_models(episodes):
    gen = results.generalization_table(episodes, REASONS).set_index("city")
    assert gen.loc["erbil", "seen_success_rate_pct"] == pytest.approx(80.0)
    assert gen.loc["erbil", "success_rate_pct"] == pytest.approx(40.0)
    assert gen.loc["erbil", "generalization_score"] == pytest.approx(0.5)
    assert gen.loc["erbil", "trained_on"] == "baghdad"
    assert pd.isna(gen.loc["mosul", "success_rate_pct"])
