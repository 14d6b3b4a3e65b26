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


def test_resamples_give_no_interval_with_one_run_per_city():
    runs = _runs({"oracle": [99.0]})
    assert RunResamples(runs).cell("table6_baselines", {"method": "oracle"}, "success_rate_pct") is None
    runs = _runs({"ppo": [50.0, 60.0]})
    cell = RunResamples(runs, n_boot=50).cell("table6_baselines", {"method": "ppo"}, "success_rate_pct")
    assert cell.shape == (50,) and cell.min() >= 50.0 and cell.max() <= 62.0
