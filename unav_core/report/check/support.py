"""Table cells recomputed from bootstrap resamples of the runs: the evidence behind every claim's support.

A cell of a generated table (e.g. Table 6's success rate of ``proposed``) is an IQM (or, below 4
runs, a mean) over runs; :class:`RunResamples` redraws it :data:`~.verdicts.SUPPORT_RESAMPLES`
times by the same rule as the cell's interval (:func:`unav_core.study.analysis.results.cell_interval`: the
runs drawn with replacement within each city from 4 runs, the mean's Student t distribution below,
rates redrawn over their tasks), so that claim support and value verdicts resample alike. The runs
of a cell are selected exactly as the table builders of :mod:`unav_core.study.analysis.results` select them.
Each cell is resampled with its own seed (from :data:`~.verdicts.SUPPORT_SEED` and the cell's
name), so the resamples of one cell do not depend on which other cells a claim names; cells of
different methods or cities are independent.
"""

from __future__ import annotations

import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from ...study.analysis.results import TASK_OUTCOMES, own_city_runs, seen_city_runs, unseen_city_runs
from ...study.analysis.stats import (
    MIN_BOOTSTRAP_RUNS,
    MIN_INTERVAL_RUNS,
    bootstrap_distribution,
    iqm,
    iqm_of_finite,
    t_draws,
    task_draws,
)
from .inputs import CheckInputError
from .verdicts import SUPPORT_RESAMPLES, SUPPORT_SEED

RUNS_FILE = "runs.csv"
"""The per-run table (one row per run and evaluation) the support is computed from."""
RUN_COLUMNS = ("method", "city", "seed", "eval_city", "eval_set", "action_mode", "success_rate_pct")
"""Columns ``runs.csv`` must have."""


class RunResamples:
    """Resampled table cells from ``runs.csv`` (None: no runs, every support is unknown).

    Parameters
    ----------
    runs
        The per-run table of :func:`unav_core.study.analysis.results.per_run`, or None.
    n_boot
        Resamples per cell.
    seed
        Base seed of the resampling.
    """

    def __init__(self, runs: pd.DataFrame | None, *, n_boot: int = SUPPORT_RESAMPLES, seed: int = SUPPORT_SEED):
        self.runs, self.n_boot, self.seed = runs, n_boot, seed
        self._cache: dict[str, np.ndarray | None] = {}

    def cell(self, table: str, where: Mapping[str, str], metric: str) -> np.ndarray | None:
        """``(n_boot,)`` values of the cell ``metric`` at row ``where`` of ``table``, or None when
        the runs cannot give it (no runs, a table not built from runs, no run for the row, or
        fewer than two runs). The resamples follow the rule of the cell's interval: the city-stratified
        bootstrap of the IQM from 4 runs (with at least 2 per city), draws of the mean from its
        Student t distribution below, and for success and collision rates each draw redrawn over
        the tasks the runs drove (binomial), as the interval is widened to cover them."""
        name = f"{table}|{'|'.join(f'{k}={v}' for k, v in sorted(where.items()))}|{metric}"
        if name not in self._cache:
            self._cache[name] = None if self.runs is None else self._compute(table, dict(where), metric, name)
        return self._cache[name]

    def _rng(self, name: str) -> np.random.Generator:
        return np.random.default_rng([self.seed, zlib.crc32(name.encode("utf-8"))])

    def _resample(self, runs: pd.DataFrame, metric: str, strata: str, rng: np.random.Generator) -> np.ndarray | None:
        """The cell's resamples by the rule of its interval
        (:func:`~unav_core.study.analysis.results.cell_interval`)."""
        if not len(runs) or metric not in runs:
            return None
        values = runs[metric].to_numpy(dtype=float)
        finite = np.isfinite(values)
        by = {s: values[(runs[strata] == s).to_numpy()] for s in dict.fromkeys(runs[strata])}
        if not finite.all():  # convergence episodes: the IQM over the runs that converged
            if max(v.size for v in by.values()) == 1:
                return None
            return bootstrap_distribution(by, iqm_of_finite, n_boot=self.n_boot, rng=rng, allow_nan=True)
        if values.size < MIN_INTERVAL_RUNS:
            return None
        if values.size < MIN_BOOTSTRAP_RUNS or min(v.size for v in by.values()) < 2:
            boot = t_draws(values, n_boot=self.n_boot, rng=rng)
        else:
            boot = bootstrap_distribution(by, iqm, n_boot=self.n_boot, rng=rng)
        if metric in TASK_OUTCOMES:  # a rate: within [0, 100], and redrawn over its tasks where known
            boot = np.clip(boot, 0.0, 100.0)
            if "episodes" in runs and runs["episodes"].notna().all():
                boot = task_draws(boot, int(runs["episodes"].min()), rng)
        return boot

    def cell_runs(self, table: str, where: Mapping[str, str]) -> pd.DataFrame | None:
        """The runs behind the cell at row ``where`` of ``table`` (selected as the table builders
        select them), or None for a table that is not one cell's runs or without runs."""
        runs = self.runs
        if runs is None:
            return None
        if table in ("table6_baselines", "table8_ablation"):
            return own_city_runs(runs, [where["method"]])
        if table == "table5_cities":
            return own_city_runs(runs[runs["city"] == where["city"]], ["proposed"])
        if table == "table7_city_methods":
            return own_city_runs(runs[runs["city"] == where["city"]], [where["method"]])
        return None

    def _compute(self, table: str, where: dict, metric: str, name: str) -> np.ndarray | None:
        rng = self._rng(name)
        if table == "generalization":
            return self._generalization(where["city"], metric, rng)
        runs = self.cell_runs(table, where)
        return None if runs is None else self._resample(runs, metric, "city", rng)

    def _generalization(self, city: str, metric: str, rng: np.random.Generator) -> np.ndarray | None:
        """The columns of :func:`unav_core.report.tables.study_tables.generalization_table`: seen and unseen
        success resampled independently (they are different runs), their ratio the score."""
        seen = self._resample(seen_city_runs(self.runs, city), "success_rate_pct", "city", rng)
        unseen = self._resample(unseen_city_runs(self.runs, city), "success_rate_pct", "eval_city", rng)
        if metric == "seen_success_rate_pct":
            return seen
        if metric == "success_rate_pct":
            return unseen
        if metric == "generalization_score" and seen is not None and unseen is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                return np.where(seen > 0, unseen / seen, np.nan)
        return None


def read_runs(folder: Path) -> pd.DataFrame | None:
    """``<folder>/runs.csv`` as a table, or None when it does not exist.

    Raises
    ------
    CheckInputError
        If the file lacks a column of :data:`RUN_COLUMNS`.
    """
    path = folder / RUNS_FILE
    if not path.is_file():
        return None
    runs = pd.read_csv(path, dtype={"method": str, "city": str, "eval_city": str, "eval_set": str,
                                    "action_mode": str})
    absent = [c for c in RUN_COLUMNS if c not in runs]
    if absent:
        raise CheckInputError(f"{path}: columns {absent} missing; write it with "
                              "unav_core.study.analysis.results.per_run (notebook 04)")
    if "budget_episodes" in runs:  # snapshots of the budget runs are not the tables' runs
        runs = runs[runs["budget_episodes"].isna()]
    return runs


def trained_episodes(runs: pd.DataFrame | None) -> float | None:
    """The fewest episodes a learned run of ``runs`` was budgeted to train (``train_budget_episodes``),
    None without runs or the column."""
    if runs is None or "train_budget_episodes" not in runs:
        return None
    budgets = runs["train_budget_episodes"].to_numpy(dtype=float)
    budgets = budgets[np.isfinite(budgets)]
    return float(budgets.min()) if budgets.size else None
