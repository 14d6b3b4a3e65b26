"""The measured training-time estimate: schedule over the grid's units, core sharing and episode scaling by
hand; probes (runs alone and populations) on the tiny study."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from hand_notebooks import write_notebook

import unav_core.study.estimate.training as estimate
from unav_core.study.estimate.training import (
    GROUP_COLUMNS,
    Probe,
    episode_steps,
    estimate_training,
    run_seconds,
    schedule_seconds,
    sharing_copies,
    unit_seconds,
)
from unav_core.study.grid.runner import load_results, run_grid
from unav_core.study.registry.spec import RunSpec
from unav_core.study.runs.kinds import evaluation_episodes, run_configs, run_spec


def _spec(kind: str, method: str, seed: int = 0) -> RunSpec:
    return RunSpec(kind, method, "erbil", seed, ("congestion",), "tiny")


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
    from unav_core.study.grid.executors import worker_threads

    assert worker_threads(2, cores=2) == 1 and worker_threads(1, cores=16) == 16 and worker_threads(3, cores=16) == 5
    assert worker_threads(8, cores=2) == 1  # more workers than cores: one thread each


def test_the_probe_evaluates_on_a_grid_workers_threads_and_restores_its_own(tiny, monkeypatch):
    import torch

    seen, real = [], estimate.held_out_evaluation

    def spy(*args):
        seen.append(torch.get_num_threads())
        return real(*args)

    monkeypatch.setattr(estimate, "held_out_evaluation", spy)
    before = torch.get_num_threads()
    probe = estimate._probe_once((RunSpec("train_eval", "ppo", "erbil", 3, ("congestion",), "tiny"),), 10, 1)
    assert seen == [1] and torch.get_num_threads() == before
    assert probe.s_per_env_step > 0 and probe.s_per_eval_episode > 0 and probe.steps_per_episode >= 1


def test_a_run_costs_its_episodes_times_steps_per_episode_times_seconds_per_step():
    assert run_seconds(0.002, 40.0, 10_000) == pytest.approx(800.0)  # 400,000 env steps at 2 ms
    assert run_seconds(0.002, 96.0, 10_000) == pytest.approx(1920.0)  # every episode at a 96-step limit
    # plus 1,200 held-out episodes at 5 ms each
    assert run_seconds(0.002, 40.0, 10_000, eval_episodes=1_200, s_per_eval_episode=0.005) == pytest.approx(806.0)
    # 1,000 env steps beyond 40 per episode (envs under way at the end): 401,000 env steps
    assert run_seconds(0.002, 40.0, 10_000, extra_env_steps=1_000) == pytest.approx(802.0)
    # a run that trains no episodes (a budget run within its main run, a planner) costs its evaluation only
    assert run_seconds(0.002, 40.0, 0, extra_env_steps=1_000, eval_episodes=10, s_per_eval_episode=0.1) == 1.0


def test_steps_per_episode_are_the_later_env_steps_per_episode_and_the_rest_is_extra():
    # 2 members, 100 episodes each: 10,000 env steps, 3,000 of them when the second half began, in which
    # 100 episodes ended: 70 steps per episode; 200 x 70 = 14,000 would be 4,000 too many, -2,000 per member
    assert episode_steps(10_000, 3_000, 200, 100, 2) == pytest.approx((70.0, -2_000.0))
    # a run alone whose envs were still under way at the end: 6,500 = 100 x 60 + 500
    assert episode_steps(6_500, 3_500, 100, 50, 1) == pytest.approx((60.0, 500.0))


def test_a_unit_costs_its_runs_at_its_pace_one_after_another():
    # a population of 3 at 1 ms per member env step (its wall time shared): 3 x 100 episodes x 40 steps = 12 s,
    # then its members' evaluations one after another: 10 + 20 + 30 episodes at 0.1 s = 6 s
    assert unit_seconds(0.001, 40.0, [100, 100, 100], [10, 20, 30], 0.1) == pytest.approx(18.0)
    assert unit_seconds(0.001, 40.0, [100], [10], 0.1) == pytest.approx(run_seconds(0.001, 40.0, 100, eval_episodes=10,
                                                                                     s_per_eval_episode=0.1))
    with pytest.raises(ValueError):
        unit_seconds(0.001, 40.0, [100, 100], [10], 0.1)


def test_the_schedule_is_over_the_grids_units_a_population_one_unit(tiny, monkeypatch):
    """SAC's two seeds train as one population (one unit of 6 s), the budget runs alone (2 s each): on 2
    workers the makespan is 6 s (6 | 2 + 2), where runs scheduled one by one would give 5 s (3 + 2 | 3 + 2)."""
    probed = []

    def fake_probes(units, **_):
        probed.extend(tuple((s.method, s.seed) for s in unit) for unit in units)
        return [Probe(1.5e-3 if len(unit) == 2 else 2e-3, 50.0, 0.0, 100.0, 0.0) for unit in units]

    monkeypatch.setattr(estimate, "probe_units", fake_probes)
    sac = [_spec("train_eval", "sac", s) for s in (2, 3)]  # seeds no other test trains: still to do
    budget = [_spec("budget", m, 9) for m in ("ppo", "proposed")]
    assert run_configs(sac[0]).train.total_episodes == 40
    est = estimate_training(sac + budget, workers=2, cores=2, probe_episodes=10, progress=False)
    assert probed == [(("sac", 2), ("sac", 3)), (("ppo", 9),), (("proposed", 9),)]  # one probe per unit size
    g = est.groups.set_index(["kind", "method"])
    assert g.loc[("train_eval", "sac"), ["to_run", "units", "members"]].tolist() == [2, 1, 2]
    assert g.loc[("budget", "ppo"), ["to_run", "units", "members"]].tolist() == [1, 1, 1]
    # SAC: 40 episodes x 50 steps x 1.5 ms = 3 s per member, 6 s the unit; a budget run: 20 x 50 x 2 ms = 2 s
    assert g["worker_s"].tolist() == pytest.approx([6.0, 2.0, 2.0])
    assert est.worker_s == pytest.approx(10.0) and est.wall_s == pytest.approx(6.0)
    assert est.wall_s_at_limit == pytest.approx(12.0)  # every episode at 100 steps: 12 | 4 + 4
    assert est.record()["groups"][0]["members"] == 2


def test_a_population_group_is_probed_as_a_population_and_a_solo_group_alone(tiny, monkeypatch):
    calls, real = [], estimate.train_population

    def spy(members, learner_config, **kwargs):
        calls.append(tuple(m.config.seed for m in members))
        return real(members, learner_config, **kwargs)

    monkeypatch.setattr(estimate, "train_population", spy)
    sac = [_spec("train_eval", "sac", s) for s in (4, 5, 6)]  # populations of the profile's 2 seeds: (4, 5), (6)
    ppo = [_spec("train_eval", "ppo", s) for s in (5, 6)]
    est = estimate_training([*sac, _spec("budget", "ppo", 5), *ppo], workers=1, cores=1, probe_episodes=10,
                            progress=False)
    assert calls == [(4, 5), (6,), (5,), (5, 6)]  # a learner's seeds train as one population
    g = est.groups.set_index(["kind", "method"])
    assert g.loc[("train_eval", "sac"), ["units", "members"]].tolist() == [2, 2]
    assert g.loc[("budget", "ppo"), ["units", "members"]].tolist() == [1, 1]  # budget runs always train alone
    assert g.loc[("train_eval", "ppo"), ["units", "members"]].tolist() == [1, 2]
    assert (g["s_per_env_step"] > 0).all() and (g["steps_per_episode"] >= 1).all()
    assert (g["s_per_eval_episode"] > 0).all()


def test_estimate_probes_each_group_once_and_skips_finished_runs(tiny):
    finished = _spec("train_eval", "proposed", 0)
    assert not run_grid([finished], run_spec, workers=1, progress=False).failed
    # a run's evaluation episodes as counted are its result rows: greedy and stochastic on erbil, greedy on mosul
    assert evaluation_episodes(finished) == len(load_results([finished])) > 0
    specs = [finished, _spec("train_eval", "proposed", 1), _spec("train_eval", "sac"), _spec("plan_eval", "astar"),
             _spec("budget", "ppo")]
    est = estimate_training(specs, workers=2, cores=2, probe_episodes=20, progress=False)
    assert (est.groups["switches"] == "").all() and (est.groups["notebook"] == "").all()
    assert (est.groups["city"] == "erbil").all()
    g = est.groups.set_index(["kind", "method"])
    assert list(est.groups.columns) == list(GROUP_COLUMNS)
    assert list(g.index) == [("train_eval", "proposed"), ("train_eval", "sac"), ("plan_eval", "astar"),
                             ("budget", "ppo")]
    assert g.loc[("train_eval", "proposed"), ["runs", "to_run", "units", "members"]].tolist() == [2, 1, 1, 1]
    # train_episodes; a budget run trains only 40 -> 60; a planner none, and is not trained in a probe
    assert g["episodes"].tolist() == [40, 40, 0, 20] and g["probe_episodes"].tolist() == [20, 20, 0, 20]
    learned, planner = g.drop(index=[("plan_eval", "astar")]), g.loc[("plan_eval", "astar")]
    assert (learned["s_per_env_step"] > 0).all() and est.copies == 2
    assert (learned["steps_per_episode"] >= 1).all()
    assert (learned["limit_steps_per_episode"] >= learned["steps_per_episode"]).all()
    assert planner[["s_per_env_step", "steps_per_episode", "extra_env_steps"]].tolist() == [0, 0, 0]
    assert g["s_per_episode"].tolist() == pytest.approx((g["s_per_env_step"] * g["steps_per_episode"]).tolist())
    assert (g["s_per_eval_episode"] > 0).all()
    assert g["eval_episodes"].tolist() == [evaluation_episodes(s) for s in specs[1:]]
    eval_s = g["eval_episodes"] * g["s_per_eval_episode"]
    assert g["eval_worker_s"].tolist() == pytest.approx((eval_s * g["to_run"]).tolist())
    extra_s = g["s_per_env_step"] * g["extra_env_steps"] * (g["episodes"] > 0)
    run_s = g["s_per_episode"] * g["episodes"] + extra_s + eval_s
    limit_s = g["s_per_env_step"] * g["limit_steps_per_episode"] * g["episodes"] + extra_s + eval_s
    assert g["worker_s"].tolist() == pytest.approx((run_s * g["to_run"]).tolist())
    assert g["worker_s_at_limit"].tolist() == pytest.approx((limit_s * g["to_run"]).tolist())
    assert est.worker_s == pytest.approx(run_s.sum())
    assert est.wall_s == pytest.approx(schedule_seconds(run_s.tolist(), 2))
    assert est.wall_s_at_limit == pytest.approx(schedule_seconds(limit_s.tolist(), 2))
    assert "on 2 worker(s)" in est.summary() and "2 units side by side" in est.summary()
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
    per_run = (g["s_per_env_step"] * (g["steps_per_episode"] * g["episodes"] + g["extra_env_steps"])
               + g["eval_episodes"] * g["s_per_eval_episode"])
    assert est.notebook_wall_s["04_x.ipynb"] == pytest.approx(per_run.loc["04_x.ipynb"].sum())  # one worker: a sum
    assert est.notebook_wall_s["07_y.ipynb"] == pytest.approx(per_run.loc["07_y.ipynb"].sum())
    assert est.notebook_wall_s["10_z.ipynb"] == 0
    assert est.wall_s == pytest.approx(sum(est.notebook_wall_s.values()))
    assert "04_x.ipynb: " in est.summary() and est.record()["notebooks_wall_s"]["10_z.ipynb"] == 0


def test_the_profile_estimate_names_notebooks_that_exist(tiny):
    from unav_core.reproduce import notebooks
    from unav_core.study.experiments.profile_estimate import notebook_runs
    from unav_core.study.runs.worlds import get_study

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
    from unav_core.study.experiments.profile_estimate import DEFAULT_BUDGET_METHODS, predicted_budget_methods

    assert predicted_budget_methods("quick", tmp_path) == DEFAULT_BUDGET_METHODS  # nothing committed
    cells = {"ppo": [30, 32, 34, 36], "sac": [40, 41, 45, 46], "ppo_lstm": [5, 10, 20, 200], "proposed": [1, 2, 3, 4]}
    rows = [{"method": m, "city": "erbil", "seed": i, "eval_city": "erbil", "eval_set": "held_out",
             "action_mode": "greedy", "success_rate_pct": v} for m, vs in cells.items() for i, v in enumerate(vs)]
    pd.DataFrame(rows).to_csv(tmp_path / "runs.csv", index=False)
    (tmp_path / "PROVENANCE.json").write_text(json.dumps({"runs.csv": {"profile": "quick"}}))
    # by IQM (one run cut at each end of 4): sac 43, ppo 33, ppo_lstm 15; by the mean ppo_lstm (58.75) would lead
    assert predicted_budget_methods("quick", tmp_path) == ("proposed", "sac", "ppo")
    assert predicted_budget_methods("paper", tmp_path) == DEFAULT_BUDGET_METHODS  # another profile's study
