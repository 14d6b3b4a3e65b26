"""The estimate of a whole profile: every run its notebooks train, probed before they run.

:func:`notebook_specs` lists the runs (the main grid, generalization, notebook 13's budget runs,
notebook 7's one-switch study, notebook 14's mechanism ladders); :func:`estimate_profile` hands
them to :func:`~unav_core.study.estimate.estimate_training` (``unav estimate``, and ``unav
reproduce`` before its first notebook). It sits above the modules it collects runs from, so that
:mod:`unav_core.study.estimate` stays importable by each of them.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence

from .estimate import TrainingEstimate, estimate_training
from .fidelity import deviation_specs
from .grid import RunSpec
from .mechanisms import LADDERS, mechanism_specs
from .runs import budget_specs, generalization_specs, study_specs
from .worlds import Study, get_study

DEFAULT_BUDGET_METHODS = ("proposed", "ppo_lstm", "ppo")
"""Methods of notebook 13's budget runs assumed by :func:`estimate_profile` (the quick profile's pick:
the proposed method and the two strongest baselines of Table 6)."""


def notebook_specs(study: Study, budget_methods: Sequence[str] = DEFAULT_BUDGET_METHODS) -> list[RunSpec]:
    """Every run the notebooks of ``study``'s profile train or evaluate (duplicates included: the
    grid trains a run once). A mechanism ladder the profile is too small for (fewer than 3 seeds)
    is left out, as notebook 14 cannot run it."""
    specs = study_specs(study) + generalization_specs(study) + budget_specs(study, list(budget_methods))
    specs += deviation_specs(study)
    for key in LADDERS:
        with contextlib.suppress(ValueError):
            specs += mechanism_specs(study, key)
    return specs


def estimate_profile(profile: str, *, workers: int | None = None, probe_episodes: int = 300,
                     budget_methods: Sequence[str] = DEFAULT_BUDGET_METHODS, progress: bool = True
                     ) -> TrainingEstimate:
    """:func:`~unav_core.study.estimate.estimate_training` of :func:`notebook_specs` on ``workers``
    (default: the profile's). Builds the profile's worlds first (cached, so the reproduction then
    reads them)."""
    study = get_study(profile)
    specs = notebook_specs(study, budget_methods)
    study.prepare()
    return estimate_training(specs, workers=workers or study.profile.workers, probe_episodes=probe_episodes,
                             progress=progress)
