"""The verdicts of ``unav check``, the thresholds that decide them, and the paper's tolerance bands.

Every rule that turns numbers into a verdict lives here, so that changing one changes it
everywhere and fails a test (``tests/report/check/test_verdicts.py``).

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
Multiplicity (issue 33)
    Every claim with evidence carries two p-values: ``p_holds`` (small: the claim holds) and
    ``p_fails`` (small: it fails). For a claim judged on resamples they are the bootstrap
    p-values of its support, ``(B (1 - support) + 1) / (B + 1)`` and ``(B support + 1) / (B + 1)``
    (:func:`support_p_values`); a convergence claim gets them from exact tests on the runs
    (:mod:`.convergence`). Both are Holm-adjusted over the claim family (:func:`adjusted_verdict`):
    ``reproduced`` where the adjusted ``p_holds`` is at most :data:`ALPHA`, ``contradicted``
    where the adjusted ``p_fails`` is, ``inconclusive`` otherwise. Value claims (a number against
    a band) keep their interval verdict and stay out of the family.
Budget
    A claim or value from runs that trained fewer episodes than the paper's
    :data:`PAPER_TRAIN_EPISODES` is ``not testable at this budget``; its detail says what it
    would be at this budget.
Bands the paper's n does not fix
    A ``binomial`` band assumes the paper's number of episodes; unless the band says
    ``stated: true``, the value is also judged at each n of :data:`SENSITIVITY_N` and is
    ``inconclusive`` when the verdicts differ (:func:`sensitivity_verdict`).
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

from ...study.analysis.stats import holm, wilson_bounds

REPRODUCED, CONTRADICTED, INCONCLUSIVE = "reproduced", "contradicted", "inconclusive"
NO_DATA, NOT_COMPARED = "no data", "not compared"
NOT_TESTABLE = "not testable at this budget"
VERDICTS = (REPRODUCED, CONTRADICTED, INCONCLUSIVE, NOT_TESTABLE, NO_DATA, NOT_COMPARED)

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
ALPHA = 0.05
"""Family-wise error rate of the claim family (Holm) and of every ladder family."""
PAPER_TRAIN_EPISODES = 10_000
"""Training episodes per run in the paper: runs that trained fewer cannot test its claims."""
SENSITIVITY_N = (100, 500, 1000)
"""Numbers of episodes at which a band the paper's n does not fix is also tried."""


def support_p_values(support: float, n_boot: int = SUPPORT_RESAMPLES) -> tuple[float, float]:
    """``(p_holds, p_fails)`` of a claim that holds in a share ``support`` of ``n_boot`` resamples
    (the bootstrap p with the +1 correction, so neither is 0); NaN without support."""
    if support is None or not np.isfinite(support):
        return float("nan"), float("nan")
    k = round(support * n_boot)
    return (n_boot - k + 1) / (n_boot + 1), (k + 1) / (n_boot + 1)


def adjusted_verdict(p_holds_holm: float, p_fails_holm: float) -> str:
    """Verdict of a claim from its Holm-adjusted p-values (NaN: no evidence, inconclusive)."""
    if np.isfinite(p_holds_holm) and p_holds_holm <= ALPHA + 1e-12:
        return REPRODUCED
    if np.isfinite(p_fails_holm) and p_fails_holm <= ALPHA + 1e-12:
        return CONTRADICTED
    return INCONCLUSIVE


def family_verdicts(claims: pd.DataFrame) -> pd.DataFrame:
    """``claims`` with ``p_holds_holm`` and ``p_fails_holm`` (Holm over the claims that have p-values)
    and each such claim's verdict from them (:func:`adjusted_verdict`); other rows unchanged."""
    out = claims.copy()
    out["p_holds_holm"] = holm(out["p_holds"].astype(float))
    out["p_fails_holm"] = holm(out["p_fails"].astype(float))
    tested = np.isfinite(out["p_holds"].astype(float)).to_numpy()
    out.loc[tested, "verdict"] = [adjusted_verdict(h, f) for h, f in
                                  zip(out.loc[tested, "p_holds_holm"], out.loc[tested, "p_fails_holm"])]
    return out


def budget_verdict(verdict: str, detail: str, budget: float | None) -> tuple[str, str]:
    """:data:`NOT_TESTABLE` (the detail saying what it would be) where the runs trained fewer than
    :data:`PAPER_TRAIN_EPISODES` episodes; else the verdict and detail unchanged (also ``budget`` None)."""
    if budget is None or not np.isfinite(budget) or budget >= PAPER_TRAIN_EPISODES or verdict in (NO_DATA,
                                                                                                   NOT_COMPARED):
        return verdict, detail
    return NOT_TESTABLE, (f"{detail}; runs trained {budget:,.0f} of the paper's {PAPER_TRAIN_EPISODES:,} "
                          f"episodes: {verdict} at this budget")


def sensitivity_verdict(low: float | None, high: float | None, paper: float, tol: dict) -> tuple[str, str]:
    """The value verdict at the band's own n, or :data:`INCONCLUSIVE` where the paper does not state
    its n and the verdict changes across :data:`SENSITIVITY_N`; with the verdict at each n as text
    (empty for bands that do not assume an n)."""
    verdict = value_verdict(low, high, band_bounds(paper, tol))
    if "binomial" not in tol or tol["binomial"].get("stated"):
        return verdict, ""
    at = {n: value_verdict(low, high, band_bounds(paper, {**tol, "binomial": {**tol["binomial"], "n": n}}))
          for n in SENSITIVITY_N}
    text = "; ".join(f"n={n}: {v}" for n, v in at.items())
    return (verdict if len(set(at.values()) | {verdict}) == 1 else INCONCLUSIVE), text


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
    if low is None or high is None or np.isnan(low) or np.isnan(high):  # inf: beyond the budget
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
    return (f"Claims: judged in {SUPPORT_RESAMPLES:,} bootstrap resamples of the runs (`runs.csv`, resampled "
            f"within city); *support* = share of resamples in which the claim holds, turned into p_holds = "
            f"(B(1 - support) + 1)/(B + 1) and p_fails = (B support + 1)/(B + 1); convergence claims instead from the "
            f"runs as censored data (Fisher exact test on the fraction converged, log-rank where both converge). "
            f"Both p-values are Holm-adjusted over the claim family: reproduced at adjusted p_holds <= {ALPHA:g}, "
            f"contradicted at adjusted p_fails <= {ALPHA:g}, inconclusive otherwise or without runs. Values: "
            f"reproduced when the {CONFIDENCE:.0%} interval lies inside the paper's band, contradicted when it "
            "lies entirely outside, inconclusive when it straddles an edge or has no interval, or when the band "
            f"assumes an n the paper does not state and the verdict changes across n = "
            f"{', '.join(f'{n:,}' for n in SENSITIVITY_N)}. Not testable at this budget: from runs that trained "
            f"fewer than the paper's {PAPER_TRAIN_EPISODES:,} episodes. No data: not generated, or no data for the "
            "city; not compared: the paper gives a label or no unit.")
