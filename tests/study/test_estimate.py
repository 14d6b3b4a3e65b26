"""The measured training-time estimate: schedule, core sharing and episode scaling by hand; probes on the tiny study."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from hand_notebooks import write_notebook

from unav_core.study.estimate import (
    GROUP_COLUMNS,
    estimate_training,
    run_seconds,
    schedule_seconds,
    sharing_copies,
)
from unav_core.study.grid import RunSpec, load_results, run_grid
from unav_core.study.runs import evaluation_episodes, run_spec


def test_schedule_puts_the_longest_runs_first_on_the_worker_that_frees_up_first():
    # 5 -> A; 4 -> B; 3 -> B (7); 3 -> A (8); 3 -> B (10): the makespan is 10, not the 9 of a perfect split
    assert schedule_seconds([3, 5, 3, 4, 3], 2) == 10
    assert schedule_seconds([3, 5, 3, 4, 3], 1) == 18
    assert schedule_seconds([3, 5, 3, 4, 3], 8) == 5
    assert schedule_seconds([], 2) == 0
    with pytest.raises(ValueError, match="workers must be at least 1, got 0"):
        schedule_seconds([1.0], 0)


def test_probe_copies_are_the_workers_that_share_the_cores():
    assert sharing_copies(2, cores=2) == 2
    assert sharing_copies(8, cores=2) == 2  # at most one copy per core
    assert sharing_copies(1, cores=16) == 1


def test_a_worker_gets_an_equal_share_of_the_cores_for_its_math_threads():
    from unav_core.study.executors import worker_threads

    assert worker_threads(2, cores=2) == 1 and worker_threads(1, cores=16) == 16 and worker_threads(3, cores=16) == 5
    assert worker_threads(8, cores=2) == 1  # more workers than cores: one thread each


def test_the_probe_evaluates_on_a_grid_workers_threads_and_restores_its_own(tiny, monkeypatch):
    import torch

    import unav_core.study.estimate as estimate

    seen, real = [], estimate.held_out_evaluation

    def spy(*args):
        seen.append(torch.get_num_threads())
        return real(*args)

    monkeypatch.setattr(estimate, "held_out_evaluation", spy)
    before = torch.get_num_threads()
    s_per_step, _, _, s_per_eval_episode = estimate._probe_once(
        RunSpec("train_eval", "ppo", "erbil", 3, ("congestion",), "tiny"), 10, 1)
    assert seen == [1] and torch.get_num_threads() == before and s_per_step > 0 and s_per_eval_episode > 0


def test_a_run_costs_its_episodes_times_steps_per_episode_times_seconds_per_step():
    assert run_seconds(0.002, 40.0, 10_000) == pytest.approx(800.0)  # 400,000 env steps at 2 ms
    assert run_seconds(0.002, 96.0, 10_000) == pytest.approx(1920.0)  # every episode at a 96-step limit
    # plus 1,200 held-out episodes at 5 ms each
    assert run_seconds(0.002, 40.0, 10_000, eval_episodes=1_200, s_per_eval_episode=0.005) == pytest.approx(806.0)


def test_estimate_probes_each_group_once_and_skips_finished_runs(tiny):
    def spec(kind, method, seed=0):
        return RunSpec(kind, method, "erbil", seed, ("congestion",), "tiny")

    finished = spec("train_eval", "proposed", 0)
    assert not run_grid([finished], run_spec, workers=1, progress=False).failed
    # a run's evaluation episodes as counted are its result rows: greedy and stochastic on erbil, greedy on mosul
    assert evaluation_episodes(finished) == len(load_results([finished])) > 0
    specs = [finished, spec("train_eval", "proposed", 1), spec("train_eval", "sac"), spec("plan_eval", "astar"),
             spec("budget", "ppo")]
    est = estimate_training(specs, workers=2, cores=2, probe_episodes=20, progress=False)
    assert (est.groups["switches"] == "").all() and (est.groups["notebook"] == "").all()
    g = est.groups.set_index(["kind", "method"])
    assert list(est.groups.columns) == list(GROUP_COLUMNS)
    assert set(g.index) == {("train_eval", "proposed"), ("train_eval", "sac"), ("budget", "ppo")}  # planners free
    assert g.loc[("train_eval", "proposed"), ["runs", "to_run"]].tolist() == [2, 1]
    assert g["episodes"].tolist() == [40, 40, 20]  # train_episodes; a budget run trains only 40 -> 60
    assert (g["s_per_env_step"] > 0).all() and (g["probe_episodes"] == 20).all() and est.copies == 2
    assert (g["steps_per_episode"] >= 1).all() and (g["limit_steps_per_episode"] >= g["steps_per_episode"]).all()
    assert g["s_per_episode"].tolist() == pytest.approx((g["s_per_env_step"] * g["steps_per_episode"]).tolist())
    assert (g["s_per_eval_episode"] > 0).all()
    assert g["eval_episodes"].tolist() == [evaluation_episodes(s) for s in specs[1:3] + specs[4:]]
    eval_s = g["eval_episodes"] * g["s_per_eval_episode"]
    assert g["eval_worker_s"].tolist() == pytest.approx((eval_s * g["to_run"]).tolist())
    run_s = g["s_per_episode"] * g["episodes"] + eval_s
    limit_s = g["s_per_env_step"] * g["limit_steps_per_episode"] * g["episodes"] + eval_s
    assert g["worker_s"].tolist() == pytest.approx((run_s * g["to_run"]).tolist())
    assert g["worker_s_at_limit"].tolist() == pytest.approx((limit_s * g["to_run"]).tolist())
    assert est.worker_s == pytest.approx(run_s.sum())
    assert est.wall_s == pytest.approx(schedule_seconds(run_s.tolist(), 2))
    assert est.wall_s_at_limit == pytest.approx(schedule_seconds(limit_s.tolist(), 2))
    assert "on 2 worker(s)" in est.summary() and "2 side by side" in est.summary()
    assert json.loads(json.dumps(est.record()))["groups"][0]["kind"] == "train_eval"
    with pytest.raises(ValueError, match="probe_episodes must be at least 1, got 0"):
        estimate_training(specs, workers=2, probe_episodes=0)


def test_runs_given_per_notebook_count_once_in_the_first_and_the_notebooks_add_up(tiny):
    def spec(method, seed=0):
        return RunSpec("train_eval", method, "erbil", seed, ("congestion",), "tiny")

    shared, own = spec("proposed", 7), spec("proposed", 8)  # seeds no other test trains: both still to do
    est = estimate_training({"04_x.ipynb": [shared, spec("ppo", 7)], "07_y.ipynb": [shared, own], "10_z.ipynb": []},
                            workers=1, cores=1, probe_episodes=10, progress=False)
    g = est.groups.set_index(["notebook", "method"])
    assert g.loc[("04_x.ipynb", "proposed"), "runs"] == 1 and g.loc[("07_y.ipynb", "proposed"), "runs"] == 1
    # the proposed method is probed once: its second group reuses the probe of the first
    assert g.loc[("07_y.ipynb", "proposed"), "s_per_env_step"] == g.loc[("04_x.ipynb", "proposed"), "s_per_env_step"]
    per_run = g["s_per_episode"] * g["episodes"] + g["eval_episodes"] * g["s_per_eval_episode"]
    assert est.notebook_wall_s["04_x.ipynb"] == pytest.approx(per_run.loc["04_x.ipynb"].sum())  # one worker: a sum
    assert est.notebook_wall_s["07_y.ipynb"] == pytest.approx(per_run.loc["07_y.ipynb"].sum())
    assert est.notebook_wall_s["10_z.ipynb"] == 0
    assert est.wall_s == pytest.approx(sum(est.notebook_wall_s.values()))
    assert "04_x.ipynb: " in est.summary() and est.record()["notebooks_wall_s"]["10_z.ipynb"] == 0


def test_the_profile_estimate_names_notebooks_that_exist(tiny):
    from unav_core.reproduce import notebooks
    from unav_core.study.profile_estimate import notebook_runs
    from unav_core.study.worlds import get_study

    runs = notebook_runs(get_study("tiny"))
    assert set(runs) <= {b.name for b in notebooks()} and runs["04_training.ipynb"]


def test_reproduce_prints_the_estimate_first_and_records_it(tiny, tmp_path, monkeypatch):

    import unav_core.reproduce as rep

    folder = tmp_path / "nbs"
    for name in ("01_a", "02_b"):
        write_notebook(folder / f"{name}.ipynb", "assert profile == 'tiny'")
    monkeypatch.setattr(rep, "NOTEBOOK_DIR", folder)
    logs: list[str] = []
    rep.reproduce("tiny", out_dir=tmp_path, runs_dir=tmp_path / "runs", estimate=True, probe_episodes=10,
                  log=logs.append)
    assert logs[0].startswith("training estimate, measured before the start:") and "worker-hours" in logs[0]
    assert logs[1].startswith("[1/2] 01_a.ipynb")
    # no earlier timings: the time to go after 01 is the training estimate less the time taken so far
    assert logs[2].startswith("[1/2] 01_a.ipynb done in ") and "min to go" in logs[2]
    recorded = json.loads((tmp_path / "runs" / "timings.json").read_text())
    assert recorded["estimate"]["wall_s"] > 0 and {g["kind"] for g in recorded["estimate"]["groups"]} >= {"budget"}


def test_notebook_13s_methods_are_predicted_from_the_committed_runs_of_the_profile(tmp_path):
    from unav_core.study.profile_estimate import DEFAULT_BUDGET_METHODS, predicted_budget_methods

    assert predicted_budget_methods("quick", tmp_path) == DEFAULT_BUDGET_METHODS  # nothing committed
    cells = {"ppo": [30, 32, 34, 36], "sac": [40, 41, 45, 46], "ppo_lstm": [5, 10, 20, 200], "proposed": [1, 2, 3, 4]}
    rows = [{"method": m, "city": "erbil", "seed": i, "eval_city": "erbil", "eval_set": "held_out",
             "action_mode": "greedy", "success_rate_pct": v} for m, vs in cells.items() for i, v in enumerate(vs)]
    pd.DataFrame(rows).to_csv(tmp_path / "runs.csv", index=False)
    (tmp_path / "PROVENANCE.json").write_text(json.dumps({"runs.csv": {"profile": "quick"}}))
    # by IQM (one run cut at each end of 4): sac 43, ppo 33, ppo_lstm 15; by the mean ppo_lstm (58.75) would lead
    assert predicted_budget_methods("quick", tmp_path) == ("proposed", "sac", "ppo")
    assert predicted_budget_methods("paper", tmp_path) == DEFAULT_BUDGET_METHODS  # another profile's study
