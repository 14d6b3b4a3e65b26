"""From the study's evaluation episodes to runs, and from runs to aggregates (IQM, CIs, counts).

The paper's tables are built from these in :mod:`unav_core.report.tables.study_tables`.

Statistics (Agarwal et al. 2021)
--------------------------------
The unit of every interval is a *run* — one (method, training city, seed) — never an episode:
:func:`per_run` reduces a run's evaluation episodes to its metrics (one row per run in the
long ``runs.csv``), and :func:`aggregate` reports, per group, the interquartile mean (IQM)
over runs with a stratified-bootstrap 95 % CI (runs resampled within each city,
:mod:`unav_core.study.stats`), with ``n_runs``, ``n_collapsed`` (training collapses,
:mod:`unav_core.study.run_health`) and ``n_converged`` beside it. Collapsed runs are counted
and kept. Convergence episodes are the IQM over the runs that converged, shown with
``n_converged`` of ``n_runs``, all read off the runs' periodic greedy evaluations on one fixed
held-out task set (``evaluations.csv``; :func:`with_common_convergence`,
:func:`unav_core.study.run_health.common_convergence`): a group with a run that has no such
evaluations reports "no common evaluation" and no convergence, never a training-task value.

Every per-city table lists all six cities; those without data are "no data" rows with the
reason. The column names follow :mod:`unav_core.report.check`'s schema.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from .estimate import estimate_training
from .evaluate import episode_metrics
from .grid import RunSpec, grid_workers, load_results, run_grid
from .run_health import EVALUATION_COLUMNS, check_evaluations, common_convergence
from .runs import generalization_specs, run_spec, study_specs, train_dir, with_aliases
from .stats import iqm, stratified_bootstrap_ci, two_level_bootstrap_ci
from .worlds import Study, get_study

METRICS = ("success_rate_pct", "collision_rate_pct", "path_length_m", "path_ratio")
RUN_KEYS = ("method", "city", "seed", "eval_city", "eval_set", "action_mode")
"""What identifies one run's evaluation (a run evaluated on several cities or modes has one row each)."""
HEALTH = ("convergence_episodes", "converged", "final_train_success", "wait_fraction", "timeout_fraction",
          "collapsed", "train_episodes", "train_budget_episodes", "budget_episodes")
TRAIN_TASK_HEALTH = {"convergence_episodes": "train_convergence_episodes", "converged": "train_converged"}
"""Training-task convergence (each method on its own training distribution): renamed by :func:`per_run`
so that no table mistakes it for the common yardstick."""
EVALUATIONS_FILE = "evaluations.csv"
"""A learned run's periodic greedy evaluations, in its training folder (:func:`unav_core.study.runs.train_dir`)."""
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
    unav_core.study.grid.GridError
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
    evaluations (:func:`~unav_core.study.run_health.common_convergence`) and ``convergence_yardstick``
    saying whether it had them (:data:`COMMON_YARDSTICK`) or not (:data:`NO_COMMON_EVALUATION`:
    both left empty). Only the rows of the main training runs (``eval_set`` ``held_out``, on any
    city) are matched: the leave-one-city-out and spatial hold-out rows share a method, city and
    seed with a main run but come from trainings of their own. Planners' rows stay empty.
    """
    out = runs.copy()
    by_run = {key: common_convergence(g) for key, g in evaluations.groupby(["method", "city", "seed"])}
    learned = out["collapsed"].notna() if "collapsed" in out else pd.Series(False, index=out.index)
    main = (out["eval_set"] == "held_out").to_numpy() if "eval_set" in out else np.ones(len(out), dtype=bool)
    keys = list(zip(out["method"], out["city"], out["seed"]))
    has = np.array([k in by_run for k in keys], dtype=bool) & learned.to_numpy() & main
    conv = np.array([by_run.get(k, np.nan) for k in keys], dtype=float)
    out["convergence_episodes"] = np.where(has, conv, np.nan)
    out["converged"] = pd.array([bool(np.isfinite(c)) if h else pd.NA for c, h in zip(conv, has)], dtype="boolean")
    out["convergence_yardstick"] = np.where(has, COMMON_YARDSTICK, np.where(learned, NO_COMMON_EVALUATION, ""))
    return out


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


TASK_OUTCOMES = {"success_rate_pct": "success", "collision_rate_pct": "collision"}
"""Metrics that are a run's mean per-task outcome (×100), and the episode column of that outcome:
their intervals can resample the tasks too (:func:`unav_core.study.stats.two_level_bootstrap_ci`)."""
MAY_DROP = ("path_length_m", "path_ratio", "travel_time_s")
"""Metrics a run may lack (no successful episode): each gets its own ``n_<metric>``."""
COVERS_RUNS_AND_TASKS = "runs within city and tasks (two-level bootstrap)"
COVERS_RUNS = "runs within city only (excludes task sampling: every run of a city drives the same tasks)"
COVERS_NOTHING = "none: one run per city, so resampling cannot show spread"


def aggregate(runs: pd.DataFrame, by: Sequence[str], metrics: Sequence[str] = METRICS, *,
              strata: str = "city", episodes: pd.DataFrame | None = None) -> pd.DataFrame:
    """IQM over runs with stratified-bootstrap 95 % CIs per group ``by``.

    Per metric: ``<metric>`` (IQM), ``<metric>_lo``, ``<metric>_hi`` (and ``n_<metric>`` for the
    metrics of :data:`MAY_DROP`: the runs that have a value); per group ``n_runs``,
    ``n_collapsed`` and ``n_converged`` (learned methods; NaN for planners),
    ``convergence_episodes`` (IQM over converged runs, NaN if none converged) and ``ci_covers``:
    what the success and collision intervals resample. With ``episodes`` (the runs' evaluation
    episodes, with ``task_index``) those intervals are two-level (runs, then tasks); without, they
    resample runs only. A group with one run per stratum gets no interval (blank bounds).
    """
    rows = []
    for key, grp in runs.groupby(list(by), sort=False, dropna=False):
        row = dict(zip(by, key if isinstance(key, tuple) else (key,)))
        row["n_runs"] = len(grp)
        single = int(grp.groupby(strata).size().max()) == 1
        covers = COVERS_NOTHING if single else COVERS_RUNS
        for m in metrics:
            ok = grp[np.isfinite(grp[m].to_numpy(dtype=float))]
            if m in MAY_DROP:
                row[f"n_{m}"] = len(ok)
            if not len(ok):
                row[m] = row[f"{m}_lo"] = row[f"{m}_hi"] = float("nan")
                continue
            tasks = task_outcomes(ok, episodes, m, strata) if m in TASK_OUTCOMES and not single else None
            if tasks is not None:
                ci = two_level_bootstrap_ci(tasks)
                covers = COVERS_RUNS_AND_TASKS
            else:
                ci = stratified_bootstrap_ci({s: g[m].to_numpy(dtype=float) for s, g in ok.groupby(strata)})
            row[m], row[f"{m}_lo"], row[f"{m}_hi"] = ci.point, ci.low, ci.high
            if int(ok.groupby(strata).size().max()) == 1:
                row[f"{m}_lo"] = row[f"{m}_hi"] = float("nan")
        row["ci_covers"] = covers
        learned = "collapsed" in grp and grp["collapsed"].notna().all()
        row["n_collapsed"] = int(grp["collapsed"].astype(bool).sum()) if learned else float("nan")
        row.update(convergence_summary(grp) if learned else {"n_converged": float("nan"),
                                                      "convergence_episodes": float("nan"),
                                                      "convergence_yardstick": ""})
        rows.append(row)
    return pd.DataFrame(rows)


def convergence_summary(grp: pd.DataFrame) -> dict[str, Any]:
    """``n_converged``, ``convergence_episodes`` (IQM over converged runs) and ``convergence_yardstick``
    of a group of learned runs: empty, saying so, unless every run has its common evaluations."""
    common = "convergence_yardstick" in grp and (grp["convergence_yardstick"] == COMMON_YARDSTICK).all()
    if not common:
        return {"n_converged": float("nan"), "convergence_episodes": float("nan"),
                "convergence_yardstick": NO_COMMON_EVALUATION}
    conv = grp["convergence_episodes"].to_numpy(dtype=float)
    conv = conv[np.isfinite(conv)]
    return {"n_converged": len(conv), "convergence_episodes": float(iqm(conv)) if len(conv) else float("nan"),
            "convergence_yardstick": COMMON_YARDSTICK}


def task_outcomes(runs: pd.DataFrame, episodes: pd.DataFrame | None, metric: str, strata: str = "city"
                  ) -> dict[str, np.ndarray] | None:
    """Stratum -> ``(n_runs, n_tasks)`` per-task outcomes (×100) of ``runs``'s evaluation episodes.

    None when there are no episodes, they lack ``task_index``, or the runs of a stratum did not
    all drive the same tasks once each (then only runs can be resampled).
    """
    if episodes is None or "task_index" not in episodes:
        return None
    keys = [k for k in RUN_KEYS if k in runs and k in episodes]
    mine = episodes.merge(runs[keys].drop_duplicates(), on=keys)
    out = {}
    for stratum, grp in mine.groupby(strata, sort=False):
        if grp.duplicated([*keys, "task_index"]).any():
            return None
        wide = grp.pivot_table(index=keys, columns="task_index", values=TASK_OUTCOMES[metric], aggfunc="mean")
        if wide.isna().to_numpy().any():
            return None
        out[stratum] = 100.0 * wide.to_numpy(dtype=float)
    n_runs = sum(len(m) for m in out.values())
    return out if n_runs == len(runs) else None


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
