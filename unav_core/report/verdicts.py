"""Verdicts of ``unav check`` and the tolerance bands that decide whether a value is reproduced."""

from __future__ import annotations

import pandas as pd

REPRODUCED, NOT_REPRODUCED, NO_DATA, NOT_COMPARED = "reproduced", "not reproduced", "no data", "not compared"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, NO_DATA, NOT_COMPARED)


def within(value: float, paper: float, tol: dict) -> tuple[bool, str]:
    """Return whether ``value`` lies inside the tolerance band ``tol`` around ``paper``, and the band's text."""
    width = tol["abs"] if "abs" in tol else tol["rel"] * abs(paper)
    return abs(value - paper) <= width + 1e-9, band_text(tol)


def band_text(tol: dict) -> str:
    """The tolerance band ``tol`` (a ``tolerances`` entry of ``claims.yaml``) as text, e.g. ``"±5 pp"``."""
    if "abs" in tol:
        return f"±{tol['abs']:g} pp" if tol.get("unit") == "percentage points" else f"±{tol['abs']:g}"
    return f"±{100 * tol['rel']:g}%"


def verdict_summary(values: pd.DataFrame, claims: pd.DataFrame) -> str:
    """E.g. ``"values: 9 reproduced, 20 not reproduced; claims: 5 reproduced, 12 not reproduced"``."""
    parts = []
    for what, frame in (("values", values), ("claims", claims)):
        counts = frame["verdict"].value_counts()
        parts.append(f"{what}: " + (", ".join(f"{counts[v]} {v}" for v in VERDICTS if v in counts) or "none"))
    return "; ".join(parts)
