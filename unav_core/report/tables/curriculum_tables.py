"""Curriculum progress per run (issue 34): which levels each curriculum run stood at, from which
training episode, for how long and at what training success, and where the runs stall.

Read from the per-episode training logs (:func:`unav_core.study.runs.kinds.training_logs`, column
``curriculum_level``: the sampler's current level after the episode, −1 without a curriculum; the
sampler of Eq. 10 draws the next tasks with that level as its frontier)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...study.registry.methods import aliases, method_label

RUN = ["method", "city", "seed"]
PROGRESS_COLUMNS = [*RUN, "level", "first_episode", "episodes", "train_success", "last_level"]


def curriculum_progress(logs: pd.DataFrame) -> pd.DataFrame:
    """One row per curriculum run and level it stood at.

    Parameters
    ----------
    logs
        Training logs of several runs: ``method``, ``city``, ``seed``, ``episode``,
        ``curriculum_level`` and ``success`` per training episode. Runs without a curriculum
        (level −1 throughout) and the rows of aliased methods are left out.

    Returns
    -------
    pandas.DataFrame
        ``level`` (0-based), ``first_episode`` (the first training episode after which the
        curriculum stood at it), ``episodes`` (how many episodes it stood there), ``train_success``
        (their success fraction) and ``last_level`` (whether it is the highest level the run reached).

    Raises
    ------
    ValueError
        If a log lacks one of those columns.
    """
    missing = {*RUN, "episode", "curriculum_level", "success"} - set(logs.columns)
    if missing:
        raise ValueError(f"curriculum_progress needs training logs with columns {sorted(missing)} "
                         "(unav_core.study.runs.kinds.training_logs)")
    logs = logs[~logs["method"].isin(aliases()) & (logs["curriculum_level"] >= 0)]
    rows = []
    for (method, city, seed), run in logs.groupby(RUN, sort=False):
        run = run.sort_values("episode")
        top = int(run["curriculum_level"].max())
        for level, at in run.groupby("curriculum_level"):
            rows.append((method, city, seed, int(level), int(at["episode"].iloc[0]), len(at),
                         float(at["success"].mean()), int(level) == top))
    return pd.DataFrame(rows, columns=PROGRESS_COLUMNS)


def stall_sentence(progress: pd.DataFrame, *, n_levels: int) -> str:
    """Where each method's curriculum runs end: the highest level reached, in how many runs, and the
    episodes and training success there (medians over those runs)."""
    if progress.empty:
        return "No curriculum run in these logs."
    parts = []
    for method, grp in progress.groupby("method", sort=False):
        last = grp[grp["last_level"]]
        counts = last["level"].value_counts().sort_index()
        reached = "; ".join(f"{n} of {len(last)} runs end at level {int(k)} (0-based, of {n_levels})"
                            for k, n in counts.items())
        top = last[last["level"] == last["level"].max()]
        parts.append(f"{method_label(method)}: {reached}; the highest reached at episode "
                     f"{int(np.median(top['first_episode'])):,} (median), {int(np.median(top['episodes'])):,} "
                     f"episodes there at training success {np.median(top['train_success']):.2f}")
    return "Curriculum progress: " + ". ".join(parts) + "."
