"""Paper-table builders on hand-made evaluation episodes (no training needed); expected values by hand."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from unav_core.config import get_profile
from unav_core.report.tables import save_table, study_tables
from unav_core.study.analysis import results
from unav_core.study.registry.methods import methods_in

REASONS = {"basra": "no road data for Basra", "najaf": "no road data for Najaf", "diyala": "no road data"}
CITIES = ("baghdad", "mosul", "erbil")


def _rows(method, city, seed, n_success, n=10, *, eval_city=None, eval_set="held_out", mode="greedy", collisions=0,
          conv=float("nan"), collapsed=False, scenario="congestion"):
    health = {"convergence_episodes": conv, "converged": bool(np.isfinite(conv)), "final_train_success": 0.5,
              "wait_fraction": 0.1, "timeout_fraction": 0.2, "collapsed": collapsed,
              "train_episodes": 3000.0, "train_budget_episodes": 3000.0}
    if method.startswith("astar"):
        health = {}
    return [{"method": method, "city": city, "seed": seed, "eval_city": eval_city or city, "eval_set": eval_set,
             "action_mode": mode, "scenario_key": scenario, "success": i < n_success,
             "collision": n_success <= i < n_success + collisions, "path_length_m": 1000.0,
             "shortest_length_m": 800.0, "travel_time_s": 120.0, "task_index": i, **health} for i in range(n)]


@pytest.fixture
def episodes() -> pd.DataFrame:
    conv = {"baghdad": (400.0, 600.0), "mosul": (1000.0, 1200.0), "erbil": (float("nan"), 2000.0)}
    rows = []
    for city in CITIES:
        rows += _rows("proposed", city, 0, 9, conv=conv[city][0]) + _rows("proposed", city, 1, 7, collisions=1,
                                                                          conv=conv[city][1])
        rows += _rows("proposed", city, 0, 5, mode="stochastic") + _rows("proposed", city, 1, 5, mode="stochastic")
        rows += _rows("astar", city, 0, 5, collisions=3) + _rows("astar", city, 1, 5, collisions=3)
        rows += _rows("ppo", city, 0, 6, conv=800.0) + _rows("ppo_lstm", city, 0, 7, conv=700.0)
    rows += _rows("ppo_lstm", "mosul", 1, 0, collapsed=True)
    rows += _rows("proposed", "baghdad", 0, 4, eval_city="erbil")  # transfer: trained on Baghdad
    rows += _rows("proposed", "erbil", 0, 3, eval_set="unseen_city")  # one model trained on the others
    rows += _rows("proposed", "erbil", 1, 5, eval_set="unseen_city")
    return pd.DataFrame(rows)


NEVER = float("nan")
COMMON = {("proposed", "baghdad", 0): 500.0, ("proposed", "baghdad", 1): 1000.0, ("proposed", "mosul", 0): 1000.0,
          ("proposed", "mosul", 1): 1500.0, ("proposed", "erbil", 0): NEVER, ("proposed", "erbil", 1): 2500.0,
          ("ppo", "baghdad", 0): 500.0, ("ppo", "mosul", 0): 500.0, ("ppo", "erbil", 0): 500.0,
          ("ppo_lstm", "baghdad", 0): 2000.0, ("ppo_lstm", "mosul", 0): 2000.0, ("ppo_lstm", "erbil", 0): 2000.0,
          ("ppo_lstm", "mosul", 1): NEVER}
"""First evaluation (training episodes) at >= 50 % held-out success on the common yardstick, per run.
PPO-LSTM converges at 700 episodes on its own training tasks but at 2,000 on the common ones."""


@pytest.fixture
def evaluations() -> pd.DataFrame:
    """Greedy evaluations every 500 episodes: 30 % success before the run's common convergence, 60 % from it."""
    rows = []
    for (method, city, seed), conv in COMMON.items():
        rows += [{"method": method, "city": city, "seed": seed, "episodes": ep, "env_steps": 20 * ep,
                  "updates": ep // 10, "success_rate": 0.6 if ep >= conv else 0.3, "collision_rate": 0.02,
                  "n_tasks": 60} for ep in range(0, 3001, 500)]
    return pd.DataFrame(rows)


@pytest.fixture
def runs(episodes, evaluations) -> pd.DataFrame:
    return results.with_common_convergence(results.per_run(episodes), evaluations)


def test_per_run_has_one_row_per_run_and_evaluation(runs):
    own = runs[(runs.method == "proposed") & (runs.eval_set == "held_out") & (runs.eval_city == runs.city)]
    assert len(own) == 12  # 3 cities × 2 seeds × 2 action modes
    assert runs.groupby(list(results.RUN_KEYS)).size().max() == 1


def test_table5_lists_every_city_with_the_iqm_over_seeds(runs):
    t5 = study_tables.table5(runs, REASONS)
    assert t5["city"].tolist() == ["baghdad", "mosul", "basra", "najaf", "diyala", "erbil"]
    erbil = t5.set_index("city").loc["erbil"]
    assert erbil["success_rate_pct"] == pytest.approx(80.0)  # IQM of 2 runs = their mean: (90 + 70) / 2
    assert erbil["collision_rate_pct"] == pytest.approx(5.0)
    assert erbil["n_runs"] == 2 and erbil["n_converged"] == 1
    assert erbil["convergence_episodes"] == pytest.approx(2500.0)  # the one converged run; never its own plateau
    assert t5.set_index("city").loc["basra", "status"] == "no data"


def test_convergence_pools_every_city_and_counts_runs_that_never_converged(runs):
    t6 = study_tables.table6(runs).set_index("method")
    # Common-yardstick convergence 500, 1000, 1000, 1500, 2500 and Erbil seed 0 censored at its 3,000
    # episodes: Kaplan-Meier S(500) = 5/6, S(1000) = 5/6 * 3/5 = 1/2, so the median is 1,000 episodes
    # (the IQM over the converged runs, 1,167, would drop the censored run).
    assert t6.loc["proposed", "convergence_episodes"] == pytest.approx(1000.0)
    assert t6.loc["proposed", "n_converged"] == 5 and t6.loc["proposed", "n_runs"] == 6
    assert t6.loc["proposed", "fraction_converged_pct"] == pytest.approx(100 * 5 / 6)
    assert t6.loc["proposed", "convergence_budget_episodes"] == 3000.0
    assert t6.loc["proposed", "convergence_yardstick"] == "common held-out evaluation"


def test_the_common_yardstick_not_the_training_tasks_decides_convergence(episodes, runs):
    # on their own training tasks PPO-LSTM (700) converges before the proposed method (IQM 933);
    # on the common held-out evaluations it is the other way round (median 2,000 against 1,000)
    t6 = study_tables.table6(runs).set_index("method")
    assert t6.loc["ppo_lstm", "convergence_episodes"] == pytest.approx(2000.0)
    assert t6.loc["proposed", "convergence_episodes"] < t6.loc["ppo_lstm", "convergence_episodes"]
    loco = runs[(runs.method == "proposed") & (runs.eval_set == "unseen_city")]  # another training: not matched
    assert set(loco["convergence_yardstick"]) == {"no common evaluation"} and loco["convergence_episodes"].isna().all()
    train = runs[(runs.method == "ppo_lstm") & runs.train_converged.astype(bool)]["train_convergence_episodes"]
    assert set(train) == {700.0}  # kept for diagnosis, never in a table
    # runs without evaluations.csv: the table says so and reports no convergence
    bare = study_tables.table6(results.per_run(episodes)).set_index("method")
    assert bare.loc["proposed", "convergence_yardstick"] == "no common evaluation"
    assert math.isnan(bare.loc["proposed", "convergence_episodes"]) and math.isnan(bare.loc["proposed", "n_converged"])
    assert math.isnan(bare.loc["astar", "convergence_episodes"]) and bare.loc["astar", "convergence_yardstick"] == ""


def test_common_convergence_is_the_first_evaluation_at_the_target():
    from unav_core.study.runs.health import common_convergence
    ev = pd.DataFrame({"episodes": [0, 300, 600, 900], "env_steps": [0, 9, 18, 27], "updates": [0, 1, 2, 3],
                       "success_rate": [0.1, 0.49, 0.5, 0.9], "collision_rate": 0.0, "n_tasks": 100})
    assert common_convergence(ev) == 600.0  # 0.49 < 0.5 (the documented target) <= 0.5
    assert math.isnan(common_convergence(ev.assign(success_rate=0.3)))
    with pytest.raises(ValueError, match="must lie in \\[0, 1\\]"):
        common_convergence(ev.assign(success_rate=50.0))


def test_table6_orders_methods_and_reports_n_collapses_and_the_stochastic_column(runs):
    t6 = study_tables.table6(runs).set_index("method")
    assert list(t6.index) == [m for m in methods_in("table6") if m in {"astar", "ppo", "ppo_lstm", "proposed"}]
    assert t6.loc["astar", "label"] == "A*"
    assert t6.loc["astar", "success_rate_pct"] == pytest.approx(50.0)
    assert t6.loc["astar", "collision_rate_pct"] == pytest.approx(30.0)
    assert math.isnan(t6.loc["astar", "convergence_episodes"]) and math.isnan(t6.loc["astar", "n_collapsed"])
    # PPO-LSTM Mosul seed 1 (flagged collapsed on its training tasks) never rose above the untrained policy
    assert t6.loc["ppo_lstm", "n_runs"] == 4 and t6.loc["ppo_lstm", "n_not_learned"] == 1
    assert t6.loc["ppo_lstm", "n_collapsed"] == 0
    assert t6.loc["proposed", "success_rate_pct_stochastic"] == pytest.approx(50.0)
    # Every proposed run (90 or 70 %) beats every PPO run (60 %) in each city: P(X > Y) = 1.
    assert t6.loc["proposed", "success_rate_pct"] == pytest.approx(80.0)
    assert t6.loc["ppo", "p_proposed_better"] == pytest.approx(1.0)
    assert math.isnan(t6.loc["proposed", "p_proposed_better"])


def test_table7_has_a_row_per_city_and_method(runs):
    t7 = study_tables.table7(runs, REASONS)
    assert set(t7.loc[t7.city == "najaf", "status"]) == {"no data"}
    assert len(t7[t7.city == "najaf"]) == len(methods_in("table7"))
    row = t7[(t7.city == "mosul") & (t7.method == "ppo")].iloc[0]
    assert row["success_rate_pct"] == pytest.approx(60.0) and row["label"] == "DRL"


def test_collapse_table_tells_runs_that_never_learned_from_runs_that_collapsed(runs):
    c = study_tables.collapse_table(runs).set_index("method")
    # PPO-LSTM Mosul seed 1 stays at the untrained policy's 30 % on the yardstick: not learned, not collapsed
    assert c.loc["ppo_lstm", "n_runs"] == 4 and c.loc["ppo_lstm", "n_not_learned"] == 1
    assert c.loc["ppo_lstm", "n_collapsed"] == 0
    assert c.loc["proposed", "n_collapsed"] == 0 and c.loc["proposed", "n_not_learned"] == 1  # Erbil seed 0
    assert c.loc["ppo_lstm", "n_converged"] == 3 and c.loc["ppo_lstm", "fraction_converged_pct"] == 75.0


def test_a_median_beyond_the_budget_is_an_interval_from_the_budget_up():
    grp = pd.DataFrame({"convergence_episodes": [np.nan, np.nan, 500.0], "train_episodes": [700.0, 720.0, 700.0],
                        "convergence_yardstick": "common held-out evaluation"})
    conv = results.convergence_summary(grp)  # 1 of 3 converged: S = 2/3 after 500, never 1/2
    assert conv["n_converged"] == 1 and conv["convergence_episodes"] == float("inf")
    # the lower curve of S reaches 1/2 at 500: the median may be as low as 500, and has no upper end
    assert (conv["convergence_episodes_lo"], conv["convergence_episodes_hi"]) == (500.0, float("inf"))
    none = results.convergence_summary(grp.assign(convergence_episodes=np.nan))  # 0 of 3: above the budget
    assert (none["convergence_episodes"], none["convergence_episodes_lo"]) == (float("inf"), 720.0)
    assert none["fraction_converged_pct"] == 0.0 and none["fraction_converged_pct_hi"] > 0
    assert conv["convergence_budget_episodes"] == 720.0


def _evaluations(success: list[float], n_tasks: int = 60) -> pd.DataFrame:
    return pd.DataFrame({"episodes": [500 * i for i in range(len(success))], "success_rate": success,
                         "n_tasks": n_tasks})


def test_a_run_at_the_untrained_policys_success_is_not_learned_not_collapsed():
    # untrained 30 % of 60 tasks: Wilson 95 % upper end 0.4284; a run that stays at 30 % never learned
    assert results.yardstick_health(_evaluations([0.3, 0.3, 0.3]))["health"] == results.NOT_LEARNED
    # a best of 0.42 lies inside the untrained interval: still not learned, even though it then falls to 0
    assert results.yardstick_health(_evaluations([0.3, 0.42, 0.0]))["health"] == results.NOT_LEARNED
    # 0.44 is above it (learned); a fall of 0.2 to 0.24 is within the margin, of 0.21 to 0.23 beyond it
    assert results.yardstick_health(_evaluations([0.3, 0.44, 0.24]))["health"] == results.LEARNED
    assert results.yardstick_health(_evaluations([0.3, 0.44, 0.23]))["health"] == results.COLLAPSED
    health = results.yardstick_health(_evaluations([0.0, 0.05, 0.05]))  # 0 of 60: upper end 0.0602
    assert health["health"] == results.NOT_LEARNED and health["untrained_success_hi"] == pytest.approx(0.0602, abs=1e-4)
    assert results.yardstick_health(_evaluations([0.3]))["health"] == results.NO_UNTRAINED
    assert results.COLLAPSE_DROP == 0.2


def test_generalization_uses_the_leave_one_city_out_model(runs):
    gen = study_tables.generalization_table(runs, REASONS).set_index("city")
    assert gen.loc["erbil", "seen_success_rate_pct"] == pytest.approx(80.0)
    assert gen.loc["erbil", "success_rate_pct"] == pytest.approx(40.0)  # (30 + 50) / 2, the unseen-city runs only
    assert gen.loc["erbil", "generalization_score"] == pytest.approx(0.5)
    assert gen.loc["erbil", "n_runs"] == 2
    assert pd.isna(gen.loc["mosul", "success_rate_pct"])


def test_runs_the_profile_does_not_train_are_rows_that_say_so_and_the_check_reads_the_reason(runs):
    from unav_core.report.check.inputs import lookup

    why = study_tables.not_trained_reason(get_profile("quick"), "table8_cities")
    assert study_tables.not_trained_reason(get_profile("paper"), "table8_cities") is None
    t8 = study_tables.table8(runs, not_trained=why).set_index("method")
    ablations = [m for m in methods_in("table8") if m not in set(runs["method"])]
    assert ablations and (t8.loc[ablations, "status"] == study_tables.STATUS_NOT_TRAINED).all()
    assert t8.loc["proposed", "status"] == "ok" and t8.loc["proposed", "success_rate_pct"] == pytest.approx(80.0)
    table = t8.reset_index()
    table.attrs["file"] = "table8_ablation.csv"
    assert lookup(table, "table8_ablation", {"method": ablations[0]}, "success_rate_pct") == (None, why)
    assert "`Profile.table8_cities`, register entry `quick_breadth`" in why
    assert "status" not in study_tables.table8(runs)  # without a reason the table is as before
    gen = study_tables.generalization_table(runs, REASONS, not_trained="hold-outs not trained").set_index("city")
    assert gen.loc["erbil", "status"] == "ok" and gen.loc["erbil", "generalization_score"] == pytest.approx(0.5)
    assert gen.loc["mosul", ["status", "reason"]].tolist() == ["not trained", "hold-outs not trained"]
    assert gen.loc["basra", "status"] == "no data"


def test_transfer_matrix_uses_single_city_models(runs):
    m = study_tables.transfer_matrix(runs)
    assert m.loc["baghdad", "erbil"] == pytest.approx(40.0) and m.loc["erbil", "erbil"] == pytest.approx(80.0)


def test_budget_table_and_plateau_statement():
    rows = []
    for seed in (0, 1, 2):  # successes out of 10 per budget: 2, 5, 7, then 7 (+ 1 for seed 0 at 30k: +3.3 points)
        for n, k in ((1000, 2), (3000, 5), (10_000, 7), (30_000, 7 + (seed == 0))):
            rows += [dict(r, budget_episodes=n) for r in _rows("proposed", "baghdad", seed, k)]
    b = study_tables.budget_table(results.per_run(pd.DataFrame(rows)))
    assert b["budget_episodes"].tolist() == [1000, 3000, 10_000, 30_000]
    assert (b["n_runs"] == 3).all()
    # a snapshot's runs carry their full run's health: not this budget's, so no such column
    assert not {"n_collapsed", "n_converged", "convergence_episodes"} & set(b.columns)
    still = study_tables.plateau_statement(b)["proposed"]  # +3.3 > 2 points from 10,000 to 30,000: inside the noise
    last, before = b.iloc[3], b.iloc[2]
    assert last["success_rate_pct_lo"] <= before["success_rate_pct_hi"]
    assert still == (f"inconclusive whether still improving at 30,000 episodes ({last['success_rate_pct']:.1f} "
                     f"[{last['success_rate_pct_lo']:.1f}, {last['success_rate_pct_hi']:.1f}] (n=3) % "
                     "held-out success, "
                     f"from 70.0 [{before['success_rate_pct_lo']:.1f}, {before['success_rate_pct_hi']:.1f}] (n=3) % "
                     "held-out success at 10,000; the two intervals overlap)")
    clear = b.copy()  # the same budgets with 30,000 episodes at 100 % [95, 100]: a gain beyond both intervals
    clear.loc[3, ["success_rate_pct", "success_rate_pct_lo", "success_rate_pct_hi"]] = [100.0, 95.0, 100.0]
    assert study_tables.plateau_statement(clear)["proposed"].startswith("still improving at 30,000 episodes (100.0")
    assert last["success_rate_pct"] == pytest.approx(100 * 22 / 30)  # IQM of 3 runs = their mean
    assert study_tables.plateau_statement(b, tolerance_pct=4.0)["proposed"] == "plateaus by 10,000 episodes (70.0 [" \
        f"{before['success_rate_pct_lo']:.1f}, {before['success_rate_pct_hi']:.1f}] (n=3) % held-out success)"


def test_intervals_say_what_they_cover(episodes, runs, tmp_path):
    t6 = study_tables.table6(runs).set_index("method")
    assert t6.equals(study_tables.table6(runs, episodes=episodes).set_index("method"))  # runs alone decide
    # proposed: 6 runs, two per city -> IQM and the city-stratified bootstrap, widened to the tasks' Wilson interval
    assert t6.loc["proposed", "estimator"] == "IQM"
    assert t6.loc["proposed", "ci_covers"] == ("city-stratified percentile bootstrap over 6 runs, widened to the "
                                               "Wilson interval over the 10 tasks every run drove")
    # ppo: 3 runs, one per city -> the mean, Student t; all three at 60 %: t has zero width, Wilson over 10 tasks
    # of 60 % is [31.3, 83.2]
    assert t6.loc["ppo", "estimator"] == "mean"
    assert t6.loc["ppo", "ci_covers"].startswith("Student t over 3 run means")
    assert t6.loc["ppo", "success_rate_pct_lo"] == pytest.approx(31.27, abs=0.01)
    assert t6.loc["ppo", "success_rate_pct_hi"] == pytest.approx(83.18, abs=0.01)
    # P(proposed better) than ppo: 1, but with 1-2 runs per city no interval; the exact p beside it
    assert math.isnan(t6.loc["ppo", "p_proposed_better_lo"]) and t6.loc["ppo", "p_proposed_better"] == 1.0
    # per city 2 proposed runs above 1 ppo run: 1 of 3 relabellings as extreme, two-sided over 3 cities
    assert t6.loc["ppo", "p_proposed_better_p"] == pytest.approx(2 / 27)
    assert t6.loc["ppo_lstm", "p_proposed_better_p_holm"] >= t6.loc["ppo_lstm", "p_proposed_better_p"]
    assert t6.loc["astar", "seeds"] == "episode seeds only (planners are not trained)"
    assert t6.loc["proposed", "seeds"] == "training seeds (each trains its own model)"
    # path length drops runs without a success, and says how many it kept
    assert t6.loc["ppo_lstm", "n_runs"] == 4 and t6.loc["ppo_lstm", "n_path_length_m"] == 3
    _, md = save_table(study_tables.table6(runs), "table6_baselines", tmp_path)
    head = md.read_text(encoding="utf-8").split("| method |")[0]
    assert "averaged over cities with equal weight" in head and "the IQM over runs from 4 runs on" in head


def test_one_cell_has_one_interval_in_every_table(runs):
    t7 = study_tables.table7(runs, REASONS)
    t5 = study_tables.table5(runs, REASONS).set_index("city")
    gen = study_tables.generalization_table(runs, REASONS).set_index("city")
    cell = t7[(t7.city == "erbil") & (t7.method == "proposed")].iloc[0]
    for col in ("success_rate_pct", "success_rate_pct_lo", "success_rate_pct_hi"):
        assert t5.loc["erbil", col] == cell[col] == gen.loc["erbil", f"seen_{col}"]


def test_the_cell_interval_rule_at_each_n():
    from unav_core.study.analysis.stats import MIN_BOOTSTRAP_RUNS, MIN_INTERVAL_RUNS
    assert (MIN_INTERVAL_RUNS, MIN_BOOTSTRAP_RUNS) == (2, 4)
    one = results.cell_interval({"a": np.array([40.0])})
    assert np.isnan(one.low) and one.covers == "too few runs (n=1 < 2)" and one.estimator == "mean"
    # 3 runs 10, 20, 30: mean 20, s = 10, t(2) = 4.3027 -> 20 ± 24.84
    three = results.cell_interval({"a": np.array([10.0, 20.0, 30.0])})
    assert (three.point, three.estimator) == (20.0, "mean")
    assert (three.low, three.high) == pytest.approx((20 - 24.841, 20 + 24.841), abs=1e-3)
    # one run in a city: t over all runs even at n = 4
    assert results.cell_interval({"a": np.array([1.0, 2.0, 3.0]), "b": np.array([4.0])}).covers.startswith(
        "Student t over 4 run means")
    four = results.cell_interval({"a": np.array([1.0, 2.0]), "b": np.array([3.0, 4.0])})
    assert four.estimator == "IQM" and four.covers == "city-stratified percentile bootstrap over 4 runs"
    assert results.cell_interval({"a": np.array([1.0, 2.0, 3.0, 4.0])}).covers.startswith("one city percentile")
    # every run at 0 % of 600 tasks: not [0, 0] but the Wilson interval of 0/600, [0, 0.636]
    zero = results.cell_interval({"a": np.zeros(5)}, tasks=600)
    assert (zero.low, zero.high) == pytest.approx((0.0, 100 * 3.8415 / (600 + 3.8415)), abs=1e-3)
    assert zero.covers.endswith("widened to the Wilson interval over the 600 tasks every run drove")


def test_performance_profile_bands_have_width_at_three_runs(runs):
    prof = study_tables.performance_profiles(runs, ["ppo"], np.array([50.0]))  # 3 PPO runs, all at 60 %
    row = prof.iloc[0]
    # all 3 above 50 %: the fraction 1 with the Wilson interval of 3/3, [0.438, 1], not the bootstrap's [1, 1]
    assert (row["fraction"], row["n_runs"]) == (1.0, 3)
    assert row["lo"] == pytest.approx(0.4385, abs=1e-3) and row["hi"] == pytest.approx(1.0)


def test_convergence_counts_only_within_the_budget():
    # a run that trained to 731 episodes on a 700-episode budget and reached the criterion at 731 did not
    # converge within the budget: censored at 700, like the two that never reached it
    grp = pd.DataFrame({"convergence_episodes": [731.0, np.nan, np.nan], "train_episodes": [736.0, 705.0, 700.0],
                        "train_budget_episodes": 700.0, "convergence_yardstick": "common held-out evaluation"})
    conv = results.convergence_summary(grp)
    assert conv["n_converged"] == 0 and conv["convergence_episodes"] == float("inf")
    assert conv["convergence_budget_episodes"] == 700.0
