"""Evaluation metrics and their confidence intervals, against hand-computed values."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from unav_core.study.runs.evaluate import episode_metrics, generalization_score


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
    assert m["route_m"] == pytest.approx(850.0)  # every task, successful or not


def test_metrics_without_success_are_nan_not_zero():
    m = episode_metrics(_episodes([False], [True], [10.0], [100.0]))
    assert m["success_rate_pct"] == 0.0 and np.isnan(m["path_length_m"])


def test_generalization_score():
    assert generalization_score(45.0, 90.0) == 0.5
    assert np.isnan(generalization_score(45.0, 0.0))
