"""The budget curve: which methods it follows, and its points from the main runs' snapshots."""

from __future__ import annotations

import pandas as pd

from unav_core.study import budget
from unav_core.study.budget import budget_methods
from unav_core.study.results import StudyResults


def test_budget_methods_are_the_proposed_and_the_strongest_learned_baselines():
    t6 = pd.DataFrame({"method": ["astar", "ppo", "ppo_lstm", "sac", "proposed", "oracle"],
                       "success_rate_pct": [90.0, 40.0, 55.0, 60.0, 70.0, 99.0]})
    assert budget_methods(t6) == ["proposed", "sac", "ppo_lstm"]  # planners never, the proposed method always
    assert budget_methods(t6, baselines=1) == ["proposed", "sac"]


def test_budget_curve_reads_the_main_runs_snapshots_and_trains_only_beyond(tiny, monkeypatch):
    # Table 6 of a finished study picks the methods; here it is given (the study's own grid is not run)
    monkeypatch.setattr(budget, "table6", lambda runs: pd.DataFrame({"method": ["ppo", "astar"],
                                                                    "success_rate_pct": [50.0, 90.0]}))
    res = StudyResults(tiny, pd.DataFrame(), pd.DataFrame())
    curve = budget.budget_curve(res, workers=1, progress=False)
    assert curve.methods == ["proposed", "ppo"] and curve.city == "mosul"  # the tiny study has no Baghdad
    assert sorted(curve.table["budget_episodes"].unique()) == [20, 60]  # 20 within the main runs, 60 beyond
    assert (curve.table["n_runs"] == 1).all() and curve.table["success_rate_pct"].between(0, 100).all()
