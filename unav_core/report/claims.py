"""Judge the paper's claims (orderings, extremes, comparisons, thresholds) on the generated tables.

Each claim of ``claims.yaml`` names a rule (``value``, ``order``, ``extreme``, ``compare``,
``groups``, ``threshold``); :func:`judge_claim` applies it and returns the claim's verdict and
the values it was judged on.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from .check_inputs import lookup
from .verdicts import NO_DATA, NOT_REPRODUCED, REPRODUCED, within


def judge_claim(claim: dict, generated: dict[str, pd.DataFrame | None], tolerances: dict) -> dict:
    """Judge one claim of ``claims.yaml`` on the generated tables (None where not generated).

    Returns a row ``id, claim, source, verdict, detail`` of :attr:`unav_core.report.check.CheckReport.claims`.
    """
    table = generated[claim["table"]]
    if claim["rule"] == "value":
        claim = claim | {"band": tolerances[claim["tolerance"]]}
    if table is None:
        verdict, detail = NO_DATA, f"{claim['table']}.csv not generated"
    else:
        verdict, detail = _RULES[claim["rule"]](claim, table)
    if claim.get("note"):
        detail = f"{detail} (reading: {claim['note']})"
    return {"id": claim["id"], "claim": claim["text"], "source": claim["source"], "verdict": verdict,
            "detail": detail}


def _values(claim: dict, table: pd.DataFrame | None, keys: Sequence[str], *, group: str | None = None
            ) -> tuple[dict[str, float], dict[str, str]]:
    """Return the metric of each key that has one, and why the others have none."""
    found, missing = {}, {}
    for k in keys:
        where = {claim["key"]: k} | ({claim["group"]: group} if group is not None else {})
        value, why = lookup(table, claim["table"], where, claim["metric"])
        if value is None:
            missing[k] = why
        else:
            found[k] = value
    return found, missing


def _fmt(values: dict[str, float]) -> str:
    return ", ".join(f"{k} {_num(v)}" for k, v in values.items())


def _num(v: float) -> str:
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:.2f}"


def _no_data(missing: dict[str, str]) -> tuple[str, str]:
    return NO_DATA, "; ".join(f"{k}: {why}" for k, why in missing.items())


def _rule_value(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, [claim["subject"]])
    if missing:
        return _no_data(missing)
    gen = found[claim["subject"]]
    inside, band = within(gen, float(claim["paper"]), claim["band"])
    return (REPRODUCED if inside else NOT_REPRODUCED,
            f"generated {_num(gen)} vs paper {claim['paper']} "
            f"(difference {gen - claim['paper']:+.2f}, band {band})")


def _rule_order(claim: dict, table) -> tuple[str, str]:
    if claim.get("group") is None:
        return _order_once(claim, table, None)
    results = {g: _order_once(claim, table, g) for g in dict.fromkeys(table[claim["group"]])}
    checked = {g: r for g, r in results.items() if r[0] != NO_DATA}
    if not checked:
        return NO_DATA, "no " + claim["group"] + " has all values"
    failed = {g: r[1] for g, r in checked.items() if r[0] == NOT_REPRODUCED}
    skipped = sorted(set(results) - set(checked))
    note = f"checked {', '.join(checked)}" + (f"; no data for {', '.join(skipped)}" if skipped else "")
    if failed:
        return NOT_REPRODUCED, note + "; fails in " + "; ".join(f"{g}: {d}" for g, d in failed.items())
    return REPRODUCED, note


def _order_once(claim: dict, table, group: str | None) -> tuple[str, str]:
    found, missing = _values(claim, table, claim["order"], group=group)
    if missing:
        return _no_data(missing)
    seq = [found[k] for k in claim["order"]]
    holds = all(a > b for a, b in zip(seq, seq[1:], strict=False))
    return (REPRODUCED if holds else NOT_REPRODUCED), _fmt(found)


def _rule_extreme(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, claim["among"])
    lacking = {k: missing[k] for k in claim["expect"] if k in missing}
    if lacking:
        return _no_data(lacking)
    others = {k: v for k, v in found.items() if k not in claim["expect"]}
    if not others:
        return NO_DATA, f"nothing to compare {', '.join(claim['expect'])} with: " + "; ".join(
            missing.values())
    expect = [found[k] for k in claim["expect"]]
    if claim["which"] == "max":
        holds = min(expect) > max(others.values())
    else:
        holds = max(expect) < min(others.values())
    detail = f"{_fmt(found)} ({len(found)} of {len(claim['among'])} with data)"
    return (REPRODUCED if holds else NOT_REPRODUCED), detail


def _rule_compare(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, [claim["subject"], *claim["others"]])
    if missing:
        return _no_data(missing)
    subject = found[claim["subject"]]
    bad = [k for k in claim["others"]
           if not (subject < found[k] if claim["relation"] == "<" else subject > found[k])]
    detail = _fmt(found) + (f"; fails against {', '.join(bad)}" if bad else "")
    return (NOT_REPRODUCED if bad else REPRODUCED), detail


def _rule_groups(claim: dict, table) -> tuple[str, str]:
    lower, miss_lo = _values(claim, table, claim["lower"])
    higher, miss_hi = _values(claim, table, claim["higher"])
    if not lower or not higher:
        return _no_data(miss_lo | miss_hi)
    holds = max(lower.values()) < min(higher.values())
    detail = f"lower: {_fmt(lower)}; higher: {_fmt(higher)}"
    if miss_lo or miss_hi:
        detail += f"; no data for {', '.join([*miss_lo, *miss_hi])}"
    return (REPRODUCED if holds else NOT_REPRODUCED), detail


def _rule_threshold(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, list(dict.fromkeys(table[claim["key"]])))
    if not found:
        return _no_data(missing)
    bad = [k for k, v in found.items() if v < claim["at_least"]]
    detail = f"{_fmt(found)} (at least {claim['at_least']})"
    if missing:
        detail += f"; no data for {', '.join(missing)}"
    return (NOT_REPRODUCED if bad else REPRODUCED), detail


_RULES = {"value": _rule_value, "order": _rule_order, "extreme": _rule_extreme, "compare": _rule_compare,
          "groups": _rule_groups, "threshold": _rule_threshold}
