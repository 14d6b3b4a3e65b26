"""Which methods the budget curve follows."""

from __future__ import annotations

import pandas as pd

from unav_core.study.budget import budget_methods


def test_budget_methods_are_the_proposed_and_the_strongest_learned_baselines():
    t6 = pd.DataFrame({"method": ["astar", "ppo", "ppo_lstm", "sac", "proposed", "oracle"],
                       "success_rate_pct": [90.0, 40.0, 55.0, 60.0, 70.0, 99.0]})
    assert budget_methods(t6) == ["proposed", "sac", "ppo_lstm"]  # planners never, the proposed method always
    assert budget_methods(t6, baselines=1) == ["proposed", "sac"]
