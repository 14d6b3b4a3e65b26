"""The estimate of a whole profile: every run its notebooks train, probed before they run.

:func:`notebook_runs` lists the runs per notebook that trains them (notebook 4: the main grid and
generalization; 7: the one-switch study; 13: the budget runs; 14: the mechanism ladders);
:func:`estimate_profile` hands them to :func:`~unav_core.study.estimate.training.estimate_training`
(``unav estimate``, and ``unav reproduce`` before its first notebook, whose running ETA reads
the per-notebook times). It sits above the modules it collects runs from, so that
:mod:`unav_core.study.estimate.training` stays importable by each of them.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from ...cache import REPO_ROOT
from ..estimate.training import TrainingEstimate, estimate_training
from ..registry.spec import RunSpec
from ..runs.kinds import budget_specs, generalization_specs, study_specs
from ..runs.worlds import Study, get_study
from .budget import budget_methods
from .fidelity import deviation_specs
from .mechanisms import LADDERS, ladder_runs, mechanism_specs

DEFAULT_BUDGET_METHODS = ("proposed", "ppo_lstm", "ppo")
"""Methods of notebook 13's budget runs assumed by :func:`estimate_profile` where no committed
``runs.csv`` of the profile predicts them (:func:`predicted_budget_methods`)."""

COMMITTED_TABLES = REPO_ROOT / "paper_tables"
"""The committed outputs whose ``runs.csv`` predicts notebook 13's pick."""


def predicted_budget_methods(profile: str, tables_dir: Path = COMMITTED_TABLES) -> tuple[str, ...]:
    """Notebook 13's methods as the committed study of ``profile`` picked them: it picks from the main
    grid's results (:func:`~unav_core.study.experiments.budget.budget_methods`), which exist only once notebook 4
    has run, so the estimate reads the committed ``runs.csv`` where its provenance names ``profile``
    (a reproduction that ranks the baselines otherwise trains other budget runs than estimated);
    else :data:`DEFAULT_BUDGET_METHODS`."""
    runs, provenance = tables_dir / "runs.csv", tables_dir / "PROVENANCE.json"
    if not (runs.exists() and provenance.exists()):
        return DEFAULT_BUDGET_METHODS
    if json.loads(provenance.read_text()).get("runs.csv", {}).get("profile") != profile:
        return DEFAULT_BUDGET_METHODS
    return tuple(budget_methods(pd.read_csv(runs)))


def notebook_runs(study: Study, budget_methods: Sequence[str] = DEFAULT_BUDGET_METHODS
                  ) -> dict[str, list[RunSpec]]:
    """Every run the notebooks of ``study``'s profile train or evaluate, by the notebook (file name)
    that calls for it, in the order they run (a run listed twice is trained once, by the first). A
    mechanism ladder the profile does not train (``Profile.ladders``) or is too small for (fewer than
    3 seeds) is left out, as notebook 14 does not run it."""
    ladders = []
    for key in filter(lambda k: ladder_runs(study, k), LADDERS):
        with contextlib.suppress(ValueError):
            ladders += mechanism_specs(study, key)
    return {"04_training.ipynb": study_specs(study) + generalization_specs(study),
            "07_ablation.ipynb": deviation_specs(study),
            "13_budget.ipynb": budget_specs(study, list(budget_methods)),
            "14_mechanisms.ipynb": ladders}


def estimate_profile(profile: str, *, workers: int | None = None, probe_episodes: int = 300,
                     budget_methods: Sequence[str] | None = None, progress: bool = True) -> TrainingEstimate:
    """:func:`~unav_core.study.estimate.training.estimate_training` of :func:`notebook_runs` on ``workers``
    (default: the profile's), notebook 13 with ``budget_methods`` (default:
    :func:`predicted_budget_methods`). Builds the profile's worlds first (cached, so the
    reproduction then reads them)."""
    study = get_study(profile)
    runs = notebook_runs(study, budget_methods or predicted_budget_methods(profile))
    study.prepare()
    return estimate_training(runs, workers=workers or study.profile.workers, probe_episodes=probe_episodes,
                             progress=progress)
