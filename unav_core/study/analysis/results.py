"""From the study's evaluation episodes to runs, and from runs to aggregates (IQM, CIs, counts).

The paper's tables are built from these in :mod:`unav_core.report.tables.study_tables`.

Statistics (Agarwal et al. 2021; issue 33)
------------------------------------------
The unit of every interval is a *run* — one (method, training city, seed) — never an episode:
:func:`per_run` reduces a run's evaluation episodes to its metrics (one row per run in the
long ``runs.csv``), and :func:`aggregate` reports, per group, every metric's
:func:`cell_interval`: one rule for every table, so a cell (method, city, budget, metric) has one
interval wherever it is shown. The point is the interquartile mean (IQM) from 4 runs and the
plain mean below (``estimator``); the interval is none below 2 runs, Student's t over run means
below 4, the percentile bootstrap over runs (resampled within city) from 4; rates are widened to
the Wilson interval over the tasks the runs drove, so no rate interval has zero width.

Run labels are decided on the common held-out yardstick (``evaluations.csv``; the row at 0
episodes is the untrained policy on the same tasks), never on a curriculum's training tasks:
:func:`yardstick_health` calls a run "not learned" when its best yardstick success never rises
above the untrained policy's Wilson interval and "collapsed" when it learned and then fell more
than :data:`COLLAPSE_DROP` below its own best; the training-task flag ``collapsed`` of
:mod:`unav_core.study.runs.health` is kept in ``runs.csv`` for diagnosis only. Convergence is
censored data (:func:`convergence_summary`): the fraction of runs that reached the criterion
within the episodes they trained, and the Kaplan-Meier median episodes to it, runs that never
reached it censored at their budget; a group with a run that has no common evaluations reports
"no common evaluation" and no convergence, never a training-task value.

Every per-city table lists all six cities; those without data are "no data" rows with the
reason. The column names follow :mod:`unav_core.report.check`'s schema.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..estimate.training import estimate_training
from ..grid.runner import grid_workers, load_results, run_grid
from ..registry.spec import RunSpec
from ..runs.evaluate import episode_metrics
from ..runs.health import EVALUATION_COLUMNS, check_evaluations, common_convergence
from ..runs.kinds import generalization_specs, run_spec, study_specs, train_dir, with_aliases
from ..runs.worlds import Study, get_study
from .stats import (
    MIN_BOOTSTRAP_RUNS,
    MIN_INTERVAL_RUNS,
    kaplan_meier_median,
    point_label,
    proportion_ci,
    strata_label,
    stratified_bootstrap_ci,
    t_interval,
    wilson_bounds,
)

METRICS = ("success_rate_pct", "collision_rate_pct", "path_length_m", "path_ratio")
RUN_KEYS = ("method", "city", "seed", "eval_city", "eval_set", "action_mode")
"""What identifies one run's evaluation (a run evaluated on several cities or modes has one row each)."""
HEALTH = ("convergence_episodes", "converged", "final_train_success", "wait_fraction", "timeout_fraction",
          "collapsed", "train_episodes", "train_budget_episodes", "budget_episodes")
TRAIN_TASK_HEALTH = {"convergence_episodes": "train_convergence_episodes", "converged": "train_converged"}
"""Training-task convergence (each method on its own training distribution): renamed by :func:`per_run`
so that no table mistakes it for the common yardstick."""
EVALUATIONS_FILE = "evaluations.csv"
"""A learned run's periodic greedy evaluations, in its training folder
(:func:`unav_core.study.runs.kinds.train_dir`)."""
COMMON_YARDSTICK = "common held-out evaluation"
NO_COMMON_EVALUATION = "no common evaluation"


@dataclass
class StudyResults:
    """A study's evaluation episodes and their per-run reduction (:func:`per_run`)."""

    study: Study
    episodes: pd.DataFrame
    runs: pd.DataFrame
    evaluations: pd.DataFrame
    """The learned runs' ``evaluations.csv`` rows (``method``, ``city``, ``seed`` added; :func:`evaluation_logs`)."""

    @property
    def reasons(self) -> dict[str, str]:
        """City key → why it has no data."""
        return self.study.no_data


def study_results(profile: str, *, workers: int | None = None, executor: str = "local", address: str | None = None,
                  overrides: Mapping[str, Any] | None = None, progress: bool = True) -> StudyResults:
    """Run the missing runs of ``profile``'s study (main grid and generalization runs) and load them all.

    Raises
    ------
    unav_core.study.grid.runner.GridError
        If a run failed (its error is recorded and printed; the next call retries it).
    """
    study = get_study(profile)
    study.prepare()
    specs = study_specs(study, overrides=overrides) + generalization_specs(study, overrides=overrides)
    workers = grid_workers(study.profile, workers, executor)
    if profile == "paper":
        print("measured estimate of the paper profile's training (finished runs are skipped):\n"
              + estimate_training(specs, workers=workers or study.profile.workers, progress=progress).summary())
    run_grid(specs, run_spec, workers=workers, progress=progress, executor=executor, address=address)
    episodes = with_aliases(load_results(specs))
    evaluations = evaluation_logs(specs)
    return StudyResults(study, episodes, with_common_convergence(per_run(episodes), evaluations), evaluations)


def evaluation_logs(specs: Sequence[RunSpec]) -> pd.DataFrame:
    """The ``evaluations.csv`` of every finished ``train_eval`` run of ``specs`` (``method``, ``city``,
    ``seed`` added, aliases repeated under their own names); runs without one are left out.

    Raises
    ------
    ValueError
        If a file lacks a column or holds a rate outside [0, 1].
    """
    frames = []
    for spec in (s for s in specs if s.kind == "train_eval"):
        path = train_dir(spec) / EVALUATIONS_FILE
        if path.is_file():
            ev = check_evaluations(pd.read_csv(path), str(path))
            frames.append(ev.assign(method=spec.method, city=spec.city, seed=spec.seed))
    if not frames:
        return pd.DataFrame(columns=["method", "city", "seed", *EVALUATION_COLUMNS])
    return with_aliases(pd.concat(frames, ignore_index=True))


def with_common_convergence(runs: pd.DataFrame, evaluations: pd.DataFrame) -> pd.DataFrame:
    """``runs`` with ``convergence_episodes`` and ``converged`` read off each learned run's common
    evaluations (:func:`~unav_core.study.runs.health.common_convergence`), its :func:`yardstick_health`
    columns (``health``: not learned, collapsed or learned) and ``convergence_yardstick`` saying
    whether it had them (:data:`COMMON_YARDSTICK`) or not (:data:`NO_COMMON_EVALUATION`: all left
    empty). Only the rows of the main training runs (``eval_set`` ``held_out``, on any city) are
    matched: the leave-one-city-out and spatial hold-out rows share a method, city and seed with a
    main run but come from trainings of their own. Planners' rows stay empty.
    """
    out = runs.copy()
    groups = dict(list(evaluations.groupby(["method", "city", "seed"])))
    by_run = {key: common_convergence(g) for key, g in groups.items()}
    health = {key: yardstick_health(g) for key, g in groups.items()}
    learned = out["collapsed"].notna() if "collapsed" in out else pd.Series(False, index=out.index)
    main = (out["eval_set"] == "held_out").to_numpy() if "eval_set" in out else np.ones(len(out), dtype=bool)
    keys = list(zip(out["method"], out["city"], out["seed"]))
    has = np.array([k in by_run for k in keys], dtype=bool) & learned.to_numpy() & main
    conv = np.array([by_run.get(k, np.nan) for k in keys], dtype=float)
    out["convergence_episodes"] = np.where(has, conv, np.nan)
    out["converged"] = pd.array([bool(np.isfinite(c)) if h else pd.NA for c, h in zip(conv, has)], dtype="boolean")
    out["convergence_yardstick"] = np.where(has, COMMON_YARDSTICK, np.where(learned, NO_COMMON_EVALUATION, ""))
    empty = yardstick_health(evaluations.iloc[:0]) | {"health": ""}
    labels = pd.DataFrame([health[k] if h else empty for k, h in zip(keys, has)], index=out.index,
                          columns=list(empty))
    return pd.concat([out.drop(columns=[c for c in labels if c in out]), labels], axis=1)


def per_run(episodes: pd.DataFrame) -> pd.DataFrame:
    """One row per run and evaluation (:data:`RUN_KEYS`): its metrics and training health (its
    training-task convergence as ``train_convergence_episodes`` / ``train_converged``; the tables'
    convergence comes from :func:`with_common_convergence`)."""
    keys = [k for k in RUN_KEYS if k in episodes] + (["budget_episodes"] if "budget_episodes" in episodes else [])
    rows = []
    for key, grp in episodes.groupby(keys, sort=False, dropna=False):
        row = dict(zip(keys, key))
        row.update(episode_metrics(grp))
        for h in HEALTH:  # constant within a run
            if h in grp and h not in row:
                row[TRAIN_TASK_HEALTH.get(h, h)] = grp[h].iloc[0]
        rows.append(row)
    return pd.DataFrame(rows)


TASK_OUTCOMES = ("success_rate_pct", "collision_rate_pct")
"""Metrics that are a run's mean per-task outcome (×100): their interval also covers the sampling of
the tasks (the Wilson interval of the cell's rate over one run's tasks, :func:`cell_interval`)."""
MAY_DROP = ("path_length_m", "path_ratio", "travel_time_s")
"""Metrics a run may lack (no successful episode): each gets its own ``n_<metric>``."""
TOO_FEW_RUNS = "too few runs"


@dataclass(frozen=True)
class CellInterval:
    """The one estimate of a table cell (method, city, budget, metric) every table reuses.

    ``point`` is the IQM from :data:`~unav_core.study.analysis.stats.MIN_IQM_RUNS` runs on and the plain
    mean below (``estimator`` says which); ``covers`` says what the interval covers, with its n.
    """

    point: float
    low: float
    high: float
    n: int
    estimator: str
    covers: str


def cell_interval(scores_by_stratum: Mapping[str, np.ndarray], *, tasks: int | None = None,
                  confidence: float = 0.95, seed: int = 0) -> CellInterval:
    """Estimate and 95 % interval of one cell from its runs' scores, by one rule for every table.

    * fewer than :data:`~unav_core.study.analysis.stats.MIN_INTERVAL_RUNS` runs: no interval
      (:data:`TOO_FEW_RUNS`);
    * fewer than :data:`~unav_core.study.analysis.stats.MIN_BOOTSTRAP_RUNS` runs, or one run in some
      stratum: Student's t over the run means (:func:`~unav_core.study.analysis.stats.t_interval`), which
      does not collapse at n = 3 as a percentile bootstrap does;
    * otherwise the percentile bootstrap of the IQM over runs, resampled within each stratum
      ("city-stratified" only over more than one city);
    * with ``tasks`` (a rate in %, each run driving the same ``tasks`` tasks) the interval is
      widened to contain the Wilson interval of the cell's rate over ``tasks`` trials: the
      sampling of the tasks, shared by all runs, which no spread over runs shows (a cell whose
      runs all score 0 % is then [0, 0.6] at 600 tasks, not [0, 0]); clipped to [0, 100].
    """
    strata = {k: np.asarray(v, dtype=float) for k, v in scores_by_stratum.items()}
    pooled = np.concatenate(list(strata.values()))
    n = int(pooled.size)
    if n < MIN_INTERVAL_RUNS:
        return CellInterval(float(pooled.mean()), float("nan"), float("nan"), n, point_label(n),
                            f"{TOO_FEW_RUNS} (n={n} < {MIN_INTERVAL_RUNS})")
    if n < MIN_BOOTSTRAP_RUNS or min(v.size for v in strata.values()) < 2:
        ci = t_interval(pooled, confidence)
        covers = f"Student t over {n} run means (runs only)"
    else:
        ci = stratified_bootstrap_ci(strata, n_boot=2000, confidence=confidence, seed=seed)
        covers = f"{strata_label(len(strata))} percentile bootstrap over {n} runs"
    low, high = ci.low, ci.high
    if tasks is not None:
        w_lo, w_hi = wilson_bounds(min(max(ci.point / 100.0, 0.0), 1.0), tasks, confidence)
        low, high = max(0.0, min(low, 100 * w_lo)), min(100.0, max(high, 100 * w_hi))
        covers += f", widened to the Wilson interval over the {tasks} tasks every run drove"
    return CellInterval(float(ci.point), float(low), float(high), n, point_label(n), covers)


def _tasks_per_run(grp: pd.DataFrame) -> int | None:
    """The fewest evaluation episodes of a run of ``grp`` (each task driven once), None if unknown."""
    if "episodes" not in grp or not grp["episodes"].notna().all():
        return None
    return int(grp["episodes"].min())


def aggregate(runs: pd.DataFrame, by: Sequence[str], metrics: Sequence[str] = METRICS, *,
              strata: str = "city") -> pd.DataFrame:
    """Per group ``by``, every metric's :func:`cell_interval` (one rule, so a cell has one interval in every table).

    Per metric: ``<metric>`` (the point), ``<metric>_lo``, ``<metric>_hi`` (blank with too few
    runs) and, for the metrics of :data:`MAY_DROP`, ``n_<metric>`` (the runs that have a value);
    per group ``n_runs``, ``estimator`` ("IQM" or "mean"), ``ci_covers`` (what the success
    interval covers, with its n), :func:`health_counts` and :func:`convergence_summary`
    (learned methods; NaN for planners).
    """
    rows = []
    for key, grp in runs.groupby(list(by), sort=False, dropna=False):
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        row["n_runs"] = len(grp)
        row["estimator"] = point_label(len(grp))
        covers = ""
        for m in metrics:
            ok = grp[np.isfinite(grp[m].to_numpy(dtype=float))]
            if m in MAY_DROP:
                row[f"n_{m}"] = len(ok)
            if not len(ok):
                row[m] = row[f"{m}_lo"] = row[f"{m}_hi"] = float("nan")
                continue
            ci = cell_interval({s: g[m].to_numpy(dtype=float) for s, g in ok.groupby(strata)},
                               tasks=_tasks_per_run(ok) if m in TASK_OUTCOMES else None)
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = ci.point, ci.low, ci.high
            covers = covers or ci.covers
        row["ci_covers"] = covers
        learned = "collapsed" in grp and grp["collapsed"].notna().all()
        row.update(health_counts(grp) if learned else {"n_not_learned": float("nan"),
                                                       "n_collapsed": float("nan")})
        row.update(convergence_summary(grp) if learned else dict.fromkeys(CONVERGENCE_COLUMNS, float("nan"))
                   | {"convergence_yardstick": ""})
        rows.append(row)
    return pd.DataFrame(rows)


CONVERGENCE_COLUMNS = ("n_converged", "fraction_converged_pct", "fraction_converged_pct_lo",
                       "fraction_converged_pct_hi", "convergence_episodes", "convergence_episodes_lo",
                       "convergence_episodes_hi", "convergence_budget_episodes")
"""What :func:`convergence_summary` reports (besides ``convergence_yardstick``)."""


def run_budgets(grp: pd.DataFrame) -> np.ndarray:
    """Each run's training budget (``train_budget_episodes``, else the episodes it trained): where a
    run that did not reach the convergence criterion within it is censored."""
    for column in ("train_budget_episodes", "train_episodes"):
        if column in grp and grp[column].notna().all():
            return grp[column].to_numpy(dtype=float)
    return np.full(len(grp), np.nan)


def convergence_summary(grp: pd.DataFrame) -> dict[str, Any]:
    """Convergence of a group of learned runs as censored data (runs that do not reach the criterion
    on the common yardstick within their budget are censored at it, :func:`run_budgets`).

    ``n_converged``; ``fraction_converged_pct`` with its Wilson interval over the runs;
    ``convergence_episodes``: the Kaplan-Meier median episodes to the criterion with its interval
    (:func:`~unav_core.study.analysis.stats.kaplan_meier_median`; ``inf``: beyond the budget, fewer than
    half the runs converged, and then the interval's low end is the budget: the median is known to
    lie above it, no more); ``convergence_budget_episodes``: the most episodes a run trained;
    ``convergence_yardstick``. All empty, saying so, unless every run has its common evaluations
    and a known budget.
    """
    common = "convergence_yardstick" in grp and (grp["convergence_yardstick"] == COMMON_YARDSTICK).all()
    budgets = run_budgets(grp)
    if not common or not len(grp) or not np.isfinite(budgets).all():
        return dict.fromkeys(CONVERGENCE_COLUMNS, float("nan")) | {"convergence_yardstick": NO_COMMON_EVALUATION}
    conv = grp["convergence_episodes"].to_numpy(dtype=float)
    reached = np.isfinite(conv) & (conv <= budgets)  # within the budget (a run may train a few episodes past it)
    frac = proportion_ci(int(reached.sum()), len(grp))
    km = kaplan_meier_median(np.where(reached, conv, budgets), reached, budgets)
    low = km.low if np.isfinite(km.low) else float(budgets.max())  # beyond the budget: at least the budget
    return {"n_converged": int(reached.sum()), "fraction_converged_pct": 100 * frac.point,
            "fraction_converged_pct_lo": 100 * frac.low, "fraction_converged_pct_hi": 100 * frac.high,
            "convergence_episodes": km.point, "convergence_episodes_lo": low, "convergence_episodes_hi": km.high,
            "convergence_budget_episodes": float(budgets.max()), "convergence_yardstick": COMMON_YARDSTICK}


NOT_LEARNED, COLLAPSED, LEARNED = "not learned", "collapsed", "learned"
NO_UNTRAINED = "no untrained evaluation"
COLLAPSE_DROP = 0.2
"""Fall of a run's final yardstick success below its own best (a fraction: 20 points) beyond which
it counts as collapsed; measured on the yardstick, never on the curriculum's training tasks."""
UNTRAINED_CONFIDENCE = 0.95
"""Coverage of the Wilson interval of the untrained policy's yardstick success."""


def yardstick_health(evaluations: pd.DataFrame) -> dict[str, Any]:
    """One run's label from its yardstick evaluations (``evaluations.csv``; the row at 0 episodes is
    the untrained policy on the same tasks).

    * :data:`NOT_LEARNED`: its best yardstick success after training began is not above the upper
      end of the :data:`UNTRAINED_CONFIDENCE` Wilson interval of the untrained policy's success
      (over ``n_tasks`` tasks): it never did better than the untrained policy;
    * :data:`COLLAPSED`: it learned, and its final yardstick success lies more than
      :data:`COLLAPSE_DROP` below its own best;
    * :data:`LEARNED` otherwise; :data:`NO_UNTRAINED` without an evaluation at 0 episodes and one after.

    Returns
    -------
    dict
        ``health``, ``untrained_success``, ``untrained_success_hi``, ``best_yardstick_success`` and
        ``final_yardstick_success`` (fractions; NaN where unknown).
    """
    ev = evaluations.sort_values("episodes", kind="stable")
    start, trained = ev[ev["episodes"] == 0], ev[ev["episodes"] > 0]
    if start.empty or trained.empty:
        return {"health": NO_UNTRAINED, "untrained_success": float("nan"), "untrained_success_hi": float("nan"),
                "best_yardstick_success": float("nan"), "final_yardstick_success": float("nan")}
    untrained = float(start["success_rate"].iloc[0])
    _, upper = wilson_bounds(untrained, float(start["n_tasks"].iloc[0]), UNTRAINED_CONFIDENCE)
    best, final = float(trained["success_rate"].max()), float(trained["success_rate"].iloc[-1])
    label = NOT_LEARNED if best <= upper + 1e-12 else COLLAPSED if best - final > COLLAPSE_DROP + 1e-12 else LEARNED
    return {"health": label, "untrained_success": untrained, "untrained_success_hi": upper,
            "best_yardstick_success": best, "final_yardstick_success": final}


def health_counts(grp: pd.DataFrame) -> dict[str, float]:
    """``n_not_learned`` and ``n_collapsed`` of a group of learned runs (:func:`yardstick_health`);
    NaN unless every run has the label (a run without its yardstick evaluations has none)."""
    known = "health" in grp and grp["health"].isin([NOT_LEARNED, COLLAPSED, LEARNED]).all()
    if not known or not len(grp):
        return {"n_not_learned": float("nan"), "n_collapsed": float("nan")}
    return {"n_not_learned": int((grp["health"] == NOT_LEARNED).sum()),
            "n_collapsed": int((grp["health"] == COLLAPSED).sum())}


def own_city_runs(runs: pd.DataFrame, methods: Sequence[str], *, mode: str = "greedy") -> pd.DataFrame:
    """Runs of ``methods`` evaluated on their own training city's held-out tasks, in ``mode``."""
    sel = runs[runs["method"].isin(methods) & (runs["eval_city"] == runs["city"])
               & (runs["eval_set"] == "held_out") & (runs["action_mode"] == mode)]
    return sel


def seen_city_runs(runs: pd.DataFrame, city: str) -> pd.DataFrame:
    """Greedy runs of the proposed method trained on ``city`` and evaluated on its held-out tasks."""
    return own_city_runs(runs[runs["city"] == city], ["proposed"])


def unseen_city_runs(runs: pd.DataFrame, city: str) -> pd.DataFrame:
    """Greedy runs of the leave-one-city-out model that never saw ``city``, evaluated on it."""
    return runs[(runs["method"] == "proposed") & (runs["action_mode"] == "greedy") & (runs["eval_city"] == city)
                & (runs["eval_set"] == "unseen_city")]
