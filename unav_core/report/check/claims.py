"""Judge the paper's claims (orderings, extremes, comparisons, thresholds) on the generated tables.

Each claim of ``claims.yaml`` names a rule (``value``, ``order``, ``extreme``, ``compare``,
``groups``, ``threshold``). A rule picks the table cells the claim is about and states the claim
as a predicate on their values; :func:`judge_claim` evaluates the predicate on the tables' point
estimates (``holds``) and on every bootstrap resample of the runs (:mod:`.support`), whose share
is the claim's support and decides its verdict (:func:`.verdicts.claim_verdict`). A ``value``
claim is judged like a value (:mod:`.values`): its interval against the paper's band.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .convergence import convergence_judgement, is_convergence_claim
from .inputs import lookup
from .support import RunResamples, trained_episodes
from .values import value_judgement
from .verdicts import NO_DATA, budget_verdict, claim_verdict, support_p_values

Values = dict[str, np.ndarray]
"""Cell label -> its value (a scalar for the point estimate, ``(n_boot,)`` for the resamples)."""


@dataclass(frozen=True)
class Judgement:
    """What a rule says about a claim: the cells it reads, the claim as a predicate on them, the detail."""

    cells: dict[str, dict[str, str]]
    """Label -> the row (``key -> value``) of the cell."""
    holds: Callable[[Values], np.ndarray]
    detail: str


def judge_claim(claim: dict, generated: dict[str, pd.DataFrame | None], tolerances: dict,
                resamples: RunResamples) -> dict:
    """Judge one claim of ``claims.yaml`` on the generated tables (None where not generated).

    Returns a row ``id, claim, source, verdict, support, holds, p_holds, p_fails, detail`` of
    :attr:`unav_core.report.check.CheckReport.claims`: ``support`` is the share of resamples in
    which the claim holds (NaN without runs), ``holds`` whether it holds on the tables' values,
    ``p_holds`` / ``p_fails`` its unadjusted p-values (:mod:`.verdicts`; NaN for value claims and
    without evidence). Convergence claims are judged on the runs as censored data
    (:mod:`.convergence`). The verdict is before the family's Holm adjustment and the budget rule
    (:func:`.verdicts.family_verdicts`, :func:`.verdicts.budget_verdict`, applied by the caller).
    """
    row = {"id": claim["id"], "claim": claim["text"], "source": claim["source"], "verdict": NO_DATA,
           "support": float("nan"), "holds": None, "p_holds": float("nan"), "p_fails": float("nan")}
    table = generated[claim["table"]]
    censored = convergence_judgement(claim, resamples) if is_convergence_claim(claim) else None
    if censored is not None:
        row |= censored
    elif table is None:
        row["detail"] = f"{claim['table']}.csv not generated"
    elif claim["rule"] == "value":
        row |= value_judgement(float(claim["paper"]), claim["table"], table, {claim["key"]: claim["subject"]},
                               claim["metric"], tolerances[claim["tolerance"]], resamples)
    else:
        judged = _RULES[claim["rule"]](claim, table)
        if isinstance(judged, str):
            row["detail"] = judged
        else:
            row |= _support(claim, judged, table, resamples)
    if claim.get("note"):
        row["detail"] = f"{row['detail']} (reading: {claim['note']})"
    return row


def budget_rule(claims: pd.DataFrame, resamples: RunResamples) -> pd.DataFrame:
    """``claims`` with every claim on the runs' tables :data:`~.verdicts.NOT_TESTABLE` where the
    runs trained fewer episodes than the paper (:func:`.verdicts.budget_verdict`)."""
    budget = trained_episodes(resamples.runs)
    out = claims.copy()
    for i, r in out.iterrows():
        out.loc[i, "verdict"], out.loc[i, "detail"] = budget_verdict(r["verdict"], r["detail"], budget)
    return out


def _support(claim: dict, judged: Judgement, table: pd.DataFrame, resamples: RunResamples) -> dict:
    point = {label: np.asarray(lookup(table, claim["table"], where, claim["metric"])[0])
             for label, where in judged.cells.items()}
    boot = {label: resamples.cell(claim["table"], where, claim["metric"]) for label, where in judged.cells.items()}
    lacking = [label for label, b in boot.items() if b is None]
    support = float("nan") if lacking else float(np.mean(judged.holds(boot)))
    detail = judged.detail
    if lacking:
        detail += "; no runs to resample for " + ", ".join(lacking) + " (support unknown)"
    p_holds, p_fails = support_p_values(support)
    return {"verdict": claim_verdict(None if lacking else support), "support": support,
            "holds": bool(judged.holds(point)), "p_holds": p_holds, "p_fails": p_fails, "detail": detail}


def _values(claim: dict, table: pd.DataFrame, keys: Sequence[str], *, group: str | None = None
            ) -> tuple[dict[str, float], dict[str, str]]:
    """Return the metric of each key that has one, and why the others have none."""
    found, missing = {}, {}
    for k in keys:
        value, why = lookup(table, claim["table"], _where(claim, k, group), claim["metric"])
        if value is None:
            missing[k] = why
        else:
            found[k] = value
    return found, missing


def _where(claim: dict, key: str, group: str | None = None) -> dict[str, str]:
    return {claim["key"]: key} | ({claim["group"]: group} if group is not None else {})


def _cells(claim: dict, keys, group: str | None = None) -> dict[str, dict[str, str]]:
    return {(f"{group}/{k}" if group is not None else k): _where(claim, k, group) for k in keys}


def _fmt(values: dict[str, float]) -> str:
    return ", ".join(f"{k} {_num(v)}" for k, v in values.items())


def _num(v: float) -> str:
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:.2f}"


def _no_data(missing: dict[str, str]) -> str:
    return "; ".join(f"{k}: {why}" for k, why in missing.items())


def _decreasing(labels: Sequence[str]) -> Callable[[Values], np.ndarray]:
    """Holds where the values strictly decrease along ``labels``."""
    def holds(v: Values) -> np.ndarray:
        return np.logical_and.reduce([v[a] > v[b] for a, b in zip(labels, labels[1:], strict=False)])
    return holds


def _rule_order(claim: dict, table) -> Judgement | str:
    groups = [None] if claim.get("group") is None else list(dict.fromkeys(table[claim["group"]]))
    checked, skipped, details = {}, [], []
    for g in groups:
        found, missing = _values(claim, table, claim["order"], group=g)
        if missing:
            skipped.append(g)
            if g is None:
                return _no_data(missing)
            continue
        checked[g] = [*_cells(claim, claim["order"], g)]
        details.append(("" if g is None else f"{g}: ") + _fmt(found))
    if not checked:
        return f"no {claim['group']} has all values"
    tests = [_decreasing(labels) for labels in checked.values()]
    note = "; ".join(details) + (f"; no data for {', '.join(skipped)}" if skipped else "")
    cells = {label: where for g in checked for label, where in _cells(claim, claim["order"], g).items()}
    return Judgement(cells, lambda v: np.logical_and.reduce([t(v) for t in tests]), note)


def _rule_extreme(claim: dict, table) -> Judgement | str:
    found, missing = _values(claim, table, claim["among"])
    lacking = {k: missing[k] for k in claim["expect"] if k in missing}
    if lacking:
        return _no_data(lacking)
    others = [k for k in found if k not in claim["expect"]]
    if not others:
        return f"nothing to compare {', '.join(claim['expect'])} with: " + "; ".join(missing.values())
    expect = list(claim["expect"])

    def holds(v: Values) -> np.ndarray:
        if claim["which"] == "max":
            return np.minimum.reduce([v[k] for k in expect]) > np.maximum.reduce([v[k] for k in others])
        return np.maximum.reduce([v[k] for k in expect]) < np.minimum.reduce([v[k] for k in others])
    detail = f"{_fmt(found)} ({len(found)} of {len(claim['among'])} with data)"
    return Judgement(_cells(claim, found), holds, detail)


def _rule_compare(claim: dict, table) -> Judgement | str:
    found, missing = _values(claim, table, [claim["subject"], *claim["others"]])
    if missing:
        return _no_data(missing)
    subject, others = claim["subject"], list(claim["others"])

    def holds(v: Values) -> np.ndarray:
        return np.logical_and.reduce([v[subject] < v[k] if claim["relation"] == "<" else v[subject] > v[k]
                                      for k in others])
    return Judgement(_cells(claim, found), holds, _fmt(found))


def _rule_groups(claim: dict, table) -> Judgement | str:
    lower, miss_lo = _values(claim, table, claim["lower"])
    higher, miss_hi = _values(claim, table, claim["higher"])
    if not lower or not higher:
        return _no_data(miss_lo | miss_hi)
    detail = f"lower: {_fmt(lower)}; higher: {_fmt(higher)}"
    if miss_lo or miss_hi:
        detail += f"; no data for {', '.join([*miss_lo, *miss_hi])}"

    def holds(v: Values) -> np.ndarray:
        return np.maximum.reduce([v[k] for k in lower]) < np.minimum.reduce([v[k] for k in higher])
    return Judgement(_cells(claim, [*lower, *higher]), holds, detail)


def _rule_threshold(claim: dict, table) -> Judgement | str:
    found, missing = _values(claim, table, list(dict.fromkeys(table[claim["key"]])))
    if not found:
        return _no_data(missing)
    detail = f"{_fmt(found)} (at least {claim['at_least']})"
    if missing:
        detail += f"; no data for {', '.join(missing)}"

    def holds(v: Values) -> np.ndarray:
        return np.logical_and.reduce([v[k] >= claim["at_least"] for k in found])
    return Judgement(_cells(claim, found), holds, detail)


_RULES = {"order": _rule_order, "extreme": _rule_extreme, "compare": _rule_compare, "groups": _rule_groups,
          "threshold": _rule_threshold}
