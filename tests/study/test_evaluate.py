"""Evaluation metrics and their confidence intervals, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from unav_core.study.evaluate import bootstrap_ci, episode_metrics, generalization_score, summarize


def _episodes(success, collision, path, shortest):
    n = len(success)
    return pd.DataFrame({"success": success, "collision": collision, "path_length_m": path,
                         "shortest_length_m": shortest, "travel_time_s": np.full(n, 60.0)})


def test_episode_metrics_by_hand():
    df = _episodes([True, True, False, False], [False, False, True, False], [1200.0, 900.0, 50.0, 4000.0],
                   [1000.0, 900.0, 800.0, 700.0])
    m = episode_metrics(df)
    assert m["success_rate_pct"] == 50.0
    assert m["collision_rate_pct"] == 25.0
    assert m["path_length_m"] == pytest.approx(1050.0)  # successful episodes only
    assert m["path_ratio"] == pytest.approx((1.2 + 1.0) / 2)


def test_metrics_without_success_are_nan_not_zero():
    m = episode_metrics(_episodes([False], [True], [10.0], [100.0]))
    assert m["success_rate_pct"] == 0.0 and np.isnan(m["path_length_m"])


def test_bootstrap_ci_degenerate_and_bounded():
    assert bootstrap_ci([70.0]) == (70.0, 70.0)
    assert all(np.isnan(bootstrap_ci([])))
    lo, hi = bootstrap_ci([60.0, 80.0], n_boot=4000)
    # resampling two values gives means 60, 70, 80 with probabilities 1/4, 1/2, 1/4
    assert lo == 60.0 and hi == 80.0
    lo, hi = bootstrap_ci(np.linspace(0, 100, 50))
    assert lo < 50.0 < hi and hi - lo < 20.0


def test_summarize_mean_and_ci_per_group():
    per_seed = pd.DataFrame({"method": ["a", "a", "b"], "seed": [0, 1, 0], "sr": [40.0, 60.0, 90.0]})
    out = summarize(per_seed, ["method"], ["sr"]).set_index("method")
    assert out.loc["a", "sr"] == 50.0 and out.loc["a", "n_seeds"] == 2
    assert out.loc["b", "sr_lo"] == out.loc["b", "sr_hi"] == 90.0


def test_generalization_score():
    assert generalization_score(45.0, 90.0) == 0.5
    assert np.isnan(generalization_score(45.0, 0.0))
