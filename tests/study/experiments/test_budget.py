"""The budget curve: which methods it follows, and its points from the main runs' snapshots."""

from __future__ import annotations

import pandas as pd

from unav_core.report.tables import study_tables
from unav_core.study.analysis.results import StudyResults
from unav_core.study.experiments import budget
from unav_core.study.experiments.budget import budget_methods


def _runs(success: dict[str, list[float]]) -> pd.DataFrame:
    """Greedy own-city held-out runs, two cities, with the given success per method."""
    rows = [{"method": m, "city": city, "seed": seed, "eval_city": city, "eval_set": "held_out",
             "action_mode": "greedy", "success_rate_pct": s, "collapsed": False}
            for m, values in success.items() for seed, s in enumerate(values) for city in ("baghdad", "erbil")]
    return pd.DataFrame(rows)


def test_budget_methods_are_the_proposed_and_the_strongest_learned_baselines():
    runs = _runs({"astar": [90.0] * 3, "ppo": [40.0] * 3, "ppo_lstm": [55.0, 50.0, 60.0], "sac": [60.0] * 3,
                  "proposed": [70.0] * 3, "oracle": [99.0] * 3})
    assert budget_methods(runs) == ["proposed", "sac", "ppo_lstm"]  # planners never, the proposed method always
    assert budget_methods(runs, baselines=1) == ["proposed", "sac"]


def test_budget_curve_reads_the_main_runs_snapshots_and_trains_only_beyond(tiny, monkeypatch):
    # The main grid's results pick the methods; here they are given (the study's own grid is not run)
    monkeypatch.setattr(budget, "budget_methods", lambda runs: ["proposed", "ppo"])
    res = StudyResults(tiny, pd.DataFrame(), pd.DataFrame(), pd.DataFrame())
    curve = budget.budget_curve(res, workers=1, progress=False)
    table = study_tables.budget_table(curve.runs)
    assert curve.methods == ["proposed", "ppo"] and curve.city == "mosul"  # the tiny study has no Baghdad
    assert sorted(table["budget_episodes"].unique()) == [20, 60]  # 20 within the main runs, 60 beyond
    assert (table["n_runs"] == 1).all() and table["success_rate_pct"].between(0, 100).all()
