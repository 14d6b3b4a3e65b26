"""Convergence and collapse rules on hand-built training logs."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from unav_core.study.runs.health import convergence_episode, run_health


def _log(success, *, waits_per_step=0.0, steps=20, truncated=None):
    success = np.asarray(success, dtype=bool)
    n = len(success)
    return pd.DataFrame({"success": success, "truncated": ~success if truncated is None else truncated,
                         "steps": np.full(n, steps), "waits": np.full(n, int(waits_per_step * steps))})


def test_convergence_is_the_first_episode_the_rolling_rate_reaches_the_fixed_target():
    # 100 failures, then successes: the window ending at episode 150 (1-based) holds 50 successes.
    s = np.r_[np.zeros(100), np.ones(100)]
    assert convergence_episode(s, target=0.5, window=100) == 150.0
    assert convergence_episode(np.r_[np.ones(10), np.zeros(5)], target=0.5, window=4) == 4.0
    # A run that plateaus at 30 % never converges, however flat its plateau.
    plateau = np.tile([1, 0, 0, 0, 0, 0, 1, 0, 0, 1], 100)
    assert math.isnan(convergence_episode(plateau, target=0.5, window=100))
    assert math.isnan(convergence_episode(np.ones(50), window=100))  # too short to tell


def test_collapse_flag_final_success_and_wait_fraction():
    collapsed = run_health(_log(np.r_[np.ones(300), np.zeros(1000)], waits_per_step=0.9))
    assert collapsed["collapsed"] and collapsed["final_train_success"] == 0.0
    assert collapsed["wait_fraction"] == pytest.approx(18 / 20) and collapsed["timeout_fraction"] == 1.0
    # It reached the target early (episode 100) and then collapsed: both are reported.
    assert collapsed["converged"] and collapsed["convergence_episodes"] == 100.0
    healthy = run_health(_log(np.r_[np.zeros(500), np.ones(500)]))
    assert not healthy["collapsed"] and healthy["converged"] and healthy["final_train_success"] == 1.0
    # The final window is the last 10 % of episodes (at least 100): 4 successes in the last 100 → 4 % < 5 %.
    edge = run_health(_log(np.r_[np.ones(900), np.zeros(96), np.ones(4)]))
    assert edge["final_train_success"] == pytest.approx(0.04) and edge["collapsed"]


def test_run_health_rejects_an_empty_or_incomplete_log():
    with pytest.raises(ValueError, match="missing: \\['waits'\\]"):
        run_health(pd.DataFrame({"success": [1], "truncated": [0], "steps": [3]}))
    with pytest.raises(ValueError, match="non-empty"):
        run_health(_log([]))


def test_the_documented_thresholds_pin_convergence_and_collapse():
    from unav_core.study.runs import health as rh
    pinned = (rh.CONVERGENCE_TARGET, rh.CONVERGENCE_WINDOW, rh.COLLAPSE_SUCCESS, rh.FINAL_FRACTION)
    assert pinned == (0.5, 100, 0.05, 0.1)
    # Collapse at the documented 5 %: 6 successes in the last 100 of 1,000 episodes is alive, 4 collapsed,
    # and a run that ends at 40 % is alive (a threshold raised to 50 % would call it collapsed).
    alive = run_health(_log(np.r_[np.ones(900), np.zeros(94), np.ones(6)]))
    assert alive["final_train_success"] == pytest.approx(0.06) and not alive["collapsed"]
    weak = run_health(_log(np.r_[np.ones(900), np.tile([1, 1, 0, 0, 0], 20)]))
    assert weak["final_train_success"] == pytest.approx(0.4) and not weak["collapsed"]
    # Convergence at the documented target with the defaults: 50 of the last 100 converges, 49 does not.
    reaches = np.r_[np.zeros(100), np.tile([1, 0], 50)]
    assert run_health(_log(reaches))["convergence_episodes"] == 199.0
    assert not run_health(_log(np.r_[np.zeros(100), np.tile([1, 0], 49), np.zeros(2)]))["converged"]


def test_policy_lag_is_step_weighted_and_the_level_reached_is_the_highest_played():
    log = _log([True, False, True]).assign(steps=[10, 30, 60], policy_lag=[0.0, 2.0, 1.0],
                                           curriculum_level=[0, 2, 1])
    health = run_health(log)
    assert health["policy_lag"] == pytest.approx((0 * 10 + 2 * 30 + 1 * 60) / 100)  # 1.2, not the plain mean 1.0
    assert health["curriculum_level_reached"] == 2 and health["curriculum_level_first_episode"] == 1
    assert health["curriculum_episodes_at_level"] == 1 and health["curriculum_success_at_level"] == 0.0
    stalled = run_health(_log([False, True, True, False]).assign(curriculum_level=[0, 1, 1, 1]))
    assert (stalled["curriculum_level_first_episode"], stalled["curriculum_episodes_at_level"]) == (1, 3)
    assert stalled["curriculum_success_at_level"] == pytest.approx(2 / 3)
    bare = run_health(_log([True, False]))  # an older log: no lag, no level recorded
    assert np.isnan(bare["policy_lag"]) and bare["curriculum_level_reached"] == -1
