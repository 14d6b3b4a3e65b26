"""The training-budget curve (notebook 13): held-out success against training episodes.

The curve follows :data:`~unav_core.study.runs.kinds.PROPOSED_METHOD` and the :data:`BUDGET_BASELINES`
strongest other learned methods of Table 6 (by IQM held-out success) on the profile's
``budget_city``, for its first ``budget_seeds`` seeds, at the ``budget_checkpoints``. The runs are
:func:`~unav_core.study.runs.kinds.budget_specs`; a budget run trains nothing the main grid trains (its
points within the main budget are the main runs' snapshots, see :mod:`unav_core.study.runs.kinds`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import pandas as pd

from ..analysis.results import StudyResults, aggregate, own_city_runs, per_run
from ..grid.runner import grid_workers, load_results, run_grid
from ..registry.methods import get_method, methods_in
from ..registry.spec import RunSpec
from ..runs.kinds import PROPOSED_METHOD, budget_specs, run_spec

BUDGET_BASELINES = 2
"""Learned baselines on the budget curve beside the proposed method: the strongest of Table 6."""


def budget_methods(runs: pd.DataFrame, *, baselines: int = BUDGET_BASELINES) -> list[str]:
    """The proposed method and the ``baselines`` learned methods of Table 6 with the highest IQM
    held-out success over their own-city greedy runs (``runs``: :func:`~unav_core.study.analysis.results.per_run`)."""
    learned = [m for m in methods_in("table6") if get_method(m).learned and m != PROPOSED_METHOD]
    table = aggregate(own_city_runs(runs, learned), by=["method"], metrics=("success_rate_pct",))
    strongest = table.sort_values("success_rate_pct", ascending=False, kind="stable")["method"].head(baselines)
    return [PROPOSED_METHOD, *strongest.tolist()]


@dataclass(frozen=True)
class BudgetCurve:
    """The budget curve of a study: its methods, run specs and per-run results."""

    methods: list[str]
    specs: list[RunSpec]
    runs: pd.DataFrame
    """:func:`~unav_core.study.analysis.results.per_run` of the budget runs (the table is
    :func:`unav_core.report.tables.study_tables.budget_table` of it)."""

    @property
    def city(self) -> str:
        """The city the curve was trained on."""
        return self.specs[0].city


def budget_curve(res: StudyResults, *, workers: int | None = None, executor: Literal["local", "ray"] = "local",
                 address: str | None = None, overrides: Mapping[str, Any] | None = None,
                 progress: bool = True) -> BudgetCurve:
    """Run the missing budget runs of ``res``'s study (the main grid's results pick the methods) and
    load the curve.

    Raises
    ------
    unav_core.study.grid.runner.GridError
        If a run failed (its error is recorded and printed; the next call retries it).
    """
    methods = budget_methods(res.runs)
    specs = budget_specs(res.study, methods, overrides=overrides)
    run_grid(specs, run_spec, workers=grid_workers(res.study.profile, workers, executor), executor=executor,
             address=address, progress=progress)
    return BudgetCurve(methods, specs, per_run(load_results(specs)))
