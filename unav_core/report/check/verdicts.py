"""The verdicts of ``unav check``, the thresholds that decide them, and the paper's tolerance bands.

Every rule that turns numbers into a verdict lives here, so that changing one changes it
everywhere and fails a test (``tests/report/test_verdicts.py``).

Claims (orderings, extremes, comparisons, thresholds)
    The claim is judged in :data:`SUPPORT_RESAMPLES` city-stratified bootstrap resamples of the
    runs (``runs.csv``: runs drawn with replacement within each city, every table cell
    recomputed from the resample). Its *support* is the share of resamples in which it holds:
    ``reproduced`` at support >= :data:`REPRODUCED_SUPPORT`, ``contradicted`` at support <=
    :data:`CONTRADICTED_SUPPORT`, ``inconclusive`` in between (or when there are no runs to
    resample: a table without its runs carries no evidence of its precision).
Values (a number of the paper against the generated one)
    The value's :data:`CONFIDENCE` interval is compared with the paper's tolerance band:
    ``reproduced`` when the interval lies inside the band, ``contradicted`` when it lies entirely
    outside (no overlap), ``inconclusive`` when it straddles an edge or there is no interval.
Both
    ``no data`` when the table, row or value is missing or the row is marked "no data";
    values also ``not compared`` when the paper gives a label or no unit.

Tolerance bands (``tolerances`` of ``claims.yaml``) say how far the *paper's* number may lie from
the truth it estimates -- its rounding and its own sampling error -- independent of our noise,
which enters through our interval. ``binomial`` bands (rates) are the Wilson interval of the
paper's rate over an assumed number of episodes ``n`` (the paper states none), widened by the
rounding of the printed value; ``abs`` and ``rel`` bands are fixed widths.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...study.stats import wilson_bounds

REPRODUCED, CONTRADICTED, INCONCLUSIVE = "reproduced", "contradicted", "inconclusive"
NO_DATA, NOT_COMPARED = "no data", "not compared"
VERDICTS = (REPRODUCED, CONTRADICTED, INCONCLUSIVE, NO_DATA, NOT_COMPARED)

REPRODUCED_SUPPORT = 0.95
"""A claim holding in at least this share of the resamples is reproduced."""
CONTRADICTED_SUPPORT = 0.05
"""A claim holding in at most this share of the resamples is contradicted."""
CONFIDENCE = 0.95
"""Coverage of the value intervals that are compared with the tolerance bands."""
SUPPORT_RESAMPLES = 2000
"""City-stratified bootstrap resamples of the runs behind every support and run-derived interval."""
SUPPORT_SEED = 0
"""Seed of those resamples (the same runs give the same support)."""


def claim_verdict(support: float | None) -> str:
    """Verdict of a claim from its support (share of resamples in which it holds; None: no runs)."""
    if support is None or not np.isfinite(support):
        return INCONCLUSIVE
    if support >= REPRODUCED_SUPPORT - 1e-12:
        return REPRODUCED
    if support <= CONTRADICTED_SUPPORT + 1e-12:
        return CONTRADICTED
    return INCONCLUSIVE


def value_verdict(low: float | None, high: float | None, band: tuple[float, float]) -> str:
    """Verdict of a value from its interval ``[low, high]`` (None: no interval) and the band ``(lo, hi)``."""
    if low is None or high is None or not (np.isfinite(low) and np.isfinite(high)):
        return INCONCLUSIVE
    if band[0] - 1e-9 <= low and high <= band[1] + 1e-9:
        return REPRODUCED
    if high < band[0] - 1e-9 or low > band[1] + 1e-9:
        return CONTRADICTED
    return INCONCLUSIVE


def band_bounds(paper: float, tol: dict) -> tuple[float, float]:
    """The band ``(low, high)`` of ``tol`` (a ``tolerances`` entry of ``claims.yaml``) around ``paper``."""
    if "binomial" in tol:
        spec = tol["binomial"]
        scale = 100.0 if tol.get("unit") == "percentage points" else 1.0
        low, high = wilson_bounds(paper / scale, float(spec["n"]), CONFIDENCE)
        return low * scale - spec["rounding"], high * scale + spec["rounding"]
    width = tol["abs"] if "abs" in tol else tol["rel"] * abs(paper)
    return paper - width, paper + width


def band_text(tol: dict, paper: float | None = None) -> str:
    """The band as text: ``"[83.9, 96.0]"`` around ``paper`` when given, else its rule (``"±25%"``)."""
    if paper is not None:
        low, high = band_bounds(paper, tol)
        return f"[{low:.4g}, {high:.4g}]"
    if "binomial" in tol:
        spec = tol["binomial"]
        return f"Wilson {100 * CONFIDENCE:g}% at n={spec['n']} ± {spec['rounding']:g} rounding"
    if "abs" in tol:
        return f"±{tol['abs']:g} pp" if tol.get("unit") == "percentage points" else f"±{tol['abs']:g}"
    return f"±{100 * tol['rel']:g}%"


def verdict_summary(values: pd.DataFrame, claims: pd.DataFrame) -> str:
    """E.g. ``"values: 9 reproduced, 3 contradicted, 20 inconclusive; claims: ..."`` (every outcome
    counted, zeros included for the three outcomes)."""
    parts = []
    for what, frame in (("values", values), ("claims", claims)):
        counts = frame["verdict"].value_counts()
        shown = [v for v in VERDICTS if v in counts or v in (REPRODUCED, CONTRADICTED, INCONCLUSIVE)]
        parts.append(f"{what}: " + ", ".join(f"{int(counts.get(v, 0))} {v}" for v in shown))
    return "; ".join(parts)


def rules_text() -> str:
    """One paragraph stating the thresholds, for the report."""
    return (f"Claims: judged in {SUPPORT_RESAMPLES:,} city-stratified bootstrap resamples of the runs "
            f"(`runs.csv`); *support* = share of resamples in which the claim holds; reproduced at support "
            f">= {REPRODUCED_SUPPORT:.0%}, contradicted at <= {CONTRADICTED_SUPPORT:.0%}, inconclusive in between "
            f"or without runs. Values: reproduced when the {CONFIDENCE:.0%} interval lies inside the paper's band, "
            "contradicted when it lies entirely outside, inconclusive when it straddles an edge or has no "
            "interval. No data: not generated, or no data for the city; not compared: the paper gives a label "
            "or no unit.")
