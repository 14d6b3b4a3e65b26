"""Aggregate statistics over training runs (Agarwal et al. 2021, "Deep RL at the edge of the statistical precipice").

Every estimator takes runs grouped by *stratum* (a task, e.g. the city a run trained and was
evaluated on): a mapping ``stratum -> 1-D array of per-run scores``. A plain array is one stratum.
Confidence intervals come from the stratified percentile bootstrap: each bootstrap sample
resamples runs with replacement *within* every stratum (keeping each stratum's run count), so a
stratum's share of the pooled sample never changes. Each result carries its ``n`` (the number of
runs) so that no interval is reported without it (:func:`format_interval`).

With a single run in every stratum each resample equals the data, so the interval collapses to
the point: that is no evidence of precision, only of n = 1, which the caller must show.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Hashable, Mapping, Sequence
from itertools import combinations
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats as sps

#: Runs grouped by stratum, or one flat array of runs (a single stratum).
Scores = Mapping[Hashable, ArrayLike] | ArrayLike

#: A statistic that reduces the runs along ``axis`` (like ``np.mean``, ``np.median``, :func:`iqm`).
Statistic = Callable[..., np.ndarray | float]


class Interval(NamedTuple):
    """A point estimate, its confidence interval and the number of runs it rests on."""

    point: float
    low: float
    high: float
    n: int


class ProfileBand(NamedTuple):
    """A performance profile: fraction of runs above each threshold, with pointwise CIs."""

    thresholds: np.ndarray
    point: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: int


def iqm(scores: ArrayLike, axis: int | None = None) -> np.ndarray | float:
    """Interquartile mean: the mean of the middle 50 % of the scores.

    Same convention as ``scipy.stats.trim_mean(scores, 0.25)``: ``floor(n / 4)`` values are cut
    from each end of the sorted scores and the rest are averaged. For n < 4 nothing is cut (the
    IQM is the mean); n = 4..7 cuts one value per end, n = 8..11 two, and so on.

    Parameters
    ----------
    scores
        Scores; flattened when ``axis`` is None.
    axis
        Axis to reduce along (the bootstrap passes ``axis=-1``).
    """
    values = np.asarray(scores, dtype=float)
    if values.size == 0:
        raise ValueError("iqm: no scores given (need at least one run)")
    return sps.trim_mean(values, 0.25, axis=axis)


def _strata(scores: Scores, name: str, *, allow_nan: bool = False) -> dict[Hashable, np.ndarray]:
    """Validate ``scores`` and return stratum -> 1-D float array (NaN allowed only with ``allow_nan``)."""
    raw = scores if isinstance(scores, Mapping) else {"all": scores}
    if not raw:
        raise ValueError(f"{name}: no strata given (expected a mapping stratum -> per-run scores)")
    strata = {}
    for key, values in raw.items():
        arr = np.asarray(values, dtype=float).ravel()
        if arr.size == 0:
            raise ValueError(f"{name}: stratum {key!r} has no runs; drop it or give it at least one score")
        if not np.all(np.isfinite(arr) | (allow_nan & np.isnan(arr))):
            raise ValueError(f"{name}: stratum {key!r} holds non-finite scores {arr[~np.isfinite(arr)].tolist()}; "
                             "decide what a missing run counts as before aggregating")
        strata[key] = arr
    return strata


def _check_bootstrap_args(n_boot: int, confidence: float, name: str) -> None:
    if n_boot < 1:
        raise ValueError(f"{name}: n_boot={n_boot} must be at least 1")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"{name}: confidence={confidence} must lie strictly between 0 and 1")


def _resample(strata: Mapping[Hashable, np.ndarray], n_boot: int, rng: np.random.Generator) -> list[np.ndarray]:
    """One (n_boot, n_k) matrix per stratum: runs drawn with replacement within the stratum."""
    return [arr[rng.integers(0, arr.size, size=(n_boot, arr.size))] for arr in strata.values()]


def _percentile_bounds(boot: np.ndarray, confidence: float) -> tuple[np.ndarray, np.ndarray]:
    alpha = 1.0 - confidence
    return np.quantile(boot, alpha / 2, axis=0), np.quantile(boot, 1 - alpha / 2, axis=0)


def stratified_bootstrap_ci(scores_by_task: Scores, statistic: Statistic = iqm, *, n_boot: int = 2000,
                            confidence: float = 0.95, seed: int = 0) -> Interval:
    """Statistic of the pooled runs with a stratified percentile-bootstrap CI.

    Parameters
    ----------
    scores_by_task
        Stratum -> per-run scores (or one flat array: a single stratum).
    statistic
        Reduces pooled runs along ``axis=-1`` (vectorised over bootstrap samples), e.g. :func:`iqm`,
        ``np.mean``, ``np.median``.
    n_boot
        Number of bootstrap samples.
    confidence
        Coverage of the interval (0.95: the 2.5 and 97.5 percentiles of the bootstrap statistics).
    seed
        Seed of the resampling; the same inputs and seed give the same interval.

    Returns
    -------
    Interval
        ``point`` = statistic of the pooled runs, ``low``/``high`` = percentile bounds,
        ``n`` = number of runs over all strata.
    """
    _check_bootstrap_args(n_boot, confidence, "stratified_bootstrap_ci")
    strata = _strata(scores_by_task, "stratified_bootstrap_ci")
    pooled = np.concatenate(list(strata.values()))
    boot = bootstrap_distribution(strata, statistic, n_boot=n_boot, rng=np.random.default_rng(seed))
    low, high = _percentile_bounds(boot, confidence)
    return Interval(float(statistic(pooled, axis=-1)), float(low), float(high), int(pooled.size))


def two_level_bootstrap_ci(outcomes_by_task: Mapping[Hashable, ArrayLike], statistic: Statistic = iqm, *,
                           n_boot: int = 2000, confidence: float = 0.95, seed: int = 0) -> Interval:
    """Statistic of the pooled runs with a two-level bootstrap CI: runs, then the tasks they drove.

    Each stratum (city) holds an ``(n_runs, n_tasks)`` matrix of per-task outcomes (e.g. 100 for
    a success, 0 for a failure); a run's score is its row mean. Every bootstrap sample draws the
    stratum's runs with replacement *and* its tasks with replacement, one task draw shared by all
    runs of the stratum, because they all drove the same tasks: a new task sample moves them
    together. The interval so covers run-to-run spread and the sampling of the tasks.

    Parameters
    ----------
    outcomes_by_task
        Stratum -> ``(n_runs, n_tasks)`` outcomes (the tasks in the same order for every run).
    statistic, n_boot, confidence, seed
        As in :func:`stratified_bootstrap_ci`.

    Returns
    -------
    Interval
        ``point`` = statistic of the runs' scores, ``n`` = number of runs over all strata.
    """
    _check_bootstrap_args(n_boot, confidence, "two_level_bootstrap_ci")
    if not outcomes_by_task:
        raise ValueError("two_level_bootstrap_ci: no strata given (expected stratum -> (n_runs, n_tasks) outcomes)")
    rng = np.random.default_rng(seed)
    scores, boot = [], []
    for key, raw in outcomes_by_task.items():
        m = np.asarray(raw, dtype=float)
        if m.ndim != 2 or 0 in m.shape or not np.all(np.isfinite(m)):
            raise ValueError(f"two_level_bootstrap_ci: stratum {key!r} must be a finite (n_runs, n_tasks) matrix "
                             f"with at least one run and task, got shape {m.shape}")
        n_runs, n_tasks = m.shape
        run_draw = rng.integers(0, n_runs, size=(n_boot, n_runs))
        task_draw = rng.integers(0, n_tasks, size=(n_boot, n_tasks))
        counts = np.zeros((n_boot, n_tasks))
        np.add.at(counts, (np.arange(n_boot)[:, None], task_draw), 1.0)
        per_run = counts @ m.T / n_tasks  # (n_boot, n_runs): every run's score on the drawn tasks
        boot.append(np.take_along_axis(per_run, run_draw, axis=1))
        scores.append(m.mean(axis=1))
    pooled = np.concatenate(scores)
    stats = np.asarray(statistic(np.concatenate(boot, axis=1), axis=-1), dtype=float)
    low, high = _percentile_bounds(stats, confidence)
    return Interval(float(statistic(pooled, axis=-1)), float(low), float(high), int(pooled.size))


def bootstrap_distribution(scores_by_task: Scores, statistic: Statistic = iqm, *, n_boot: int = 2000,
                           rng: np.random.Generator, allow_nan: bool = False) -> np.ndarray:
    """The statistic of ``n_boot`` stratified resamples of the runs (runs drawn within each stratum).

    The distribution behind :func:`stratified_bootstrap_ci`; ``unav check`` also reads from it the
    share of resamples in which a claim holds.

    Parameters
    ----------
    scores_by_task, statistic, n_boot
        As in :func:`stratified_bootstrap_ci`.
    rng
        The generator that draws the resamples (the caller owns its seed).
    allow_nan
        Keep NaN scores (runs without a value, e.g. not converged) for a statistic that handles
        them itself, such as :func:`iqm_of_finite`.

    Returns
    -------
    numpy.ndarray
        ``(n_boot,)`` statistics.
    """
    if n_boot < 1:
        raise ValueError(f"bootstrap_distribution: n_boot={n_boot} must be at least 1")
    strata = _strata(scores_by_task, "bootstrap_distribution", allow_nan=allow_nan)
    resamples = np.concatenate(_resample(strata, n_boot, rng), axis=1)
    return np.asarray(statistic(resamples, axis=-1), dtype=float)


def iqm_of_finite(scores: ArrayLike, axis: int = -1) -> np.ndarray:
    """:func:`iqm` over the finite scores of each slice along ``axis`` (NaN where none is finite).

    The statistic of the convergence columns: the IQM over the runs that converged.
    """
    values = np.moveaxis(np.asarray(scores, dtype=float), axis, -1)
    flat = values.reshape(-1, values.shape[-1])
    out = np.array([float(iqm(row[np.isfinite(row)])) if np.isfinite(row).any() else np.nan for row in flat])
    return out.reshape(values.shape[:-1]) if values.ndim > 1 else out[0]


def _pairwise_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) along the last axis of ``x`` and ``y``: wins count 1, ties 1/2 (= U / (n m))."""
    diff = x[..., :, None] - y[..., None, :]
    return (diff > 0).mean(axis=(-2, -1)) + 0.5 * (diff == 0).mean(axis=(-2, -1))


def probability_of_improvement(x_runs_by_task: Scores, y_runs_by_task: Scores, *, n_boot: int = 2000,
                               confidence: float = 0.95, seed: int = 0) -> Interval:
    """Probability that a run of X scores higher than a run of Y, averaged over tasks.

    Per task, P(X > Y) = U / (n m), the Mann-Whitney U statistic of X's n runs against Y's m runs
    (each pair with x > y counts 1, a tie 1/2); the tasks' values are averaged with equal weight.
    The CI resamples X's and Y's runs independently within each task.

    Parameters
    ----------
    x_runs_by_task, y_runs_by_task
        Task -> per-run scores; both must have the same tasks.
    n_boot, confidence, seed
        As in :func:`stratified_bootstrap_ci`.

    Returns
    -------
    Interval
        ``n`` is the smaller of X's and Y's total run counts (the coarser of the two samples).
    """
    _check_bootstrap_args(n_boot, confidence, "probability_of_improvement")
    xs = _strata(x_runs_by_task, "probability_of_improvement (x)")
    ys = _strata(y_runs_by_task, "probability_of_improvement (y)")
    if set(xs) != set(ys):
        raise ValueError(f"probability_of_improvement: X and Y cover different tasks (only X: "
                         f"{sorted(map(str, set(xs) - set(ys)))}, only Y: {sorted(map(str, set(ys) - set(xs)))}); "
                         "compare them on the tasks both have")
    tasks = list(xs)
    point = np.mean([_pairwise_improvement(xs[t], ys[t]) for t in tasks])
    rng = np.random.default_rng(seed)
    boot_x = _resample({t: xs[t] for t in tasks}, n_boot, rng)
    boot_y = _resample({t: ys[t] for t in tasks}, n_boot, rng)
    boot = np.mean([_pairwise_improvement(bx, by) for bx, by in zip(boot_x, boot_y)], axis=0)
    low, high = _percentile_bounds(boot, confidence)
    n = min(sum(a.size for a in xs.values()), sum(a.size for a in ys.values()))
    return Interval(float(point), float(low), float(high), int(n))


def performance_profile(scores: Scores, thresholds: ArrayLike, *, n_boot: int = 2000, confidence: float = 0.95,
                        seed: int = 0) -> ProfileBand:
    """Fraction of runs whose score exceeds each threshold tau, with stratified-bootstrap CIs.

    Runs of all strata are pooled with equal weight per run; the pointwise CI at each tau comes
    from the same bootstrap samples (resampled within strata).

    Parameters
    ----------
    scores
        Stratum -> per-run scores (or one flat array).
    thresholds
        The taus, in the scores' units.
    n_boot, confidence, seed
        As in :func:`stratified_bootstrap_ci`.
    """
    _check_bootstrap_args(n_boot, confidence, "performance_profile")
    taus = np.asarray(thresholds, dtype=float).ravel()
    if taus.size == 0:
        raise ValueError("performance_profile: no thresholds given")
    strata = _strata(scores, "performance_profile")
    pooled = np.concatenate(list(strata.values()))
    resamples = np.concatenate(_resample(strata, n_boot, np.random.default_rng(seed)), axis=1)
    point = (pooled[:, None] > taus).mean(axis=0)
    boot = (resamples[:, :, None] > taus).mean(axis=1)
    low, high = _percentile_bounds(boot, confidence)
    return ProfileBand(taus, point, low, high, int(pooled.size))


def proportion_ci(successes: int, n: int, confidence: float = 0.95) -> Interval:
    """Wilson score interval of a binomial proportion (e.g. episodes that reached the goal).

    Unlike the normal approximation it stays inside [0, 1] and does not collapse at 0 or n
    successes.

    Parameters
    ----------
    successes
        Number of successes, 0 <= successes <= n.
    n
        Number of trials, at least 1.
    confidence
        Coverage of the interval.
    """
    if n < 1:
        raise ValueError(f"proportion_ci: n={n} trials; a proportion needs at least one")
    if not 0 <= successes <= n:
        raise ValueError(f"proportion_ci: successes={successes} must lie in [0, n={n}]")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"proportion_ci: confidence={confidence} must lie strictly between 0 and 1")
    low, high = wilson_bounds(successes / n, n, confidence)
    return Interval(float(successes / n), low, high, int(n))


def wilson_bounds(p: float, n: float, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score bounds of a proportion ``p`` observed over ``n`` trials (``n`` need not be whole).

    ``unav check`` uses it for the paper's own rates, whose number of episodes is not stated.
    """
    z = sps.norm.ppf(0.5 + confidence / 2)
    denom = 1 + z**2 / n
    centre = (p + z**2 / (2 * n)) / denom
    half = z / denom * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def format_interval(point: float, low: float, high: float, n: int, *, scale: float = 100, digits: int = 1) -> str:
    """Format an estimate as ``"57.5 [48.4, 66.6] (n=10)"``; every interval states its n.

    Parameters
    ----------
    point, low, high, n
        The estimate, its bounds and its number of runs (an :class:`Interval` unpacks into these).
    scale
        Factor applied before printing (100: fractions as percentages; 1 for values already in units).
    digits
        Decimal places.

    Returns
    -------
    str
        ``"n/a (n=...)"`` when the point is not finite (e.g. no runs).
    """
    if not np.isfinite(point):
        return f"n/a (n={n})"
    return f"{point * scale:.{digits}f} [{low * scale:.{digits}f}, {high * scale:.{digits}f}] (n={n})"


# ------------------------------------------------------------------ small-n rules (issue 33)
MIN_IQM_RUNS = 4
"""Fewest runs for which the point estimate is called "IQM": below it ``trim_mean(.., 0.25)`` trims
nothing (``floor(n / 4) = 0``) and the estimate is the plain mean, labelled "mean"."""
MIN_INTERVAL_RUNS = 2
"""Fewest runs for any interval over runs: with one run there is no run-to-run spread ("too few runs")."""
MIN_BOOTSTRAP_RUNS = 4
"""Fewest runs for a percentile bootstrap over runs; from :data:`MIN_INTERVAL_RUNS` up to this the
interval is Student's t over the run means (:func:`t_interval`), which does not collapse at n = 3."""
EXACT_PERMUTATIONS = 200_000
"""Largest number of relabellings :func:`improvement_p_value` enumerates exactly; beyond, Monte Carlo."""
MONTE_CARLO_PERMUTATIONS = 20_000
"""Random relabellings of :func:`improvement_p_value` when exact enumeration is too large."""


def point_label(n: int) -> str:
    """``"IQM"`` from :data:`MIN_IQM_RUNS` runs on, else ``"mean"`` (what :func:`iqm` then computes)."""
    return "IQM" if n >= MIN_IQM_RUNS else "mean"


def strata_label(n_strata: int) -> str:
    """``"city-stratified"`` only over more than one stratum; one stratum is ``"one city"``."""
    return "city-stratified" if n_strata > 1 else "one city"


def t_interval(scores: ArrayLike, confidence: float = 0.95) -> Interval:
    """Mean of the run scores with Student's t interval, ``mean ± t(n-1) s / sqrt(n)``.

    It covers run-to-run spread only (runs as independent draws); its width stays positive
    whenever two runs differ, unlike a percentile bootstrap of 3 runs.

    Raises
    ------
    ValueError
        With fewer than :data:`MIN_INTERVAL_RUNS` scores or a confidence outside (0, 1).
    """
    values = np.asarray(scores, dtype=float).ravel()
    if values.size < MIN_INTERVAL_RUNS:
        raise ValueError(f"t_interval: {values.size} run(s); an interval over runs needs at least "
                         f"{MIN_INTERVAL_RUNS}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"t_interval: confidence={confidence} must lie strictly between 0 and 1")
    mean, sem = float(values.mean()), float(values.std(ddof=1) / np.sqrt(values.size))
    half = float(sps.t.ppf(0.5 + confidence / 2, values.size - 1)) * sem
    return Interval(mean, mean - half, mean + half, int(values.size))


def _subset_improvements(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) of every relabelling of the pooled ``x`` and ``y`` into groups of their sizes.

    P = U / (n m) with U the rank sum of the X group less n (n + 1) / 2; midranks count a tie 1/2.
    """
    ranks = sps.rankdata(np.concatenate([x, y]))
    picks = np.array(list(combinations(range(ranks.size), x.size)), dtype=int)
    u = ranks[picks].sum(axis=1) - x.size * (x.size + 1) / 2
    return u / (x.size * y.size)


def improvement_p_value(x_runs_by_task: Scores, y_runs_by_task: Scores, *, seed: int = 0) -> float:
    """Two-sided permutation p of P(X > Y) (:func:`probability_of_improvement`'s point) against 1/2.

    Runs are relabelled X or Y within each task (stratum), keeping each task's counts; the p is the
    share of relabellings whose P(X > Y) lies at least as far from 1/2 as the observed one. Over one
    stratum without ties this is the exact two-sided Mann-Whitney p (3 runs all above 3: 2/20 = 0.10);
    ties count 1/2 as in the statistic. All relabellings are enumerated when there are at most
    :data:`EXACT_PERMUTATIONS`, else :data:`MONTE_CARLO_PERMUTATIONS` random ones (p = (k + 1) / (N + 1)).
    """
    xs = _strata(x_runs_by_task, "improvement_p_value (x)")
    ys = _strata(y_runs_by_task, "improvement_p_value (y)")
    if set(xs) != set(ys):
        raise ValueError("improvement_p_value: X and Y cover different tasks; compare them on the tasks both have")
    tasks = list(xs)
    observed = float(np.mean([_pairwise_improvement(xs[t], ys[t]) for t in tasks]))
    sizes = [math.comb(xs[t].size + ys[t].size, xs[t].size) for t in tasks]
    far = abs(observed - 0.5) - 1e-12
    if math.prod(sizes) <= EXACT_PERMUTATIONS:
        total = np.zeros(1)
        for t in tasks:
            total = (total[:, None] + _subset_improvements(xs[t], ys[t])[None, :]).ravel()
        return float(np.mean(np.abs(total / len(tasks) - 0.5) >= far))
    rng = np.random.default_rng(seed)
    total = np.zeros(MONTE_CARLO_PERMUTATIONS)
    for t in tasks:
        pooled = np.concatenate([xs[t], ys[t]])
        perm = rng.permuted(np.broadcast_to(pooled, (MONTE_CARLO_PERMUTATIONS, pooled.size)), axis=1)
        total += _pairwise_improvement(perm[:, :xs[t].size], perm[:, xs[t].size:])
    hits = int(np.sum(np.abs(total / len(tasks) - 0.5) >= far))
    return (hits + 1) / (MONTE_CARLO_PERMUTATIONS + 1)


def smallest_exact_p(sizes: Sequence[tuple[int, int]]) -> float:
    """The smallest two-sided p :func:`improvement_p_value` can give, whatever the runs' scores: with
    ``(n_x, n_y)`` runs per stratum (task or city), only the two relabellings where every X run lies above
    (or below) every Y run in every stratum are as extreme, so p ≥ 2 / Π C(n_x + n_y, n_x) (3 runs against
    3 in one stratum: 2/20 = 0.10; 5 against 5: 2/252 ≈ 0.0079). Where this exceeds the significance level
    (Holm-adjusted: × the family's size), no difference of any size can be found at these n.

    Raises
    ------
    ValueError
        If ``sizes`` is empty or a stratum has no run on one side.
    """
    if not sizes or any(int(a) < 1 or int(b) < 1 for a, b in sizes):
        raise ValueError(f"smallest_exact_p: every stratum needs runs on both sides, got {list(sizes)}")
    return min(1.0, 2.0 / math.prod(math.comb(int(a) + int(b), int(a)) for a, b in sizes))


def holm(p_values: ArrayLike) -> np.ndarray:
    """Holm-Bonferroni adjusted p-values (step-down; NaN entries are left out of the family and stay NaN).

    The k-th smallest of m p-values becomes ``max_{j<=k} min(1, (m - j + 1) p_(j))``; rejecting
    where the adjusted p is at most alpha controls the family-wise error rate at alpha.
    """
    p = np.asarray(p_values, dtype=float).ravel()
    out = np.full(p.shape, np.nan)
    finite = np.flatnonzero(np.isfinite(p))
    order = finite[np.argsort(p[finite], kind="stable")]
    m = len(order)
    scaled = np.minimum(1.0, (m - np.arange(m)) * p[order])
    out[order] = np.maximum.accumulate(scaled)
    return out


def fisher_p_value(converged_a: int, n_a: int, converged_b: int, n_b: int) -> float:
    """Two-sided Fisher exact p of two fractions (e.g. runs converged: 0 of 15 against 5 of 15, p = 0.042).

    Raises
    ------
    ValueError
        If a count lies outside ``[0, n]`` or a group has no runs.
    """
    for k, n in ((converged_a, n_a), (converged_b, n_b)):
        if n < 1 or not 0 <= k <= n:
            raise ValueError(f"fisher_p_value: {k} of {n} is not a count of a non-empty group")
    table = [[converged_a, n_a - converged_a], [converged_b, n_b - converged_b]]
    return float(sps.fisher_exact(table).pvalue)


class CensoredMedian(NamedTuple):
    """Kaplan-Meier median time to an event with its interval; ``inf`` where it lies beyond the budget."""

    point: float
    low: float
    high: float
    n: int
    events: int


def _censored(times: ArrayLike, events: ArrayLike, budget: ArrayLike) -> sps.CensoredData:
    t, e = np.asarray(times, dtype=float).ravel(), np.asarray(events, dtype=bool).ravel()
    b = np.broadcast_to(np.asarray(budget, dtype=float), t.shape)
    if t.size == 0:
        raise ValueError("censored data: no runs given")
    if np.any(e & ~np.isfinite(t)):
        raise ValueError("censored data: a run that reached the criterion needs its episode")
    return sps.CensoredData(uncensored=t[e], right=b[~e])


def _first_at_or_below(quantiles: np.ndarray, probabilities: np.ndarray, level: float) -> float:
    hit = np.flatnonzero(np.nan_to_num(probabilities, nan=1.0) <= level + 1e-12)
    return float(quantiles[hit[0]]) if len(hit) else float("inf")


def kaplan_meier_median(times: ArrayLike, events: ArrayLike, budget: ArrayLike, *,
                        confidence: float = 0.95) -> CensoredMedian:
    """Kaplan-Meier median episodes to a criterion, runs that never reached it censored at their budget.

    The interval is the set of times at which the pointwise log-log interval of the survival curve
    contains 1/2 (Brookmeyer and Crowley): its low end is where the curve's lower bound first
    reaches 1/2, its high end where the upper bound does; ``inf`` where that is not within the
    budget (fewer than half the runs reached the criterion: the median lies beyond the budget).

    Parameters
    ----------
    times
        Per run, the training episodes at which it reached the criterion (ignored where it did not).
    events
        Per run, whether it reached the criterion.
    budget
        Training episodes of each run (a scalar for all): where a run that did not is censored.
    confidence
        Coverage of the interval.
    """
    data = _censored(times, events, budget)
    reached = np.asarray(events, dtype=bool).ravel()
    n, k = int(reached.size), int(reached.sum())
    if k == 0:
        return CensoredMedian(float("inf"), float("inf"), float("inf"), n, 0)
    sf = sps.ecdf(data).sf
    with warnings.catch_warnings():  # undefined (NaN) where the curve reaches 0: read as not reaching 1/2
        warnings.simplefilter("ignore", RuntimeWarning)
        ci = sf.confidence_interval(confidence, method="log-log")
    q = sf.quantiles
    return CensoredMedian(_first_at_or_below(q, sf.probabilities, 0.5),
                          _first_at_or_below(q, ci.low.probabilities, 0.5),
                          _first_at_or_below(q, ci.high.probabilities, 0.5), n, k)


def logrank_test(times_a: ArrayLike, events_a: ArrayLike, budget_a: ArrayLike, times_b: ArrayLike,
                 events_b: ArrayLike, budget_b: ArrayLike) -> tuple[float, float]:
    """Two-sided log-rank test of two groups' times to a criterion (censored at the budgets).

    Returns
    -------
    tuple
        ``(statistic, p)``: the statistic is positive where group a reaches the criterion sooner.
    """
    res = sps.logrank(_censored(times_a, events_a, budget_a), _censored(times_b, events_b, budget_b))
    return float(res.statistic), float(res.pvalue)


def t_draws(scores: ArrayLike, *, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """``(n_boot,)`` draws of the mean of the runs from the sampling distribution behind
    :func:`t_interval`: ``mean + s / sqrt(n) T`` with ``T`` Student's t on ``n - 1`` degrees of freedom.

    The resampling counterpart of :func:`t_interval` where a percentile bootstrap of so few runs
    would only permute the same values (``unav check`` reads a claim's support from it).

    Raises
    ------
    ValueError
        With fewer than :data:`MIN_INTERVAL_RUNS` scores.
    """
    values = np.asarray(scores, dtype=float).ravel()
    if values.size < MIN_INTERVAL_RUNS:
        raise ValueError(f"t_draws: {values.size} run(s); needs at least {MIN_INTERVAL_RUNS}")
    sem = values.std(ddof=1) / np.sqrt(values.size)
    return values.mean() + sem * rng.standard_t(values.size - 1, size=n_boot)


def task_draws(rates_pct: ArrayLike, tasks: int, rng: np.random.Generator) -> np.ndarray:
    """Each rate (in %) redrawn as the share of ``tasks`` binomial trials: the sampling of the tasks
    that the Wilson widening of a rate's interval stands for, applied to resampled cell values."""
    p = np.clip(np.asarray(rates_pct, dtype=float) / 100.0, 0.0, 1.0)
    return 100.0 * rng.binomial(tasks, p) / tasks
