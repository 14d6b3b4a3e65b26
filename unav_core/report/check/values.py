"""Compare each value of the paper's tables with the generated one: its interval against the paper's band.

The interval of a generated value is, in this order: the table's own ``<column>_lo`` /
``<column>_hi`` columns; the percentile interval of the cell over the bootstrap resamples of the
runs (:mod:`.support`); the value itself for the tables of :data:`EXACT_TABLES` (counts of a
graph, which no resampling changes); otherwise none, and the verdict is inconclusive. A band that
assumes the paper's unstated n is also tried at every n of :data:`~.verdicts.SENSITIVITY_N`
(``band_sensitivity``; inconclusive where the verdict flips), and values of tables built from runs
that trained fewer episodes than the paper are not testable at this budget.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from .inputs import lookup
from .support import RunResamples, trained_episodes
from .verdicts import CONFIDENCE, NO_DATA, NOT_COMPARED, band_bounds, band_text, budget_verdict, sensitivity_verdict

EXACT_TABLES = ("table2_dataset",)
"""Tables whose values are exact counts (no sampling): their interval is the value itself."""

VALUE_COLUMNS = ["table", "row", "column", "paper", "generated", "low", "high", "difference", "band",
                 "band_sensitivity", "verdict", "support", "note"]


def compare_values(spec: dict, expected: dict[str, pd.DataFrame], generated: dict[str, pd.DataFrame | None],
                   resamples: RunResamples) -> pd.DataFrame:
    """One row per value of the paper's tables that ``spec`` compares, with its verdict.

    Columns :data:`VALUE_COLUMNS` (as :attr:`unav_core.report.check.CheckReport.values`): ``low`` /
    ``high`` the generated value's interval, ``support`` the share of resamples inside the band
    (NaN without runs); ``spec`` is the parsed ``claims.yaml``, ``expected`` and ``generated`` the
    tables of :func:`.inputs.load_expected` and :func:`.inputs.load_generated`.
    """
    rows, budget = [], trained_episodes(resamples.runs)
    for name, table in spec["tables"].items():
        keys = table["keys"]
        for _, paper_row in expected[name].iterrows():
            where = {k: paper_row[k] for k in keys}
            for column, mapping in table["columns"].items():
                paper = paper_row[column]
                if pd.isna(paper):
                    continue
                base = {"table": name, "row": " / ".join(where.values()), "column": column, "paper": paper}
                if mapping.get("tolerance") is None:
                    gen, _ = lookup(generated[name], name, where, mapping["generated"])
                    rows.append(base | {"generated": gen, "band": "", "verdict": NOT_COMPARED,
                                        "note": f"{mapping['generated']}: {mapping['why']}"})
                    continue
                judged = value_judgement(float(paper), name, generated[name], where, mapping["generated"],
                                         spec["tolerances"][mapping["tolerance"]], resamples)
                if name not in EXACT_TABLES:
                    judged["verdict"], judged["detail"] = budget_verdict(judged["verdict"], judged["detail"], budget)
                rows.append(base | {"note": judged.pop("detail")} | judged)
    return pd.DataFrame(rows, columns=VALUE_COLUMNS)


def value_judgement(paper: float, name: str, table: pd.DataFrame | None, where: dict[str, str], column: str,
                    tol: dict, resamples: RunResamples) -> dict[str, Any]:
    """Verdict of one generated value against the paper's: ``generated, low, high, difference, band,
    band_sensitivity, verdict, support, holds, detail`` (``holds``: the point estimate lies inside
    the band; the verdict by :func:`~.verdicts.sensitivity_verdict`)."""
    band = band_bounds(paper, tol)
    gen, why = lookup(table, name, where, column)
    if gen is None:
        return {"generated": None, "band": band_text(tol, paper), "verdict": NO_DATA, "support": float("nan"),
                "holds": None, "detail": why}
    boot = resamples.cell(name, where, column)
    low, high, source = _interval(table, where, column, gen, boot, name)
    support = float("nan") if boot is None else float(np.mean((boot >= band[0] - 1e-9) & (boot <= band[1] + 1e-9)))
    verdict, sensitivity = sensitivity_verdict(low, high, paper, tol)
    detail = f"generated {gen:.4g} [{_num(low)}, {_num(high)}] ({source}) vs paper {paper:g}, " \
             f"band {band_text(tol, paper)}"
    if sensitivity:
        detail += f"; the paper states no n, verdict at {sensitivity}"
    return {"generated": gen, "low": low, "high": high, "difference": gen - paper, "band": band_text(tol, paper),
            "band_sensitivity": sensitivity, "verdict": verdict, "support": support,
            "holds": bool(band[0] - 1e-9 <= gen <= band[1] + 1e-9), "detail": detail}


def _interval(table: pd.DataFrame, where: dict[str, str], column: str, gen: float, boot: np.ndarray | None,
              name: str) -> tuple[float | None, float | None, str]:
    """The generated value's interval and where it comes from (see the module docstring)."""
    low, _ = lookup(table, name, where, f"{column}_lo")
    high, _ = lookup(table, name, where, f"{column}_hi")
    if low is not None and high is not None:
        return low, high, "table's interval"
    if boot is not None and np.isfinite(boot).any():
        alpha = 1.0 - CONFIDENCE
        lo, hi = np.nanquantile(boot, [alpha / 2, 1 - alpha / 2])
        return float(lo), float(hi), "bootstrap of runs.csv"
    if name in EXACT_TABLES:
        return gen, gen, "exact count"
    return None, None, "no interval"


def _num(v: float | None) -> str:
    return "" if v is None else f"{v:.4g}"
