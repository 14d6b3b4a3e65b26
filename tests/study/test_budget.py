"""Which methods the budget curve follows."""

from __future__ import annotations

import pandas as pd

from unav_core.study.budget import budget_methods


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
