"""What a training run's log says about the run: convergence, final success, collapse.

Both rules are fixed in advance and absolute, so they mean the same for every method and
city, and a run that never learns is counted as such — never dropped, never "converged at
its own plateau".

Convergence episodes (Tables 5, 6, 8): one yardstick for every method
    The training episodes finished at the first periodic greedy evaluation on the run's fixed
    held-out task set (``evaluations.csv``, the same tasks for every method of a city) whose
    success rate reaches :data:`CONVERGENCE_TARGET` (:func:`common_convergence`); a run that
    never reaches it has no convergence episode (NaN) and is reported in ``n_converged`` of
    ``n`` runs. A curriculum run's own training success is measured on its current (easier)
    level and a uniform run's on the full mix, so training-task convergence
    (:func:`convergence_episode`: the first episode whose rolling success over the last
    :data:`CONVERGENCE_WINDOW` training episodes reaches the target) compares different
    yardsticks; it is kept as ``train_convergence_episodes`` for diagnosis only.
Collapse
    A run is *collapsed* when its final training success — the success rate over the last
    :data:`FINAL_FRACTION` of its episodes (at least :data:`CONVERGENCE_WINDOW`) — is below
    :data:`COLLAPSE_SUCCESS`: it ends unable to reach goals. ``wait_fraction`` (share of wait
    actions in those episodes) and ``timeout_fraction`` say whether it parks.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

CONVERGENCE_TARGET = 0.5
"""Rolling training success that counts as converged (half the training goals reached)."""
CONVERGENCE_WINDOW = 100
"""Episodes in the rolling success rate."""
FINAL_FRACTION = 0.1
"""Share of the last training episodes that make a run's final training success."""
COLLAPSE_SUCCESS = 0.05
"""Final training success below which a run counts as collapsed."""


def convergence_episode(success: np.ndarray, *, target: float = CONVERGENCE_TARGET,
                        window: int = CONVERGENCE_WINDOW) -> float:
    """First episode (1-based) whose rolling ``window``-episode success rate reaches ``target``.

    Returns NaN when the run never reaches it (or has fewer than ``window`` episodes).
    """
    s = np.asarray(success, dtype=float)
    if len(s) < window:
        return float("nan")
    rolling = np.convolve(s, np.ones(window) / window, mode="valid")  # rolling[j]: episodes j .. j+window-1
    hit = np.flatnonzero(rolling >= target - 1e-12)
    return float(hit[0] + window) if len(hit) else float("nan")


EVALUATION_COLUMNS = ("episodes", "env_steps", "updates", "success_rate", "collision_rate", "n_tasks")
"""Columns of a run's ``evaluations.csv`` (rates in [0, 1]), one row per periodic greedy evaluation."""


def check_evaluations(evaluations: pd.DataFrame, source: str) -> pd.DataFrame:
    """Return ``evaluations`` sorted by ``episodes`` after checking its columns and rates.

    Raises
    ------
    ValueError
        If a column of :data:`EVALUATION_COLUMNS` is missing or a rate lies outside [0, 1]
        (``source`` names the file in the message).
    """
    missing = [c for c in EVALUATION_COLUMNS if c not in evaluations]
    if missing:
        raise ValueError(f"{source}: columns {missing} missing; evaluations need {list(EVALUATION_COLUMNS)}")
    for rate in ("success_rate", "collision_rate"):
        values = evaluations[rate].to_numpy(dtype=float)
        if not np.all((values >= 0) & (values <= 1)):
            raise ValueError(f"{source}: {rate} must lie in [0, 1] (a fraction, not a percentage); "
                             f"got {values[(values < 0) | (values > 1)][:3].tolist()}")
    return evaluations.sort_values("episodes", kind="stable").reset_index(drop=True)


def common_convergence(evaluations: pd.DataFrame, *, target: float = CONVERGENCE_TARGET) -> float:
    """Training episodes at the first evaluation whose held-out success reaches ``target`` (NaN: never).

    ``evaluations`` is one run's ``evaluations.csv`` (:data:`EVALUATION_COLUMNS`).
    """
    ev = check_evaluations(evaluations, "evaluations")
    hit = np.flatnonzero(ev["success_rate"].to_numpy(dtype=float) >= target - 1e-12)
    return float(ev["episodes"].iloc[hit[0]]) if len(hit) else float("nan")


def final_window(log: pd.DataFrame) -> pd.DataFrame:
    """The last :data:`FINAL_FRACTION` of a training log's episodes (at least the window)."""
    n = max(CONVERGENCE_WINDOW, int(np.ceil(FINAL_FRACTION * len(log))))
    return log.tail(n)


def run_health(log: pd.DataFrame) -> dict[str, float | bool]:
    """Convergence, final success, action mix and the collapse flag of one training log.

    Parameters
    ----------
    log
        The per-episode training log (columns ``success``, ``truncated``, ``steps``, ``waits``).

    Returns
    -------
    dict
        ``convergence_episodes`` (NaN: not converged), ``converged``, ``final_train_success``,
        ``wait_fraction``, ``timeout_fraction``, ``collapsed``, ``policy_lag`` (mean over the
        training transitions of the gradient steps between the policy that acted and the one its
        update started from; NaN for an off-policy learner or a log without it) and
        ``curriculum_level_reached`` (the highest level played, 0-based; −1 without a curriculum) with
        ``curriculum_level_first_episode``, ``curriculum_episodes_at_level`` and
        ``curriculum_success_at_level`` (where it was first played, how long, its training success).

    Raises
    ------
    ValueError
        If the log is empty or lacks a column.
    """
    missing = {"success", "truncated", "steps", "waits"} - set(log.columns)
    if len(log) == 0 or missing:
        raise ValueError(f"run_health needs a non-empty training log with columns success, truncated, steps, "
                         f"waits; missing: {sorted(missing) or 'rows'}")
    conv = convergence_episode(log["success"].to_numpy())
    tail = final_window(log)
    final = float(tail["success"].mean())
    return {"convergence_episodes": conv, "converged": bool(np.isfinite(conv)), "final_train_success": final,
            "wait_fraction": float(tail["waits"].sum() / max(tail["steps"].sum(), 1)),
            "timeout_fraction": float(tail["truncated"].mean()), "collapsed": bool(final < COLLAPSE_SUCCESS),
            "policy_lag": _policy_lag(log), **_level_reached(log)}


def _policy_lag(log: pd.DataFrame) -> float:
    """Mean policy lag per training transition (episodes weighted by their steps); NaN where not recorded."""
    if "policy_lag" not in log or log["policy_lag"].isna().all():
        return float("nan")
    lag, steps = log["policy_lag"].to_numpy(dtype=float), log["steps"].to_numpy(dtype=float)
    return float(np.sum(lag * steps) / max(np.sum(steps), 1.0))


def _level_reached(log: pd.DataFrame) -> dict[str, float]:
    """The highest curriculum level a training log played (−1: no curriculum, or not logged), the
    episode it was first played at, the episodes played there and their training success."""
    if "curriculum_level" not in log or int(log["curriculum_level"].max()) < 0:
        return {"curriculum_level_reached": -1, "curriculum_level_first_episode": float("nan"),
                "curriculum_episodes_at_level": float("nan"), "curriculum_success_at_level": float("nan")}
    level = log["curriculum_level"].to_numpy()
    top = int(level.max())
    at = level == top
    return {"curriculum_level_reached": top, "curriculum_level_first_episode": float(np.argmax(at)),
            "curriculum_episodes_at_level": float(at.sum()),
            "curriculum_success_at_level": float(log["success"].to_numpy(dtype=float)[at].mean())}
