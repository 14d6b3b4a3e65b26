"""The mechanism ladders' tables and findings (issue 21, notebook 14).

:func:`mechanism_table` turns one ladder's evaluation episodes
(:func:`unav_core.study.mechanisms.mechanism_study`) into one row per (condition, method): IQM
held-out success and collision rate over runs with city-stratified bootstrap CIs, ``n_runs``, and
the probability that a run of the row beats a run of the same method in the ladder's reference
condition (:func:`~unav_core.study.stats.probability_of_improvement`, with its CI); for a ladder
with a ``contrast`` ``(a, b)``, the rows of ``a`` also carry P(a beats b) within their condition
(``contrast_p_better``), which :func:`contrast_sentence` summarises.

:func:`finding_sentence` states the ladder's finding in one sentence. The rule: a row *differs*
from its reference where the :data:`~unav_core.report.check.verdicts.CONFIDENCE` interval of its
P(improvement) excludes 0.5 (a coin flip) — better if it lies above, worse if below; otherwise
the data show no difference. The same confidence as the verdicts of ``unav check``; a point
estimate alone never makes a finding.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ...study.mechanisms import Ladder  # noqa: E402
from ...study.methods import method_label  # noqa: E402
from ...study.results import per_run  # noqa: E402
from ...study.stats import format_interval, probability_of_improvement, stratified_bootstrap_ci  # noqa: E402
from ..check.verdicts import CONFIDENCE  # noqa: E402

COIN_FLIP = 0.5
"""P(improvement) of two conditions that do not differ."""
MIN_RUNS_PER_CITY = 2
"""Fewest runs per city on either side for a P(improvement) interval: with one run per city the
city-stratified bootstrap has no run-to-run spread to resample, and its zero-width interval would
make a finding of a single pair of runs (the interval is then left blank: no difference claimed)."""
BETTER, WORSE, NO_DIFFERENCE = "better", "worse", "no difference"


def _by_city(df: pd.DataFrame, metric: str, sign: float = 1.0) -> dict[str, np.ndarray]:
    return {c: sign * g[metric].to_numpy(dtype=float) for c, g in df.groupby("city")}


def _p_better(mine: pd.DataFrame, other: pd.DataFrame, common: list[str]) -> tuple[float, float, float]:
    """P(a run of ``mine`` beats one of ``other``) on held-out success, with its interval (blank
    below :data:`MIN_RUNS_PER_CITY`)."""
    a, b = _by_city(mine, "success_rate_pct"), _by_city(other, "success_rate_pct")
    ci = probability_of_improvement({c: a[c] for c in common}, {c: b[c] for c in common}, confidence=CONFIDENCE)
    if min(min(len(a[c]), len(b[c])) for c in common) < MIN_RUNS_PER_CITY:
        return ci.point, float("nan"), float("nan")
    return ci.point, ci.low, ci.high


def mechanism_table(episodes: pd.DataFrame, ladder: Ladder, *, scale: str = "") -> pd.DataFrame:
    """One row per (condition, method) of ``ladder`` with runs (module docstring).

    Parameters
    ----------
    episodes
        Evaluation episodes with a ``condition`` column (:func:`~unav_core.study.mechanisms.mechanism_study`).
    ladder
        The ladder (its condition order and reference).
    scale
        The ladder's scale line (:func:`~unav_core.study.mechanisms.scale_statement`), kept in
        ``attrs["header"]`` so the saved Markdown states it.

    Raises
    ------
    ValueError
        If no episode belongs to the reference condition.
    """
    held = episodes[(episodes["eval_set"] == "held_out") & (episodes["eval_city"] == episodes["city"])
                    & (episodes["action_mode"] == "greedy") & episodes["condition"].notna()]
    runs = _runs_with_condition(held)
    ref = ladder.reference.label
    if ref not in set(runs["condition"]):
        raise ValueError(f"mechanism_table({ladder.key!r}): no runs of the reference condition {ref!r}")
    rows = []
    for cond in ladder.conditions:
        for method in ladder.methods_of(cond):
            df = runs[(runs["condition"] == cond.label) & (runs["method"] == method)]
            if df.empty:
                continue
            rows.append(_row(df, runs[(runs["condition"] == ref) & (runs["method"] == method)], cond.label, method,
                             is_reference=cond.label == ref))
    table = pd.DataFrame(rows)
    if ladder.contrast is not None:
        table = _with_contrast(table, runs, ladder.contrast)
    table.attrs.update(contrast=ladder.contrast, ladder=ladder.key, reference=ref, question=ladder.question,
                       header=(f"{ladder.question} {scale} IQM over runs, {CONFIDENCE:.0%} city-stratified "
                               f"bootstrap CIs; P(better): a run of the row beats a run of the same method in "
                               f"'{ref}'.").strip())
    return table


def _with_contrast(table: pd.DataFrame, runs: pd.DataFrame, contrast: tuple[str, str]) -> pd.DataFrame:
    a, b = contrast
    table = table.assign(contrast_method=None, contrast_p_better=np.nan, contrast_p_better_lo=np.nan,
                         contrast_p_better_hi=np.nan)
    for i, row in table[table["method"] == a].iterrows():
        mine = runs[(runs["condition"] == row["condition"]) & (runs["method"] == a)]
        other = runs[(runs["condition"] == row["condition"]) & (runs["method"] == b)]
        common = sorted(set(mine["city"]) & set(other["city"]))
        if not common:
            continue
        table.loc[i, ["contrast_method", "contrast_p_better", "contrast_p_better_lo", "contrast_p_better_hi"]] = \
            [b, *_p_better(mine, other, common)]
    return table


def contrast_sentence(table: pd.DataFrame) -> str:
    """One sentence on the ladder's contrast ``(a, b)``: in which conditions ``a`` beats or loses
    to ``b`` (the :func:`difference` rule), else "no difference found" in any.

    Raises
    ------
    ValueError
        If the table has no contrast or no condition that trains both methods.
    """
    contrast = table.attrs.get("contrast")
    has = "contrast_p_better" in table
    rows = table[np.isfinite(table["contrast_p_better"].astype(float))] if has else table.iloc[:0]
    if not contrast or rows.empty:
        raise ValueError(f"contrast_sentence({table.attrs.get('ladder')!r}): no condition trains both contrasted "
                         f"methods {contrast}")
    a, b = (method_label(m) for m in contrast)
    verdict = [difference(lo, hi) for lo, hi in zip(rows["contrast_p_better_lo"], rows["contrast_p_better_hi"])]
    said = {d: [c for c, v in zip(rows["condition"], verdict) if v == d] for d in (BETTER, WORSE)}
    n = int(rows["n_runs"].min())
    if not np.isfinite(rows["contrast_p_better_lo"].astype(float)).any():
        return f"{a} vs {b}: no finding — fewer than {MIN_RUNS_PER_CITY} runs per city (n={n} runs each)."
    if not said[BETTER] and not said[WORSE]:
        return (f"{a} vs {b}: no difference found in any of {len(rows)} conditions (P({a} better) "
                f"{rows['contrast_p_better'].min():.2f}–{rows['contrast_p_better'].max():.2f}, n={n} runs each).")
    parts = [f"{a} beats {b} where {'; '.join(said[BETTER])}" if said[BETTER] else "",
             f"loses to it where {'; '.join(said[WORSE])}" if said[WORSE] else ""]
    return (f"{a} vs {b}: {', '.join(p for p in parts if p)}; no difference in the other "
            f"{len(rows) - len(said[BETTER]) - len(said[WORSE])} of {len(rows)} conditions (n={n} runs each).")


def selection_table(episodes: pd.DataFrame, ladder: Ladder) -> pd.DataFrame:
    """Each method's configuration chosen on the validation split, its held-out success beside the defaults'.

    Per method, the condition whose runs have the highest IQM greedy success on their
    validation tasks (``eval_set="validation"``; the first in ladder order on a tie) is selected,
    and only then read on the held-out tasks: IQM success with its CI, and P(a run of the
    selection beats a run of the reference condition) by the :func:`difference` rule.

    Raises
    ------
    ValueError
        If the ladder does not select on validation or no run has validation episodes.
    """
    greedy = episodes[(episodes["eval_city"] == episodes["city"]) & (episodes["action_mode"] == "greedy")
                      & episodes["condition"].notna()]
    valid = greedy[greedy["eval_set"] == "validation"]
    if not ladder.select_on_validation or valid.empty:
        raise ValueError(f"selection_table({ladder.key!r}): no validation episodes (the ladder must select on "
                         f"validation: Ladder.select_on_validation, sampler.validation_per_scenario > 0)")
    val, held = _runs_with_condition(valid), _runs_with_condition(greedy[greedy["eval_set"] == "held_out"])
    ref, rows, chosen_runs = ladder.reference.label, [], {}
    for method in ladder.methods:
        order = [c.label for c in ladder.conditions if method in ladder.methods_of(c)]
        score = {c: stratified_bootstrap_ci(_by_city(g, "success_rate_pct"), confidence=CONFIDENCE).point
                 for c, g in val[val["method"] == method].groupby("condition")}
        if not score:
            continue
        chosen = max((c for c in order if c in score), key=lambda c: score[c])  # max keeps the first of ties
        mine = held[(held["method"] == method) & (held["condition"] == chosen)]
        row = _row(mine, held[(held["method"] == method) & (held["condition"] == ref)], chosen, method,
                   is_reference=chosen == ref)
        rows.append({**row, "validation_success_pct": score[chosen], "configurations": len(score)})
        chosen_runs[method] = mine
    table = pd.DataFrame(rows)
    if len(table) >= 2:  # is the lowest selection below the next lowest? P(next beats lowest), the same rule
        low, nxt = table.nsmallest(2, "success_rate_pct")["method"]
        common = sorted(set(chosen_runs[low]["city"]) & set(chosen_runs[nxt]["city"]))
        table.attrs["lowest"] = (low, nxt, *_p_better(chosen_runs[nxt], chosen_runs[low], common))
    table.attrs.update(ladder=ladder.key, reference=ref,
                       header=(f"Each method's configuration selected on its validation split (IQM validation "
                               f"success, the first of ties), then read on the held-out tasks: IQM over runs, "
                               f"{CONFIDENCE:.0%} city-stratified bootstrap CIs; P(better): a run of the selection "
                               f"beats a run of '{ref}'."))
    return table


def selection_sentence(table: pd.DataFrame) -> str:
    """One sentence on :func:`selection_table`: each method's selection and its held-out success,
    and which method is lowest after selection."""
    def state(r: pd.Series) -> str:
        ci = format_interval(r["success_rate_pct"], r["success_rate_pct_lo"], r["success_rate_pct_hi"],
                             int(r["n_runs"]), scale=1)
        if r["condition"] == table.attrs["reference"]:
            return f"{r['label']} keeps the defaults, {ci}"
        versus = {BETTER: "better than", WORSE: "worse than", NO_DIFFERENCE: "no different from"}[r["difference"]]
        return f"{r['label']} '{r['condition']}', {ci}, {versus} the defaults"

    said = f"Selected on validation among {int(table['configurations'].max())} configurations at most: " + \
        "; ".join(state(r) for _, r in table.iterrows())
    if "lowest" not in table.attrs:
        return said + "."
    low, nxt, p, lo, hi = table.attrs["lowest"]
    n = int(table["n_runs"].min())
    if not np.isfinite(lo):
        return (f"{said} — lowest after selection: {method_label(low)}, no interval against {method_label(nxt)} "
                f"(fewer than {MIN_RUNS_PER_CITY} runs per city, n={n}).")
    below = {BETTER: "below", WORSE: "above", NO_DIFFERENCE: "not distinguishable from"}[difference(lo, hi)]
    return (f"{said} — lowest after selection: {method_label(low)}, {below} {method_label(nxt)} "
            f"(P({method_label(nxt)} better) {format_interval(p, lo, hi, n, scale=1, digits=2)}).")


def _runs_with_condition(held: pd.DataFrame) -> pd.DataFrame:
    frames = [per_run(g.drop(columns=["condition"])).assign(condition=c) for c, g in held.groupby("condition")]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["condition", "method"])


def _row(df: pd.DataFrame, ref: pd.DataFrame, condition: str, method: str, *, is_reference: bool) -> dict[str, Any]:
    row: dict[str, Any] = {"condition": condition, "method": method, "label": method_label(method),
                           "n_runs": len(df)}
    for metric in ("success_rate_pct", "collision_rate_pct"):
        ci = stratified_bootstrap_ci(_by_city(df, metric), confidence=CONFIDENCE)
        row[metric], row[f"{metric}_lo"], row[f"{metric}_hi"] = ci.point, ci.low, ci.high
    common = sorted(set(df["city"]) & set(ref["city"]))
    if is_reference or not common:
        row["p_better_success"] = row["p_better_success_lo"] = row["p_better_success_hi"] = float("nan")
        row["reference_success_pct"] = float("nan")
    else:
        row["p_better_success"], row["p_better_success_lo"], row["p_better_success_hi"] = _p_better(df, ref, common)
        row["reference_success_pct"] = stratified_bootstrap_ci(
            {c: _by_city(ref, "success_rate_pct")[c] for c in common}, confidence=CONFIDENCE).point
    row["difference"] = difference(row["p_better_success_lo"], row["p_better_success_hi"])
    return row


def difference(p_low: float, p_high: float) -> str:
    """:data:`BETTER` / :data:`WORSE` where the P(improvement) interval excludes a coin flip, else
    :data:`NO_DIFFERENCE` (also without an interval)."""
    if np.isfinite(p_low) and p_low > COIN_FLIP:
        return BETTER
    if np.isfinite(p_high) and p_high < COIN_FLIP:
        return WORSE
    return NO_DIFFERENCE


def finding_sentence(table: pd.DataFrame) -> str:
    """The ladder's finding in one sentence, from :func:`mechanism_table` (rule: module docstring).

    The strongest gain if any row is better than its reference; else the clearest loss if any is
    worse; else "no difference found", with the row closest to a difference.

    Raises
    ------
    ValueError
        If the table has no row compared with a reference.
    """
    ladder, ref = table.attrs.get("ladder", "this ladder"), table.attrs.get("reference", "the reference")
    name = ladder.replace("_", " ").capitalize()  # "fair_baselines" -> "Fair baselines"
    rows = table[np.isfinite(table["p_better_success"].astype(float))]
    if rows.empty:
        raise ValueError(f"finding_sentence({ladder!r}): no row is compared with the reference condition {ref!r}")

    def state(r: pd.Series) -> str:
        n = int(r["n_runs"])
        return (f"{r['condition']} ({r['label']}): success {format_interval(r['success_rate_pct'], r['success_rate_pct_lo'], r['success_rate_pct_hi'], n, scale=1)} "  # noqa: E501
                f"vs {r['reference_success_pct']:.1f}, P(better) "
                f"{format_interval(r['p_better_success'], r['p_better_success_lo'], r['p_better_success_hi'], n, scale=1, digits=2)}")  # noqa: E501

    better, worse = rows[rows["difference"] == BETTER], rows[rows["difference"] == WORSE]
    if len(better):
        best = better.loc[better["p_better_success"].idxmax()]
        return (f"{name} ladder: {best['condition']} beats '{ref}' — {state(best)}; "
                f"{len(better)} of {len(rows)} conditions better, {len(worse)} worse.")
    if len(worse):
        low = worse.loc[worse["p_better_success"].idxmin()]
        return (f"{name} ladder: no condition beats '{ref}' and {low['condition']} loses to it — "
                f"{state(low)}; {len(worse)} of {len(rows)} conditions worse.")
    if not np.isfinite(rows["p_better_success_lo"].astype(float)).any():
        return (f"{name} ladder: no finding — fewer than {MIN_RUNS_PER_CITY} runs per city, so no "
                f"interval of P(better) than '{ref}' (n={int(rows['n_runs'].min())} runs per condition).")
    closest = rows.loc[(rows["p_better_success"] - COIN_FLIP).abs().idxmax()]
    return (f"{name} ladder: no difference found — every condition's {CONFIDENCE:.0%} interval "
            f"of P(better) than '{ref}' contains {COIN_FLIP:g} (furthest: {state(closest)}).")


def mechanism_figure(table: pd.DataFrame) -> plt.Figure:
    """IQM held-out success with its CI per (condition, method) of :func:`mechanism_table`."""
    methods = list(dict.fromkeys(table["label"]))
    conditions = list(dict.fromkeys(table["condition"]))
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(conditions) * max(len(methods), 1) + 1.2))
    height = 0.8 / max(len(methods), 1)
    for k, m in enumerate(methods):
        sub = table[table["label"] == m]
        y = np.array([conditions.index(c) for c in sub["condition"]]) + k * height
        err = np.vstack([sub["success_rate_pct"] - sub["success_rate_pct_lo"],
                         sub["success_rate_pct_hi"] - sub["success_rate_pct"]])
        ax.barh(y, sub["success_rate_pct"], height=height, xerr=err, label=m, capsize=2)
    ax.set_yticks(np.arange(len(conditions)) + 0.4 - height / 2, conditions, fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("held-out success, IQM over runs (%)")
    ax.set_xlim(0, 100)
    ax.set_title(table.attrs.get("question", ""), fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    return fig


def findings_table(findings: dict[str, str]) -> pd.DataFrame:
    """One row per ladder (``ladder``, ``finding``): the sentences notebook 14 ends in, saved as
    ``paper_tables/mechanism_findings`` for the README's results block."""
    if not findings:
        raise ValueError("findings_table: no ladder has a finding")
    return pd.DataFrame({"ladder": list(findings), "finding": list(findings.values())})

