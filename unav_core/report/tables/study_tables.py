"""The paper's tables (5, 6, 7, 8, Figure 2's data, generalization, spatial hold-out, budget) from the study's runs.

Every builder takes the per-run table of :func:`unav_core.study.analysis.results.per_run` (and, where it
lists cities, the no-data reasons) and returns one ``pandas.DataFrame`` for
:func:`unav_core.report.tables.save_table`; every cell's estimate and interval is
:func:`unav_core.study.analysis.results.cell_interval` of its runs (IQM from 4 runs, the mean below; the
interval rule stated in ``ci_covers``), so a cell shown by several tables has one interval. Every
per-city table lists all six cities; those without data are "no data" rows with the reason.
The column names follow :mod:`unav_core.report.check`'s schema.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ...config import Profile
from ...maps.city_rows import complete_cities
from ...study.analysis.results import (
    CONVERGENCE_COLUMNS,
    aggregate,
    convergence_summary,
    health_counts,
    own_city_runs,
    per_run,
    seen_city_runs,
    unseen_city_runs,
)
from ...study.analysis.stats import (
    MIN_BOOTSTRAP_RUNS,
    format_interval,
    holm,
    improvement_p_value,
    iqm,
    performance_profile,
    probability_of_improvement,
    wilson_bounds,
)
from ...study.registry.methods import get_method, method_label, methods_in
from ...study.runs.evaluate import generalization_score
from ...tasks.scenario_types import SCENARIOS


def _order(df: pd.DataFrame, methods: Sequence[str]) -> pd.DataFrame:
    present = set(df["method"])
    return df.set_index("method").reindex([m for m in methods if m in present]).reset_index()


INTERVALS_HEADER = (
    "`estimator`: the IQM over runs from 4 runs on, the plain mean below (an IQM of 3 trims nothing). 95 % "
    "intervals by one rule for every table (`ci_covers` states it with its n): no interval below 2 runs (too few "
    "runs); Student t over the run means below 4 runs or with one run in a city; from 4 runs the percentile "
    "bootstrap of the IQM, resampled within city (city-stratified only over more than one city). Success and "
    "collision intervals are widened to contain the Wilson interval of the rate over the tasks every run drove "
    "(task sampling, shared by the runs), so no rate interval has zero width. Rows pooled over cities take the "
    "IQM over all their runs. Convergence (learned methods, common held-out yardstick): runs that never reach "
    "it within their budget are censored there; `fraction_converged_pct` with its Wilson interval and "
    "`convergence_episodes` the Kaplan-Meier median with its interval (inf: beyond the budget, fewer than half "
    "converged). `n_not_learned`: runs whose best yardstick success never rose above the untrained policy's "
    "interval; `n_collapsed`: runs that fell more than 20 points below their own best on the yardstick. "
    "`seeds` says what a run's seed varies.")
"""The header line of every table over runs (written above the Markdown table by ``save_table``)."""
P_BETTER_HEADER = (
    "`p_proposed_better`: probability that a run of the proposed method has a higher held-out success than a "
    "run of the row's method, P(X > Y) with ties counted 1/2 (Mann-Whitney U / nm), computed within each city "
    "and averaged over cities with equal weight. Its bootstrap interval is shown only with at least "
    f"{MIN_BOOTSTRAP_RUNS} runs per city on both sides and not of zero width (3 runs against 3 resample to [1, 1]); "
    "beside it the "
    "two-sided permutation p of P(X > Y) = 1/2 with runs relabelled within city (over one city without ties the "
    "exact Mann-Whitney p: 3 runs all above 3 give 0.10): `p_proposed_better_p`, and Holm-adjusted over the "
    "table's comparisons `p_proposed_better_p_holm`.")
"""Table 6's header line for :func:`~unav_core.study.analysis.stats.probability_of_improvement`."""
LEARNED_SEEDS = "training seeds (each trains its own model)"
PLANNER_SEEDS = "episode seeds only (planners are not trained)"


def _labels(df: pd.DataFrame, table: str) -> pd.DataFrame:
    at = df.columns.get_loc("method") + 1
    df.insert(at, "label", [method_label(m, table=table) for m in df["method"]])
    df.insert(at + 1, "seeds", [LEARNED_SEEDS if get_method(m).learned else PLANNER_SEEDS for m in df["method"]])
    df.attrs["header"] = INTERVALS_HEADER
    return df


def table5(runs: pd.DataFrame, reasons: dict[str, str], *, episodes: pd.DataFrame | None = None) -> pd.DataFrame:
    """Table 5: the proposed method per city (SR, CR, path length, convergence episodes).

    ``episodes`` is accepted for the notebooks' calls and not read: a cell's interval comes from its
    runs alone (:func:`~unav_core.study.analysis.results.cell_interval`), the same in every table.
    """
    df = complete_cities(aggregate(own_city_runs(runs, ["proposed"]), ["city"]), reasons)
    df.attrs["header"] = INTERVALS_HEADER
    return df


def improvement_against(runs: pd.DataFrame, subject: str, methods: Sequence[str]) -> pd.DataFrame:
    """P(a run of ``subject`` beats a run of each method) on held-out success, per method of ``methods``.

    Columns ``method``, ``p_better`` (within city, averaged over cities), ``p_better_lo`` /
    ``p_better_hi`` (its bootstrap interval, blank below :data:`~unav_core.study.analysis.stats.MIN_BOOTSTRAP_RUNS`
    runs per city on either side or where it has zero width: the runs are fully separated and
    resampling shows no spread), ``p_value`` (:func:`~unav_core.study.analysis.stats.improvement_p_value`) and
    ``p_holm`` (Holm-adjusted over the methods compared); NaN for ``subject`` itself and methods
    sharing no city with it.
    """
    def by_city(method: str) -> dict[str, np.ndarray]:
        own = runs[runs["method"] == method]
        return {c: g["success_rate_pct"].to_numpy(dtype=float) for c, g in own.groupby("city")}

    mine, rows = by_city(subject), []
    for m in methods:
        other = by_city(m)
        common = sorted(set(mine) & set(other))
        if m == subject or not common:
            rows.append({"method": m, "p_better": float("nan"), "p_better_lo": float("nan"),
                         "p_better_hi": float("nan"), "p_value": float("nan")})
            continue
        x, y = {c: mine[c] for c in common}, {c: other[c] for c in common}
        ci = probability_of_improvement(x, y)
        enough = min(min(len(x[c]), len(y[c])) for c in common) >= MIN_BOOTSTRAP_RUNS and ci.high > ci.low
        rows.append({"method": m, "p_better": ci.point, "p_better_lo": ci.low if enough else float("nan"),
                     "p_better_hi": ci.high if enough else float("nan"), "p_value": improvement_p_value(x, y)})
    out = pd.DataFrame(rows)
    out["p_holm"] = holm(out["p_value"]) if len(out) else []
    return out


def table6(runs: pd.DataFrame, *, episodes: pd.DataFrame | None = None) -> pd.DataFrame:
    """Table 6: every method pooled over the available cities (strata = cities), the
    stochastic-policy success (sensitivity) and P(proposed run > method run) with its interval and
    exact p (:func:`improvement_against`); ``episodes`` as in :func:`table5`."""
    methods = methods_in("table6")
    df = _order(aggregate(own_city_runs(runs, methods), ["method"]), methods)
    stoch = aggregate(own_city_runs(runs, methods, mode="stochastic"), ["method"], ["success_rate_pct"])
    df = df.merge(stoch[["method", "success_rate_pct", "n_runs"]].rename(
        columns={"success_rate_pct": "success_rate_pct_stochastic", "n_runs": "n_runs_stochastic"}),
        on="method", how="left")
    poi = improvement_against(own_city_runs(runs, methods), "proposed", list(df["method"]))
    df = df.merge(poi.rename(columns={"p_better": "p_proposed_better", "p_better_lo": "p_proposed_better_lo",
                                      "p_better_hi": "p_proposed_better_hi", "p_value": "p_proposed_better_p",
                                      "p_holm": "p_proposed_better_p_holm"}), on="method", how="left")
    df = _labels(df, "table6")
    df.attrs["header"] = f"{INTERVALS_HEADER}\n\n{P_BETTER_HEADER}"
    return df


def table7(runs: pd.DataFrame, reasons: dict[str, str], *, episodes: pd.DataFrame | None = None) -> pd.DataFrame:
    """Table 7: per city and method, SR (and CR, path length); ``episodes`` as in :func:`table5`."""
    methods = methods_in("table7")
    df = aggregate(own_city_runs(runs, methods), ["city", "method"])
    order = {m: i for i, m in enumerate(methods)}
    df = df.sort_values("method", key=lambda s: s.map(order), kind="stable")
    df = complete_cities(df, reasons, per={"method": list(methods)})
    return _labels(df, "table7")


STATUS_NOT_TRAINED = "not trained"
"""``status`` of a row whose runs the profile does not train (its ``reason`` says where they run)."""


def table8(runs: pd.DataFrame, *, episodes: pd.DataFrame | None = None, not_trained: str | None = None
           ) -> pd.DataFrame:
    """Table 8: the full model and its ablations, pooled over the available cities; ``episodes`` as
    in :func:`table5`. With ``not_trained`` (why, e.g. the profile's breadth), each method of the
    table without runs is a row with ``status`` :data:`STATUS_NOT_TRAINED` and that ``reason``."""
    methods = methods_in("table8")
    df = aggregate(own_city_runs(runs, methods), ["method"])
    if not_trained is not None:
        missing = [m for m in methods if m not in set(df["method"])]
        df = pd.concat([df.assign(status="ok", reason=""), pd.DataFrame(
            {"method": missing, "status": STATUS_NOT_TRAINED, "reason": not_trained})], ignore_index=True)
    return _labels(_order(df, methods), "table8")


def collapse_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per learned method: runs, runs that never learned and runs that collapsed (both on the common
    yardstick, :func:`~unav_core.study.analysis.results.yardstick_health`; never on the curriculum's training
    tasks), convergence as censored data (:func:`~unav_core.study.analysis.results.convergence_summary`), and
    the median final training success, wait and timeout fractions at the end of training (diagnosis)."""
    main = own_city_runs(runs, [m for m in methods_in("table6") + methods_in("table8") if get_method(m).learned])
    rows = []
    for m, g in main.groupby("method", sort=False):
        rows.append({"method": m, "label": method_label(m), "n_runs": len(g), **health_counts(g),
                     **convergence_summary(g),
                     "median_final_train_success_pct": 100 * float(g["final_train_success"].median()),
                     "median_wait_fraction_pct": 100 * float(g["wait_fraction"].median()),
                     "median_timeout_fraction_pct": 100 * float(g["timeout_fraction"].median())})
    return pd.DataFrame(rows)


def convergence_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Convergence as censored data (fraction converged, Kaplan-Meier median episodes, ``n_converged``
    of ``n_runs``) and held-out success per learned method and city."""
    learned = [m for m in dict.fromkeys(methods_in("table6") + methods_in("table8")) if get_method(m).learned]
    df = aggregate(own_city_runs(runs, learned), ["method", "city"], ("success_rate_pct",))
    return _labels(df, "table6")


def scenario_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Figure 2's data: success and collision rate per scenario type and Table-6 method, pooled over cities
    (one run's episodes of a scenario make that run's value for the scenario)."""
    methods = methods_in("table6")
    own = episodes[episodes["method"].isin(methods) & (episodes["eval_city"] == episodes["city"])
                   & (episodes["eval_set"] == "held_out") & (episodes["action_mode"] == "greedy")]
    runs = pd.concat([per_run(g).assign(scenario_key=k) for k, g in own.groupby("scenario_key", sort=False)],
                     ignore_index=True)
    df = aggregate(runs, ["scenario_key", "method"], ("success_rate_pct", "collision_rate_pct"))
    names = {s.key: s.name for s in SCENARIOS}
    df.insert(1, "scenario", df["scenario_key"].map(names))
    return _labels(df, "table6")


def generalization_table(runs: pd.DataFrame, reasons: dict[str, str], *, not_trained: str | None = None
                         ) -> pd.DataFrame:
    """Leave-one-city-out generalization of the proposed method, per held-out city.

    ``seen_success_rate_pct``: the runs trained on the city itself (IQM, CI); ``success_rate_pct``:
    the runs of ONE model trained on all other available cities, evaluated on this one;
    ``generalization_score`` = unseen ÷ seen (IQMs). With ``not_trained`` (why), a city with seen
    runs and no hold-out runs gets ``status`` :data:`STATUS_NOT_TRAINED` and that ``reason``.
    """
    prop = runs[(runs["method"] == "proposed") & (runs["action_mode"] == "greedy")]
    rows = []
    for city in sorted(set(prop["city"]) | set(prop["eval_city"])):
        seen, unseen = seen_city_runs(runs, city), unseen_city_runs(runs, city)
        if not len(seen):
            continue
        s = aggregate(seen, ["eval_city"], ("success_rate_pct", "collision_rate_pct")).iloc[0]
        row = {"city": city, "seen_success_rate_pct": s["success_rate_pct"],
               "seen_success_rate_pct_lo": s["success_rate_pct_lo"],
               "seen_success_rate_pct_hi": s["success_rate_pct_hi"], "n_runs_seen": s["n_runs"]}
        if len(unseen):
            u = aggregate(unseen, ["eval_city"], ("success_rate_pct", "collision_rate_pct"), strata="eval_city").iloc[0]
            row.update(trained_on=",".join(sorted(c for c in set(prop["eval_city"]) if c != city)),
                       success_rate_pct=u["success_rate_pct"], success_rate_pct_lo=u["success_rate_pct_lo"],
                       success_rate_pct_hi=u["success_rate_pct_hi"], collision_rate_pct=u["collision_rate_pct"],
                       n_runs=u["n_runs"], n_collapsed=u["n_collapsed"],
                       generalization_score=generalization_score(u["success_rate_pct"], s["success_rate_pct"]))
        elif not_trained is not None:
            row.update(status=STATUS_NOT_TRAINED, reason=not_trained)
        rows.append(row)
    df = pd.DataFrame(rows)
    if "status" in df:
        df = df.assign(status=df["status"].fillna("ok"), reason=df["reason"].fillna(""))
    return complete_cities(df, reasons)


def not_trained_reason(profile: Profile, field: str) -> str | None:
    """Why a table's runs are missing where ``profile.<field>`` is empty (no city trains them); None
    where the profile trains them (``None`` means every city with data)."""
    if getattr(profile, field) != ():
        return None
    return (f"not trained in the {profile.name!r} profile (`Profile.{field}`, register entry `quick_breadth`); "
            "`make reproduce PROFILE=paper` trains it")


def spatial_table(runs: pd.DataFrame, reasons: dict[str, str]) -> pd.DataFrame:
    """Spatial hold-out inside each city: success on held-out tasks in the training area (seen)
    and in the held-out area (unseen), IQM over runs with CIs, and the mean shortest-route length
    of each set's tasks (``_route_m``: the seen tasks are matched to the unseen ones)."""
    sp = runs[(runs["method"] == "proposed") & runs["eval_set"].isin(["seen_area", "unseen_area"])]
    if not len(sp):
        return complete_cities(pd.DataFrame(columns=["city"]), reasons)
    df = aggregate(sp, ["city", "eval_set"], ("success_rate_pct", "collision_rate_pct"))
    wide = df.pivot(index="city", columns="eval_set")
    route = sp.groupby(["city", "eval_set"])["route_m"].mean().unstack("eval_set").reindex(wide.index)
    out = pd.DataFrame({"city": wide.index})
    for part in ("seen_area", "unseen_area"):
        for col in ("success_rate_pct", "success_rate_pct_lo", "success_rate_pct_hi", "n_runs", "n_collapsed"):
            out[f"{part}_{col}"] = wide[(col, part)].to_numpy() if (col, part) in wide else np.nan
        out[f"{part}_route_m"] = route[part].to_numpy() if part in route else np.nan
    return complete_cities(out.reset_index(drop=True), reasons)


def transfer_matrix(runs: pd.DataFrame) -> pd.DataFrame:
    """Success rate (%, IQM over seeds) of the proposed method: rows = training city, columns = evaluation city."""
    prop = runs[(runs["method"] == "proposed") & (runs["eval_set"] == "held_out") & (runs["action_mode"] == "greedy")]
    m = prop.groupby(["city", "eval_city"])["success_rate_pct"].agg(lambda x: float(iqm(x.to_numpy())))
    return m.unstack("eval_city")


def budget_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Held-out success against training episodes per method (IQM or mean over seeds, CI, n), from the
    snapshots of the budget runs, with ``gain_pct``: the change from the previous budget. Health and
    convergence columns are left out: a snapshot's run records them for its full training only."""
    b = runs[runs["eval_set"] == "held_out"].dropna(subset=["budget_episodes"])
    df = aggregate(b, ["method", "budget_episodes"], ("success_rate_pct", "collision_rate_pct"))
    # a snapshot's runs carry their full run's training health: not this budget's, so left out
    df = df.drop(columns=["n_not_learned", "n_collapsed", "convergence_yardstick", *CONVERGENCE_COLUMNS])
    df = df.sort_values(["method", "budget_episodes"], kind="stable").reset_index(drop=True)
    df["gain_pct"] = df.groupby("method")["success_rate_pct"].diff()
    return _labels(df, "table6")


def plateau_statement(budget: pd.DataFrame, *, tolerance_pct: float = 2.0) -> dict[str, str]:
    """Per method, where its held-out success stops improving: the first budget after which no later
    budget adds more than ``tolerance_pct`` points (IQM), or that it still improves at the last one
    ("inconclusive whether still improving" where the last budget's 95 % interval overlaps the one
    before: a gain inside the noise); each budget named with its IQM, 95 % interval and number of
    runs (:func:`budget_table`'s columns)."""
    def success(r: pd.Series) -> str:
        return format_interval(r["success_rate_pct"], r["success_rate_pct_lo"], r["success_rate_pct_hi"],
                               int(r["n_runs"]), scale=1) + " % held-out success"

    out = {}
    for m, g in budget.groupby("method", sort=False):
        eps, sr = g["budget_episodes"].to_numpy(), g["success_rate_pct"].to_numpy()
        at = next((i for i in range(len(sr)) if np.all(sr[i + 1:] - sr[i] <= tolerance_pct)), len(sr) - 1)
        if at < len(sr) - 1:
            out[m] = f"plateaus by {int(eps[at]):,} episodes ({success(g.iloc[at])})"
        else:
            before = f", from {success(g.iloc[at - 1])} at {int(eps[at - 1]):,}" if at else ""
            inside_noise = at and g.iloc[at]["success_rate_pct_lo"] <= g.iloc[at - 1]["success_rate_pct_hi"]
            verdict = "inconclusive whether still improving" if inside_noise else "still improving"
            out[m] = (f"{verdict} at {int(eps[at]):,} episodes ({success(g.iloc[at])}{before}"
                      + ("; the two intervals overlap)" if inside_noise else ")"))
    return out


def performance_profiles(runs: pd.DataFrame, methods: Sequence[str], thresholds: np.ndarray) -> pd.DataFrame:
    """Fraction of runs whose held-out success exceeds each threshold, with a pointwise 95 % band: the
    stratified bootstrap's (from :data:`~unav_core.study.analysis.stats.MIN_BOOTSTRAP_RUNS` runs) widened to
    the Wilson interval of the fraction over the runs, so that it has width at every n (3 runs all
    above a threshold give [0.44, 1], not [1, 1])."""
    main = own_city_runs(runs, methods)
    rows = []
    for m, g in main.groupby("method", sort=False):
        band = performance_profile({c: x["success_rate_pct"].to_numpy() for c, x in g.groupby("city")}, thresholds)
        for t, p, lo, hi in zip(band.thresholds, band.point, band.low, band.high):
            w_lo, w_hi = wilson_bounds(float(p), band.n)
            lo, hi = (min(lo, w_lo), max(hi, w_hi)) if band.n >= MIN_BOOTSTRAP_RUNS else (w_lo, w_hi)
            rows.append({"method": m, "label": method_label(m), "threshold_pct": t, "fraction": p, "lo": lo,
                         "hi": hi, "n_runs": band.n})
    return pd.DataFrame(rows)


def headline(table6_df: pd.DataFrame) -> str:
    """One line per method: success and collision rate (IQM over runs) with the CI and n."""
    lines = []
    for _, r in table6_df.iterrows():
        lines.append(f"{r['label']:32s} success {r['success_rate_pct']:5.1f}% "
                     f"[{r['success_rate_pct_lo']:.1f}, {r['success_rate_pct_hi']:.1f}] (n={int(r['n_runs'])})  "
                     f"collision {r['collision_rate_pct']:5.1f}%")
    return "\n".join(lines)
