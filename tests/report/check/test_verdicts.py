"""The rules that decide ``unav check``'s verdicts, pinned by hand-made cases (each fails if its rule changes)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import yaml

from unav_core.report.check import DEFAULT_EXPECTED_DIR, run_check
from unav_core.report.check import verdicts as v
from unav_core.report.check.support import RunResamples
from unav_core.report.tables import save_table

CITIES = ("baghdad", "mosul", "erbil")


def test_thresholds_are_the_documented_ones():
    assert (v.REPRODUCED_SUPPORT, v.CONTRADICTED_SUPPORT, v.CONFIDENCE) == (0.95, 0.05, 0.95)
    assert v.SUPPORT_RESAMPLES == 2000


@pytest.mark.parametrize("support, verdict", [
    (1.0, "reproduced"), (0.95, "reproduced"), (0.9499, "inconclusive"), (0.5, "inconclusive"),
    (0.0501, "inconclusive"), (0.05, "contradicted"), (0.0, "contradicted"), (None, "inconclusive"),
    (float("nan"), "inconclusive"),
])
def test_claim_verdict_edges(support, verdict):
    assert v.claim_verdict(support) == verdict


@pytest.mark.parametrize("low, high, verdict", [
    (82.0, 90.0, "reproduced"),  # inside [80, 90], touching the upper edge
    (79.9, 85.0, "inconclusive"),  # crosses the lower edge
    (70.0, 79.9, "contradicted"),  # entirely below
    (90.1, 95.0, "contradicted"),  # entirely above
    (70.0, 95.0, "inconclusive"),  # wider than the band
    (None, None, "inconclusive"),  # no interval
])
def test_value_verdict_edges(low, high, verdict):
    assert v.value_verdict(low, high, (80.0, 90.0)) == verdict


def test_band_edges_are_the_wilson_interval_of_the_papers_rate_plus_rounding():
    # Wilson 95 % at p = 0.914, n = 100 by hand: centre (p + z²/2n)/(1 + z²/n), half z/(1 + z²/n)·√(p(1-p)/n + z²/4n²)
    low, high = v.band_bounds(91.4, {"binomial": {"n": 100, "rounding": 0.5}, "unit": "percentage points"})
    assert (low, high) == pytest.approx((84.2628 - 0.5, 95.4742 + 0.5), abs=1e-3)
    low, high = v.band_bounds(3.5, {"binomial": {"n": 100, "rounding": 0.05}, "unit": "percentage points"})
    assert (low, high) == pytest.approx((1.2891 - 0.05, 9.1513 + 0.05), abs=1e-3)
    assert v.band_bounds(420.0, {"rel": 0.25}) == (315.0, 525.0)
    assert v.band_bounds(10.0, {"abs": 2.0}) == (8.0, 12.0)


def test_the_committed_bands_are_the_binomial_ones():
    spec = yaml.safe_load((DEFAULT_EXPECTED_DIR / "claims.yaml").read_text(encoding="utf-8"))
    assert spec["tolerances"]["success_rate_pct"]["binomial"] == {"n": 100, "rounding": 0.5}
    assert spec["tolerances"]["collision_rate_pct"]["binomial"] == {"n": 100, "rounding": 0.05}
    assert "3.1 points" in spec["tolerances"]["success_rate_pct"]["why"]  # the old rationale's real value


def _runs(success: dict[str, list[float]]) -> pd.DataFrame:
    """Five seeds per city and method; each city's runs get ``success`` shifted by the city's index."""
    rows = []
    for method, values in success.items():
        for i, city in enumerate(CITIES):
            rows += [{"method": method, "city": city, "seed": s, "eval_city": city, "eval_set": "held_out",
                      "action_mode": "greedy", "success_rate_pct": x + i, "collision_rate_pct": 2.0,
                      "convergence_episodes": np.nan} for s, x in enumerate(values)]
    return pd.DataFrame(rows)


def _write(root, runs: pd.DataFrame) -> None:
    folder = root / "paper_tables"
    folder.mkdir(parents=True, exist_ok=True)
    runs.to_csv(folder / "runs.csv", index=False)
    table = runs.groupby("method", sort=False)["success_rate_pct"].mean().reset_index()
    save_table(table, "table6_baselines", root)


@pytest.mark.parametrize("proposed, ppo_lstm, verdict, support", [
    ([90, 91, 92, 93, 94], [60, 61, 62, 63, 64], "reproduced", (1.0, 1.0)),  # a clear win
    ([60, 61, 62, 63, 64], [90, 91, 92, 93, 94], "contradicted", (0.0, 0.0)),  # a clear loss
    ([70, 75, 80, 85, 90], [71, 74, 81, 84, 89], "inconclusive", (0.3, 0.7)),  # a coin flip
])
def test_a_claim_is_judged_by_its_support(tmp_path, proposed, ppo_lstm, verdict, support):
    _write(tmp_path, _runs({"proposed": proposed, "ppo_lstm": ppo_lstm}))
    report = run_check(tmp_path / "paper_tables", DEFAULT_EXPECTED_DIR, echo=False)
    claim = report.claims.set_index("id").loc["proposed_beats_ppo_lstm"]
    assert claim["verdict"] == verdict
    assert support[0] <= claim["support"] <= support[1]
    line = next(x for x in report.markdown.splitlines() if x.startswith("| proposed_beats_ppo_lstm |"))
    assert f"| {verdict} | {100 * claim['support']:.0f}% |" in line  # the support printed beside the verdict
    assert "0 reproduced" in report.markdown or "1 reproduced" in report.markdown  # every outcome counted


def test_without_runs_a_claim_that_holds_is_inconclusive(tmp_path):
    save_table(pd.DataFrame({"method": ["proposed", "ppo_lstm"], "success_rate_pct": [95.0, 50.0]}),
               "table6_baselines", tmp_path)
    report = run_check(tmp_path / "paper_tables", DEFAULT_EXPECTED_DIR, echo=False)
    claim = report.claims.set_index("id").loc["proposed_beats_ppo_lstm"]
    assert (claim["verdict"], claim["holds"]) == ("inconclusive", True)
    assert "support unknown" in claim["detail"]


def test_resamples_follow_the_rule_of_the_cells_interval():
    one = _runs({"oracle": [99.0]})
    assert RunResamples(one.iloc[:1]).cell("table6_baselines", {"method": "oracle"}, "success_rate_pct") is None
    # one run per city (99, 100, 101 -> mean 100, s = 1): draws from the mean's t distribution, clipped to 100
    cell = RunResamples(one).cell("table6_baselines", {"method": "oracle"}, "collision_rate_pct")
    assert cell is not None and np.all(cell == 2.0)  # all three runs at 2 %: s = 0
    t = RunResamples(_runs({"ppo": [40.0]})).cell("table6_baselines", {"method": "ppo"}, "success_rate_pct")
    assert np.median(t) == pytest.approx(41.0, abs=0.1) and t.min() < 40.0 < 42.0 < t.max()
    # 2 runs per city, 6 runs: the city-stratified bootstrap of the IQM, within the runs' range
    runs = _runs({"ppo": [50.0, 60.0]})
    cell = RunResamples(runs, n_boot=50).cell("table6_baselines", {"method": "ppo"}, "success_rate_pct")
    assert cell.shape == (50,) and cell.min() >= 50.0 and cell.max() <= 62.0
    # with the tasks known (10 per run) every draw is a share of 10 tasks: the tasks' sampling added
    tasks = RunResamples(runs.assign(episodes=10), n_boot=200).cell("table6_baselines", {"method": "ppo"},
                                                                   "success_rate_pct")
    assert set(np.unique(tasks)) <= set(np.arange(0.0, 101.0, 10.0)) and tasks.std() > cell.std()


# ------------------------------------------------------------- issue 33: multiplicity, censoring, budget, bands
def test_support_becomes_two_bootstrap_p_values():
    assert v.support_p_values(1.0) == (1 / 2001, 1.0)
    assert v.support_p_values(0.0) == (1.0, 1 / 2001)
    assert v.support_p_values(0.5) == (1001 / 2001, 1001 / 2001)
    assert all(np.isnan(v.support_p_values(float("nan"))))
    assert (v.ALPHA, v.PAPER_TRAIN_EPISODES, v.SENSITIVITY_N) == (0.05, 10_000, (100, 500, 1000))


def test_holm_over_the_claim_family_decides_the_verdicts():
    claims = pd.DataFrame({"id": list("abcd"), "verdict": ["x"] * 4, "p_holds": [0.01, 0.04, 0.03, np.nan],
                           "p_fails": [0.9, 0.9, 0.9, np.nan]})
    out = v.family_verdicts(claims).set_index("id")
    # m = 3 (d has no p): 3 * 0.01 = 0.03; 2 * 0.03 = 0.06; max(0.06, 0.04) = 0.06
    assert out["p_holds_holm"].tolist()[:3] == pytest.approx([0.03, 0.06, 0.06])
    assert out["verdict"].tolist() == ["reproduced", "inconclusive", "inconclusive", "x"]  # raw b, c would pass
    assert v.adjusted_verdict(0.5, 0.05) == "contradicted" and v.adjusted_verdict(np.nan, np.nan) == "inconclusive"


def test_a_band_the_papers_n_does_not_fix_is_inconclusive_when_the_verdict_flips():
    tol = {"binomial": {"n": 100, "rounding": 0.5}, "unit": "percentage points"}
    # [90, 94] around 91.4: inside at n = 100 and 500, not at 1,000 ([89.0, 93.5])
    assert v.sensitivity_verdict(90.0, 94.0, 91.4, tol) == (
        "inconclusive", "n=100: reproduced; n=500: reproduced; n=1000: inconclusive")
    assert v.sensitivity_verdict(91.0, 92.0, 91.4, tol)[0] == "reproduced"  # inside at every n
    assert v.sensitivity_verdict(90.0, 94.0, 91.4, {**tol, "binomial": {**tol["binomial"], "stated": True}}) == (
        "reproduced", "")
    assert v.sensitivity_verdict(320.0, 500.0, 420.0, {"rel": 0.25}) == ("reproduced", "")  # band [315, 525]


def test_runs_that_trained_less_than_the_paper_cannot_test_a_claim():
    assert v.budget_verdict("contradicted", "d", 700.0) == (
        "not testable at this budget",
        "d; runs trained 700 of the paper's 10,000 episodes: contradicted at this budget")
    assert v.budget_verdict("contradicted", "d", 10_000.0) == ("contradicted", "d")
    assert v.budget_verdict("no data", "d", 700.0) == ("no data", "d")


def _converging(converged: dict[str, int], budget: float = 10_000.0) -> pd.DataFrame:
    """15 runs per method (5 seeds x 3 cities); the first ``converged[m]`` reach the yardstick at 5,000."""
    runs = _runs({m: [10.0] * 5 for m in converged})
    rank = runs.groupby("method").cumcount()
    runs["convergence_episodes"] = np.where(rank < runs["method"].map(converged), 5000.0, np.nan)
    return runs.assign(convergence_yardstick="common held-out evaluation", train_episodes=budget,
                       train_budget_episodes=budget)


def test_convergence_claims_are_decided_on_censored_runs(tmp_path):
    # "proposed converges in fewer episodes than PPO and SAC": proposed 0 of 15 converged, PPO 0 of 15, SAC 5 of 15
    _write(tmp_path, _converging({"proposed": 0, "ppo": 0, "sac": 5}))
    claim = run_check(tmp_path / "paper_tables", DEFAULT_EXPECTED_DIR, echo=False).claims.set_index("id").loc[
        "table6_convergence_labels"]
    assert "proposed 0/15 converged (median > 10,000)" in claim["detail"]
    assert "proposed sooner than sac: Fisher exact p = 0.0421 (the other way)" in claim["detail"]
    # p_fails = 2 pairs x 0.0421; the claim is not supported (p_holds = 1) and not refuted after adjustment
    assert claim["p_fails"] == pytest.approx(2 * 0.0421456, abs=1e-5) and claim["p_holds"] == 1.0
    assert (claim["verdict"], claim["holds"]) == ("inconclusive", False)


def test_convergence_where_both_converge_is_a_log_rank_test(tmp_path):
    from unav_core.report.check.convergence import pair_test
    a = (np.array([100.0, 200.0, 300.0, np.nan]), np.array([True, True, True, False]), np.full(4, 700.0))
    b = (np.array([600.0, np.nan, np.nan, np.nan]), np.array([True, False, False, False]), np.full(4, 700.0))
    p, direction, test = pair_test(a, b)
    assert (direction, test) == (1, "log-rank") and 0 < p < 0.2
    p, direction, test = pair_test(a, (b[0], np.zeros(4, dtype=bool), b[2]))
    assert (direction, test) == (1, "Fisher exact") and p == pytest.approx(0.1428, abs=1e-3)  # 3/4 vs 0/4


def test_a_study_trained_less_than_the_paper_is_not_testable(tmp_path):
    _write(tmp_path, _converging({"proposed": 0, "ppo": 0, "sac": 5}, budget=700.0))
    claims = run_check(tmp_path / "paper_tables", DEFAULT_EXPECTED_DIR, echo=False).claims.set_index("id")
    assert claims.loc["table6_convergence_labels", "verdict"] == "not testable at this budget"
    assert "runs trained 700 of the paper's 10,000 episodes: inconclusive at this budget" in claims.loc[
        "table6_convergence_labels", "detail"]


def test_a_median_beyond_the_budget_is_judged_from_the_budget_up():
    # "more than 720 episodes" against the paper's 420 (band [315, 525]): contradicted; "more than 400": open
    assert v.value_verdict(720.0, float("inf"), (315.0, 525.0)) == "contradicted"
    assert v.value_verdict(400.0, float("inf"), (315.0, 525.0)) == "inconclusive"
    assert v.value_verdict(float("nan"), float("inf"), (315.0, 525.0)) == "inconclusive"
