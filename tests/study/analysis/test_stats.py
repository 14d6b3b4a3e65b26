"""IQM, stratified bootstrap, probability of improvement, performance profiles and Wilson intervals
against values computed by hand (the arithmetic is in the comments)."""

import numpy as np
import pytest
from scipy import stats as sps

from unav_core.study.analysis.stats import (
    Interval,
    format_interval,
    improvement_p_value,
    iqm,
    performance_profile,
    probability_of_improvement,
    proportion_ci,
    smallest_exact_p,
    stratified_bootstrap_ci,
)


def test_iqm_cuts_a_quarter_of_the_runs_from_each_end():
    # n = 8: floor(8/4) = 2 cut per end -> mean(3, 4, 5, 6) = 4.5; the outlier 100 has no weight
    assert iqm([100, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # n = 5: 1 cut per end -> mean(2, 3, 4) = 3
    assert iqm([50, 1, 2, 3, 4]) == pytest.approx(3.0)
    # n = 4: 1 cut per end -> mean(1, 2) = 1.5
    assert iqm([0, 10, 1, 2]) == pytest.approx(1.5)
    # n = 3: nothing cut -> plain mean (0 + 1 + 5) / 3 = 2
    assert iqm([0, 1, 5]) == pytest.approx(2.0)
    assert iqm([0.3]) == pytest.approx(0.3)
    # along an axis: one IQM per row
    np.testing.assert_allclose(iqm(np.array([[0, 10, 1, 2], [1, 1, 1, 1]]), axis=-1), [1.5, 1.0])
    with pytest.raises(ValueError, match="no scores"):
        iqm([])


def test_bootstrap_of_two_values_is_their_range():
    # Resamples of {0, 1} (n = 2) have mean 0, 0.5, 1 with probability 1/4, 1/2, 1/4, so the
    # 2.5 and 97.5 percentiles are 0 and 1: a "95 % CI" of two seeds is just [min, max].
    ci = stratified_bootstrap_ci([0.0, 1.0], np.mean)
    assert ci == Interval(0.5, 0.0, 1.0, 2)
    # The 30 and 70 percentiles both fall inside the 1/2 mass at 0.5.
    narrow = stratified_bootstrap_ci([0.0, 1.0], np.mean, confidence=0.4)
    assert (narrow.low, narrow.high) == (0.5, 0.5)


def test_bootstrap_is_deterministic_per_seed():
    scores = {"baghdad": [0.2, 0.5, 0.55, 0.9, 0.3], "erbil": [0.6, 0.1, 0.7]}
    first = stratified_bootstrap_ci(scores, seed=3, n_boot=50)
    assert stratified_bootstrap_ci(scores, seed=3, n_boot=50) == first
    # with 50 resamples the percentile bounds move with the seed
    assert stratified_bootstrap_ci(scores, seed=4, n_boot=50) != first
    # IQM of the 8 pooled runs: sorted 0.1 0.2 | 0.3 0.5 0.55 0.6 | 0.7 0.9 -> mean of the middle four = 0.4875
    assert first.point == pytest.approx(0.4875)
    assert first.n == 8
    assert first.low <= first.point <= first.high


def test_degenerate_samples_collapse_the_interval():
    # One run, or runs that all agree: every resample equals the data, so the CI is the point.
    assert stratified_bootstrap_ci({"mosul": [0.42]}) == Interval(0.42, 0.42, 0.42, 1)
    assert stratified_bootstrap_ci({"a": [0.7] * 5, "b": [0.7] * 3}) == Interval(0.7, 0.7, 0.7, 8)


def test_resampling_never_mixes_strata():
    # Stratum a holds values < 10, stratum b values >= 10. Counting values >= 10 per resample
    # gives exactly b's run count (2) in every resample when runs never cross strata.
    def count_from_b(x, axis):
        return (np.asarray(x) >= 10).sum(axis=axis)

    ci = stratified_bootstrap_ci({"a": [0, 1, 2], "b": [10, 11]}, count_from_b, n_boot=500)
    assert (ci.point, ci.low, ci.high) == (2, 2, 2)


def test_stratified_and_pooled_resampling_give_different_widths():
    # a = ten 0s, b = ten 1s. Stratified: every resample has ten 0s and ten 1s -> mean 0.5 exactly,
    # width 0. Pooled (one stratum of 20): the number of 1s is Binomial(20, 1/2), so the mean varies
    # (sd = 0.5 / sqrt(20) = 0.11; 95 % range about 0.3-0.7).
    stratified = stratified_bootstrap_ci({"a": [0.0] * 10, "b": [1.0] * 10}, np.mean)
    pooled = stratified_bootstrap_ci([0.0] * 10 + [1.0] * 10, np.mean)
    assert (stratified.low, stratified.high) == (0.5, 0.5)
    assert pooled.point == 0.5
    assert pooled.high - pooled.low > 0.3


def test_probability_of_improvement_by_hand():
    # Task a: x = (3, 5), y = (1, 3, 4). Pairs: 3>1 (1), 3=3 (1/2), 3<4 (0), 5 beats all three (3)
    # -> 4.5 / 6 = 0.75. Task b: x = (0), y = (0, 1): tie (1/2) + loss (0) -> 0.5 / 2 = 0.25.
    # Averaged over the two tasks: 0.5.
    x = {"a": [3.0, 5.0], "b": [0.0]}
    y = {"a": [1.0, 3.0, 4.0], "b": [0.0, 1.0]}
    result = probability_of_improvement(x, y)
    assert result.point == pytest.approx(0.5)
    assert result.n == 3  # X has 3 runs, Y 5
    assert 0.0 <= result.low <= result.point <= result.high <= 1.0
    # Per task it is the Mann-Whitney U of x against y divided by n m.
    u = sps.mannwhitneyu(x["a"], y["a"]).statistic
    assert u / 6 == pytest.approx(0.75)
    # P(X > Y) + P(Y > X) = 1 (ties split evenly)
    assert probability_of_improvement(y, x).point == pytest.approx(0.5)
    assert probability_of_improvement(x, y, seed=1) == probability_of_improvement(x, y, seed=1)


def test_probability_of_improvement_of_a_dominating_method_is_one():
    better = {"baghdad": [0.8, 0.9], "erbil": [0.7, 0.75, 0.8]}
    worse = {"baghdad": [0.1, 0.2, 0.3], "erbil": [0.0, 0.5]}
    assert probability_of_improvement(better, worse) == Interval(1.0, 1.0, 1.0, 5)
    assert probability_of_improvement(worse, better) == Interval(0.0, 0.0, 0.0, 5)


def test_probability_of_improvement_needs_the_same_tasks():
    with pytest.raises(ValueError, match=r"only X: \['erbil'\]"):
        probability_of_improvement({"baghdad": [1.0], "erbil": [1.0]}, {"baghdad": [0.0]})


def test_performance_profile_counts_runs_strictly_above_each_threshold():
    # runs 0.1, 0.5, 0.5, 0.9: > 0 all four (1.0); > 0.5 only 0.9 (0.25); > 0.95 none (0.0)
    band = performance_profile([0.1, 0.5, 0.5, 0.9], [0.0, 0.5, 0.95])
    np.testing.assert_allclose(band.point, [1.0, 0.25, 0.0])
    assert band.n == 4
    # at the ends every resample agrees
    assert (band.low[0], band.high[0], band.low[2], band.high[2]) == (1.0, 1.0, 0.0, 0.0)
    assert band.low[1] <= 0.25 <= band.high[1] and band.high[1] > band.low[1]
    # stratified: two runs at 0 in one city and two at 1 in the other -> exactly half above 0.5
    strat = performance_profile({"a": [0.0, 0.0], "b": [1.0, 1.0]}, [0.5])
    assert (strat.point[0], strat.low[0], strat.high[0]) == (0.5, 0.5, 0.5)


def test_wilson_interval_by_hand():
    # z = 1.959964, z^2 = 3.841459, n = 10.
    # 5/10: centre = (0.5 + z^2/20) / (1 + z^2/10) = 0.692073 / 1.384146 = 0.5;
    #       half = z / 1.384146 * sqrt(0.025 + z^2/400) = 1.416010 * 0.186021 = 0.263407
    ci = proportion_ci(5, 10)
    assert (ci.point, ci.n) == (0.5, 10)
    assert ci.low == pytest.approx(0.236593, abs=1e-6)
    assert ci.high == pytest.approx(0.763407, abs=1e-6)
    # 0/10: centre = 0.192073 / 1.384146 = 0.138767 = half -> [0, 0.277533]; not [0, 0] as the
    # normal approximation would say
    zero = proportion_ci(0, 10)
    assert zero.low == pytest.approx(0.0, abs=1e-12)
    assert zero.high == pytest.approx(0.277533, abs=1e-6)
    full = proportion_ci(10, 10)  # mirror image of 0/10
    assert (full.low, full.high) == (pytest.approx(1 - zero.high), pytest.approx(1.0))


def test_wilson_rejects_impossible_counts():
    with pytest.raises(ValueError, match="n=0"):
        proportion_ci(0, 0)
    with pytest.raises(ValueError, match="successes=11"):
        proportion_ci(11, 10)


def test_format_interval_always_states_n():
    assert format_interval(0.575, 0.484, 0.666, 10) == "57.5 [48.4, 66.6] (n=10)"
    assert format_interval(*proportion_ci(5, 10)) == "50.0 [23.7, 76.3] (n=10)"
    assert format_interval(1153.0, 900.0, 1300.0, 6, scale=1, digits=0) == "1153 [900, 1300] (n=6)"
    assert format_interval(float("nan"), float("nan"), float("nan"), 0) == "n/a (n=0)"


@pytest.mark.parametrize("scores, match", [
    ({}, "no strata"),
    ({"baghdad": []}, "stratum 'baghdad' has no runs"),
    ({"erbil": [0.5, float("nan")]}, "stratum 'erbil' holds non-finite"),
])
def test_bad_scores_name_the_stratum(scores, match):
    with pytest.raises(ValueError, match=match):
        stratified_bootstrap_ci(scores)


def test_bad_bootstrap_settings_are_rejected():
    with pytest.raises(ValueError, match="confidence=1.5"):
        stratified_bootstrap_ci([1.0], confidence=1.5)
    with pytest.raises(ValueError, match="n_boot=0"):
        performance_profile([1.0], [0.5], n_boot=0)


def test_two_level_bootstrap_adds_the_spread_of_the_tasks():
    from unav_core.study.analysis.stats import two_level_bootstrap_ci
    # three identical runs per city: resampling runs alone shows no spread; the tasks they drove do
    city = np.tile(np.r_[np.full(6, 100.0), np.zeros(4)], (3, 1))  # each run: 60 % of 10 tasks
    ci = two_level_bootstrap_ci({"a": city, "b": city}, n_boot=500)
    assert ci.point == pytest.approx(60.0) and ci.n == 6
    assert ci.low < 50.0 and ci.high > 70.0
    flat = stratified_bootstrap_ci({"a": city.mean(axis=1), "b": city.mean(axis=1)}, n_boot=500)
    assert flat.low == flat.high == 60.0
    # tasks every run solves (or fails) add nothing
    sure = two_level_bootstrap_ci({"a": np.full((2, 5), 100.0)}, n_boot=100)
    assert (sure.low, sure.high) == (100.0, 100.0)
    with pytest.raises(ValueError, match="stratum 'a' must be a finite"):
        two_level_bootstrap_ci({"a": np.ones(3)})


# ------------------------------------------------------------------ small-n rules, tests, censored data
def test_iqm_is_labelled_mean_below_four_runs():
    from unav_core.study.analysis.stats import MIN_IQM_RUNS, point_label, strata_label
    assert MIN_IQM_RUNS == 4
    assert [point_label(n) for n in (1, 2, 3, 4, 9)] == ["mean", "mean", "mean", "IQM", "IQM"]
    assert iqm([0.0, 1.0, 5.0]) == pytest.approx(2.0)  # n = 3 trims nothing: the mean
    assert strata_label(1) == "one city" and strata_label(2) == "city-stratified"


def test_t_interval_over_three_runs_has_width():
    from unav_core.study.analysis.stats import t_interval
    # mean 2, s = 1, t(2, 0.975) = 4.3027: 2 ± 4.3027 / sqrt(3) = 2 ± 2.4841
    ci = t_interval([1.0, 2.0, 3.0])
    assert (ci.point, ci.n) == (2.0, 3)
    assert ci.low == pytest.approx(2 - 2.48414, abs=1e-4) and ci.high == pytest.approx(2 + 2.48414, abs=1e-4)
    with pytest.raises(ValueError, match="at least 2"):
        t_interval([1.0])


def test_three_runs_all_above_three_give_the_exact_two_sided_p_of_one_tenth():
    from scipy.stats import mannwhitneyu

    from unav_core.study.analysis.stats import improvement_p_value
    # 2 of the C(6, 3) = 20 relabellings are as extreme (all above, all below): p = 0.10, never below
    assert improvement_p_value([4.0, 5.0, 6.0], [1.0, 2.0, 3.0]) == pytest.approx(0.10)
    assert mannwhitneyu([4, 5, 6], [1, 2, 3], method="exact").pvalue == pytest.approx(0.10)
    # one stratum without ties: the exact Mann-Whitney p
    x, y = [4.0, 1.5, 6.0, 7.0], [1.0, 2.0, 3.0, 0.5]
    assert improvement_p_value(x, y) == pytest.approx(mannwhitneyu(x, y, method="exact").pvalue)
    # two cities, each 3 above 3: only the two all-one-way relabellings of 400 are as extreme
    assert improvement_p_value({"a": [4, 5, 6], "b": [4, 5, 6]}, {"a": [1, 2, 3], "b": [1, 2, 3]}) == 2 / 400
    # too many relabellings to enumerate: Monte Carlo, (k + 1) / (N + 1) never 0
    big = improvement_p_value(np.arange(15) + 100.0, np.arange(15.0))
    assert 0 < big < 1e-3


def test_the_smallest_exact_p_by_hand():
    assert smallest_exact_p([(3, 3)]) == pytest.approx(2 / 20)  # C(6, 3) = 20 relabellings, two as extreme
    assert smallest_exact_p([(5, 5)]) == pytest.approx(2 / 252)
    assert smallest_exact_p([(3, 3), (3, 3)]) == pytest.approx(2 / 400)  # two cities as strata
    assert smallest_exact_p([(1, 1)]) == 1.0  # 2 / C(2, 1) = 1
    # it is what improvement_p_value gives for fully separated runs
    separated = improvement_p_value({"c": [5.0, 6.0, 7.0]}, {"c": [1.0, 2.0, 3.0]})
    assert separated == pytest.approx(smallest_exact_p([(3, 3)]))
    with pytest.raises(ValueError, match="both sides"):
        smallest_exact_p([(3, 0)])


def test_holm_on_a_known_set_of_p_values():
    from unav_core.study.analysis.stats import holm
    # sorted 0.005, 0.01, 0.03, 0.04 (m = 4): 4*0.005 = 0.02, 3*0.01 = 0.03, 2*0.03 = 0.06, max(0.06, 0.04) = 0.06
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    adjusted = holm([0.2, np.nan, 0.9])  # NaN is not in the family (m = 2)
    assert adjusted[0] == pytest.approx(0.4) and np.isnan(adjusted[1]) and adjusted[2] == pytest.approx(0.9)
    assert holm([0.6, 0.7]).tolist() == [1.0, 1.0]  # capped at 1


def test_fisher_exact_on_runs_converged():
    from unav_core.study.analysis.stats import fisher_p_value
    assert fisher_p_value(0, 15, 5, 15) == pytest.approx(0.042, abs=5e-4)
    assert fisher_p_value(3, 3, 3, 3) == 1.0
    with pytest.raises(ValueError, match="count"):
        fisher_p_value(4, 3, 0, 3)


def test_kaplan_meier_median_censors_runs_at_their_budget():
    from unav_core.study.analysis.stats import kaplan_meier_median, logrank_test
    # 3 of 5 converge at 100, 200, 300; 2 censored at 700: S = 0.8, 0.6, 0.4 -> the median is 300
    km = kaplan_meier_median([100, 200, 300, np.nan, np.nan], [True, True, True, False, False], 700)
    assert (km.point, km.n, km.events) == (300.0, 5, 3)
    assert km.low == 100.0 and km.high == float("inf")  # the upper curve never reaches 1/2 within the budget
    none = kaplan_meier_median([np.nan] * 5, [False] * 5, 700)  # none converged: beyond the budget, not "no data"
    assert (none.point, none.low, none.events) == (float("inf"), float("inf"), 0)
    # the statistic is positive where the first group converges sooner
    stat, p = logrank_test([100, 200, 300, 0, 0], [1, 1, 1, 0, 0], 700, [500, 0, 0, 0, 0], [1, 0, 0, 0, 0], 700)
    assert stat > 0 and p == pytest.approx(0.149, abs=1e-3)
