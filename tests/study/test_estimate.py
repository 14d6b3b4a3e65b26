"""The measured training-time estimate: the schedule by hand, the probes on the tiny real study."""

from __future__ import annotations

import pytest

from unav_core.study.estimate import GROUP_COLUMNS, estimate_training, schedule_seconds
from unav_core.study.grid import RunSpec, run_grid
from unav_core.study.runs import run_spec


def test_schedule_puts_the_longest_runs_first_on_the_worker_that_frees_up_first():
    # 5 -> A; 4 -> B; 3 -> B (7); 3 -> A (8); 3 -> B (10): the makespan is 10, not the 9 of a perfect split
    assert schedule_seconds([3, 5, 3, 4, 3], 2) == 10
    assert schedule_seconds([3, 5, 3, 4, 3], 1) == 18
    assert schedule_seconds([3, 5, 3, 4, 3], 8) == 5
    assert schedule_seconds([], 2) == 0
    with pytest.raises(ValueError, match="workers must be at least 1, got 0"):
        schedule_seconds([1.0], 0)


def test_estimate_probes_each_group_once_and_skips_finished_runs(tiny):
    def spec(kind, method, seed=0):
        return RunSpec(kind, method, "erbil", seed, ("congestion",), "tiny")

    finished = spec("train_eval", "proposed", 0)
    assert not run_grid([finished], run_spec, workers=1, progress=False).failed
    specs = [finished, spec("train_eval", "proposed", 1), spec("train_eval", "sac"), spec("plan_eval", "astar"),
             spec("budget", "ppo")]
    est = estimate_training(specs, workers=2, probe_episodes=20, progress=False)
    g = est.groups.set_index(["kind", "method"])
    assert list(est.groups.columns) == list(GROUP_COLUMNS)
    assert set(g.index) == {("train_eval", "proposed"), ("train_eval", "sac"), ("budget", "ppo")}  # planners free
    assert g.loc[("train_eval", "proposed"), ["runs", "to_run"]].tolist() == [2, 1]
    assert g["episodes"].tolist() == [40, 40, 20]  # train_episodes; a budget run trains only 40 -> 60
    assert (g["s_per_episode"] > 0).all() and (g["probe_episodes"] == 20).all()
    run_s = g["s_per_episode"] * g["episodes"]
    assert g["worker_s"].tolist() == pytest.approx((run_s * g["to_run"]).tolist())
    assert est.worker_s == pytest.approx(run_s.sum())
    assert est.wall_s == pytest.approx(schedule_seconds(run_s.tolist(), 2))
    assert "on 2 worker(s)" in est.summary()
    with pytest.raises(ValueError, match="probe_episodes must be at least 1, got 0"):
        estimate_training(specs, workers=2, probe_episodes=0)
