"""Convergence claims judged on the runs as censored data, not on medians of the runs that converged.

A claim that one method (or group of cities) converges in fewer episodes than another is a set of
pairs ``(a, b)``: "a reaches the criterion sooner than b". Each pair is tested on the runs of the
two cells (``runs.csv``: ``convergence_episodes`` on the common yardstick, NaN for a run that never
reached it; a run that did not reach it within its budget is censored there): the log-rank test
where both cells have a run that converged, else the Fisher exact test on the fraction converged (0
of 15 against 5 of 15: p = 0.042). So a cell where no run converged is evidence (its median lies
beyond the budget), never "no data" while runs exist.

The claim holds only if every pair goes its way: ``p_holds`` is the largest pair p among pairs in
the claimed direction (1 if any pair goes the other way; an intersection-union test), ``p_fails``
the smallest pair p against it times the number of pairs (Bonferroni within the claim). Both then
enter the claim family's Holm adjustment (:func:`.verdicts.family_verdicts`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from ...study.analysis.results import COMMON_YARDSTICK, run_budgets
from ...study.analysis.stats import fisher_p_value, kaplan_meier_median, logrank_test
from .support import RunResamples
from .verdicts import NO_DATA, adjusted_verdict

METRIC = "convergence_episodes"
"""The metric whose claims this module judges."""


def is_convergence_claim(claim: dict) -> bool:
    """Whether ``claim`` orders cells by convergence (a ``compare`` or ``groups`` rule on :data:`METRIC`)."""
    return claim.get("metric") == METRIC and claim.get("rule") in ("compare", "groups")


def claim_pairs(claim: dict) -> list[tuple[str, str]]:
    """The ``(a, b)`` pairs of the claim, each read "a converges sooner than b"."""
    if claim["rule"] == "groups":
        return [(a, b) for a in claim["lower"] for b in claim["higher"]]
    pairs = [(claim["subject"], o) for o in claim["others"]]
    return pairs if claim["relation"] == "<" else [(b, a) for a, b in pairs]


def censored_runs(runs: pd.DataFrame | None) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(episodes, converged, budgets)`` of a cell's runs, None unless every run has its common
    evaluations and a known budget."""
    if runs is None or not len(runs) or "convergence_yardstick" not in runs:
        return None
    budgets = run_budgets(runs)
    if not (runs["convergence_yardstick"] == COMMON_YARDSTICK).all() or not np.isfinite(budgets).all():
        return None
    episodes = runs["convergence_episodes"].to_numpy(dtype=float)
    return episodes, np.isfinite(episodes) & (episodes <= budgets), budgets


def pair_test(a: tuple[np.ndarray, np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray, np.ndarray]
              ) -> tuple[float, int, str]:
    """``(p, direction, test)`` for "a converges sooner than b": ``direction`` +1 where a is sooner,
    -1 where b is, 0 where neither; log-rank where both have a converged run, else Fisher exact."""
    (ta, ea, ba), (tb, eb, bb) = a, b
    if ea.any() and eb.any():
        stat, p = logrank_test(np.where(ea, ta, ba), ea, ba, np.where(eb, tb, bb), eb, bb)
        return p, int(np.sign(stat)), "log-rank"
    p = fisher_p_value(int(ea.sum()), ea.size, int(eb.sum()), eb.size)
    return p, int(np.sign(ea.mean() - eb.mean())), "Fisher exact"


def _cell_text(label: str, cell: tuple[np.ndarray, np.ndarray, np.ndarray]) -> str:
    episodes, converged, budgets = cell
    km = kaplan_meier_median(np.where(converged, episodes, budgets), converged, budgets)
    median = f"median {km.point:.0f}" if np.isfinite(km.point) else f"median > {budgets.max():,.0f}"
    return f"{label} {int(converged.sum())}/{converged.size} converged ({median})"


def judge_pairs(pairs: Sequence[tuple[str, str]], cells: dict[str, tuple | None]) -> dict | None:
    """The claim row (``verdict``, ``support``, ``holds``, ``p_holds``, ``p_fails``, ``detail``) from
    the pairs whose both cells have runs; None when no pair has (the caller says why)."""
    tested = [(a, b) for a, b in pairs if cells.get(a) is not None and cells.get(b) is not None]
    if not tested:
        return None
    results = {(a, b): pair_test(cells[a], cells[b]) for a, b in tested}
    p_holds = max(p if d > 0 else 1.0 for p, d, _ in results.values())
    against = [p for p, d, _ in results.values() if d < 0]
    p_fails = min(1.0, len(results) * min(against)) if against else 1.0
    shown = list(dict.fromkeys(k for pair in tested for k in pair))
    detail = "; ".join(_cell_text(k, cells[k]) for k in shown) + "; " + "; ".join(
        f"{a} sooner than {b}: {test} p = {p:.3g}" + ("" if d > 0 else " (the other way)" if d < 0 else
                                                      " (no difference)")
        for (a, b), (p, d, test) in results.items())
    skipped = sorted({k for pair in pairs for k in pair} - set(shown))
    if skipped:
        detail += "; no runs for " + ", ".join(skipped)
    return {"verdict": adjusted_verdict(p_holds, p_fails), "support": float("nan"),
            "holds": all(d > 0 for _, d, _ in results.values()), "p_holds": p_holds, "p_fails": p_fails,
            "detail": detail}


def convergence_judgement(claim: dict, resamples: RunResamples) -> dict | None:
    """Judge a convergence claim (:func:`is_convergence_claim`) on ``resamples``' runs; None without
    ``runs.csv`` (the claim is then judged on the tables like any other)."""
    if resamples.runs is None:
        return None
    pairs = claim_pairs(claim)
    keys = list(dict.fromkeys(k for pair in pairs for k in pair))
    cells = {k: censored_runs(resamples.cell_runs(claim["table"], {claim["key"]: k})) for k in keys}
    judged = judge_pairs(pairs, cells)
    if judged is None:
        return {"verdict": NO_DATA, "detail": "no cell pair with runs on the common yardstick: "
                + ", ".join(k for k in keys if cells[k] is None)}
    return judged
