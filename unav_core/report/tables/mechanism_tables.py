"""The mechanism ladders' tables and findings (issue 21, notebook 14).

:func:`mechanism_table` turns one ladder's evaluation episodes
(:func:`unav_core.study.experiments.mechanisms.mechanism_study`) into one row per (condition, method): held-out
success and collision rate over runs (:func:`~unav_core.study.analysis.results.cell_interval`, the interval
every table gives the cell: IQM from 4 runs, the mean below), ``n_runs``, and the probability that
a run of the row beats a run of the same method in the ladder's reference condition
(:func:`~unav_core.study.analysis.stats.probability_of_improvement`; its bootstrap interval only from
:data:`~unav_core.study.analysis.stats.MIN_BOOTSTRAP_RUNS` runs per city) with its two-sided permutation p
(:func:`~unav_core.study.analysis.stats.improvement_p_value`: the exact Mann-Whitney p over one city, 0.10
at best for 3 runs against 3); for a ladder with a ``contrast`` ``(a, b)``, the rows of ``a`` also
carry P(a beats b) within their condition (``contrast_p_better``), which :func:`contrast_sentence`
summarises.

The ladder is one family: every p of its table (against the reference and of the contrast) is
Holm-adjusted over the table (``..._p_holm`` beside the raw ``..._p``). :func:`finding_sentence`
states the ladder's finding in one sentence. The rule: a row *differs* from its reference where
its adjusted p is at most :data:`~unav_core.report.check.verdicts.ALPHA` — better if P(improvement)
lies above 0.5 (a coin flip), worse if below; otherwise the data show no difference. A point
estimate alone never makes a finding.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ...study.analysis.results import cell_interval, per_run  # noqa: E402
from ...study.analysis.stats import (  # noqa: E402
    MIN_BOOTSTRAP_RUNS,
    format_interval,
    holm,
    improvement_p_value,
    iqm,
    probability_of_improvement,
    smallest_exact_p,
)
from ...study.experiments.mechanisms import VALIDATION_PER_SCENARIO, Ladder, leave_one_out_rung  # noqa: E402
from ...study.registry.deviations import one_switch_deviations  # noqa: E402
from ...study.registry.methods import method_label  # noqa: E402
from ..check.verdicts import ALPHA, CONFIDENCE  # noqa: E402

COIN_FLIP = 0.5
"""P(improvement) of two conditions that do not differ."""
MIN_RUNS_PER_CITY = 2
"""Fewest runs per city on either side for any finding: with one run per city there is no
run-to-run spread (and one run against one has p = 1); the sentence then says so."""
BETTER, WORSE, NO_DIFFERENCE = "better", "worse", "no difference"


def _by_city(df: pd.DataFrame, metric: str, sign: float = 1.0) -> dict[str, np.ndarray]:
    return {c: sign * g[metric].to_numpy(dtype=float) for c, g in df.groupby("city")}


def _p_better(mine: pd.DataFrame, other: pd.DataFrame, common: list[str]) -> tuple[float, float, float, float]:
    """P(a run of ``mine`` beats one of ``other``) on held-out success, its interval (blank below
    :data:`~unav_core.study.analysis.stats.MIN_BOOTSTRAP_RUNS` runs per city on either side, or of zero
    width: fully separated runs) and its two-sided permutation p."""
    a, b = _by_city(mine, "success_rate_pct"), _by_city(other, "success_rate_pct")
    x, y = {c: a[c] for c in common}, {c: b[c] for c in common}
    ci = probability_of_improvement(x, y, confidence=CONFIDENCE)
    p = improvement_p_value(x, y)
    if min(min(len(x[c]), len(y[c])) for c in common) < MIN_BOOTSTRAP_RUNS or ci.high <= ci.low:
        return ci.point, float("nan"), float("nan"), p
    return ci.point, ci.low, ci.high, p


def _adjust(table: pd.DataFrame, columns: tuple[str, ...]) -> pd.DataFrame:
    """``table`` with ``<column>_p_holm`` for each ``<column>_p`` of ``columns``: Holm over all of
    them together (the ladder's family), and ``difference`` from the adjusted p against the reference."""
    present = [c for c in columns if f"{c}_p" in table]
    raw = np.concatenate([table[f"{c}_p"].to_numpy(dtype=float) for c in present]) if present else np.array([])
    adjusted = np.split(holm(raw), len(present)) if present else []
    table = table.assign(**{f"{c}_p_holm": a for c, a in zip(present, adjusted)})
    if "p_better_success_p_holm" in table:
        table["difference"] = [difference(p, q) for p, q in zip(table["p_better_success"],
                                                                 table["p_better_success_p_holm"])]
    return table


def mechanism_table(episodes: pd.DataFrame, ladder: Ladder, *, scale: str = "") -> pd.DataFrame:
    """One row per (condition, method) of ``ladder`` with runs (module docstring).

    Parameters
    ----------
    episodes
        Evaluation episodes with a ``condition`` column
        (:func:`~unav_core.study.experiments.mechanisms.mechanism_study`).
    ladder
        The ladder (its condition order and reference).
    scale
        The ladder's scale line (:func:`~unav_core.study.experiments.mechanisms.scale_statement`), kept in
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
    table = _adjust(table, ("p_better_success", "contrast_p_better"))
    table.attrs.update(contrast=ladder.contrast, ladder=ladder.key, reference=ref, question=ladder.question,
                       header=(f"{ladder.question} {scale} {_INTERVALS} P(better): a run of the row beats a run of "
                               f"the same method in '{ref}'. {_FAMILY}").strip())
    return table


_INTERVALS = ("Per cell the IQM over runs from 4 runs, the mean below (`estimator`), with the interval every table "
              f"gives the cell ({CONFIDENCE:.0%}; `ci_covers` states it).")
_FAMILY = (f"P(better) with its two-sided permutation p (`_p`; exact Mann-Whitney over one city) and, the ladder "
           f"being one family, Holm-adjusted over the table (`_p_holm`); its interval only from {MIN_BOOTSTRAP_RUNS} "
           f"runs per city; a difference where the adjusted p is at most {ALPHA:g}.")


def _with_contrast(table: pd.DataFrame, runs: pd.DataFrame, contrast: tuple[str, str]) -> pd.DataFrame:
    a, b = contrast
    table = table.assign(contrast_method=None, contrast_p_better=np.nan, contrast_p_better_lo=np.nan,
                         contrast_p_better_hi=np.nan, contrast_p_better_p=np.nan)
    for i, row in table[table["method"] == a].iterrows():
        mine = runs[(runs["condition"] == row["condition"]) & (runs["method"] == a)]
        other = runs[(runs["condition"] == row["condition"]) & (runs["method"] == b)]
        common = sorted(set(mine["city"]) & set(other["city"]))
        if not common:
            continue
        table.loc[i, ["contrast_method", "contrast_p_better", "contrast_p_better_lo", "contrast_p_better_hi",
                      "contrast_p_better_p"]] = [b, *_p_better(mine, other, common)]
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
    verdict = [difference(p, q) for p, q in zip(rows["contrast_p_better"], rows["contrast_p_better_p_holm"])]
    said = {d: [c for c, v in zip(rows["condition"], verdict) if v == d] for d in (BETTER, WORSE)}
    n = int(rows["n_runs"].min())
    if n < MIN_RUNS_PER_CITY:
        return f"{a} vs {b}: no finding — fewer than {MIN_RUNS_PER_CITY} runs per city (n={n} runs each)."
    if not said[BETTER] and not said[WORSE]:
        return (f"{a} vs {b}: no difference found in any of {len(rows)} conditions (P({a} better) "
                f"{rows['contrast_p_better'].min():.2f}–{rows['contrast_p_better'].max():.2f}, Holm-adjusted p "
                f">= {rows['contrast_p_better_p_holm'].min():.2g}, n={n} runs each).")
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
        score = {c: float(iqm(g["success_rate_pct"].to_numpy(dtype=float)))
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
    lowest = None
    if len(table) >= 2:  # is the lowest selection below the next lowest? P(next beats lowest), the same rule
        low, nxt = table.nsmallest(2, "success_rate_pct")["method"]
        common = sorted(set(chosen_runs[low]["city"]) & set(chosen_runs[nxt]["city"]))
        lowest = (low, nxt, *_p_better(chosen_runs[nxt], chosen_runs[low], common))
    if not table.empty:  # one family: the selections against the defaults and the lowest against the next
        adjusted = holm(np.append(table["p_better_success_p"].to_numpy(dtype=float), lowest[-1] if lowest else np.nan))
        table["p_better_success_p_holm"] = adjusted[:-1]
        table["difference"] = [difference(p, q) for p, q in zip(table["p_better_success"], adjusted[:-1])]
        if lowest:
            table.attrs["lowest"] = (*lowest, float(adjusted[-1]))
    table.attrs.update(ladder=ladder.key, reference=ref,
                       header=(f"Each method's configuration selected on its validation split (validation "
                               f"success, the first of ties), then read on the held-out tasks. {_INTERVALS} "
                               f"P(better): a run of the selection beats a run of '{ref}'. {_FAMILY} "
                               f"'{ref}' is not the main grid's runs: like every arm it holds "
                               f"{VALIDATION_PER_SCENARIO} training tasks per scenario back for the selection "
                               f"(`sampler.validation_per_scenario`), so its cells can differ from Tables 6 and "
                               f"7's with the same settings."))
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
    low, nxt, p, lo, hi, p_raw, p_holm = table.attrs["lowest"]
    n = int(table["n_runs"].min())
    if n < MIN_RUNS_PER_CITY:
        return (f"{said} — lowest after selection: {method_label(low)}, no test against {method_label(nxt)} "
                f"(fewer than {MIN_RUNS_PER_CITY} runs, n={n}).")
    below = {BETTER: "below", WORSE: "above", NO_DIFFERENCE: "not distinguishable from"}[difference(p, p_holm)]
    return (f"{said} — lowest after selection: {method_label(low)}, {below} {method_label(nxt)} "
            f"(P({method_label(nxt)} better) {_p_text(p, lo, hi, n)}, p = {p_raw:.2g}, Holm {p_holm:.2g}).")


def _runs_with_condition(held: pd.DataFrame) -> pd.DataFrame:
    frames = [per_run(g.drop(columns=["condition"])).assign(condition=c) for c, g in held.groupby("condition")]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["condition", "method"])


def _row(df: pd.DataFrame, ref: pd.DataFrame, condition: str, method: str, *, is_reference: bool) -> dict[str, Any]:
    row: dict[str, Any] = {"condition": condition, "method": method, "label": method_label(method),
                           "n_runs": len(df)}
    tasks = int(df["episodes"].min()) if "episodes" in df else None
    for metric in ("success_rate_pct", "collision_rate_pct"):
        ci = cell_interval(_by_city(df, metric), tasks=tasks, confidence=CONFIDENCE)
        row[metric], row[f"{metric}_lo"], row[f"{metric}_hi"] = ci.point, ci.low, ci.high
        row.setdefault("estimator", ci.estimator)
        row.setdefault("ci_covers", ci.covers)
    common = sorted(set(df["city"]) & set(ref["city"]))
    names = ("p_better_success", "p_better_success_lo", "p_better_success_hi", "p_better_success_p")
    if is_reference or not common:
        row.update(dict.fromkeys(names, float("nan")), reference_success_pct=float("nan"),
                   smallest_possible_p=float("nan"))
    else:
        row.update(zip(names, _p_better(df, ref, common)))
        row["smallest_possible_p"] = smallest_exact_p([((df["city"] == c).sum(), (ref["city"] == c).sum())
                                                       for c in common])
        row["reference_success_pct"] = cell_interval({c: _by_city(ref, "success_rate_pct")[c] for c in common}).point
    return row


def difference(p_better: float, p_adjusted: float) -> str:
    """:data:`BETTER` / :data:`WORSE` where the family-adjusted p of P(improvement) = 1/2 is at most
    :data:`~unav_core.report.check.verdicts.ALPHA` and P(improvement) lies above / below a coin
    flip, else :data:`NO_DIFFERENCE` (also without a p)."""
    if not (np.isfinite(p_adjusted) and p_adjusted <= ALPHA + 1e-12):
        return NO_DIFFERENCE
    return BETTER if p_better > COIN_FLIP else WORSE if p_better < COIN_FLIP else NO_DIFFERENCE


def _p_text(p: float, lo: float, hi: float, n: int) -> str:
    """P(better) with its interval where there is one, else the point and n."""
    return format_interval(p, lo, hi, n, scale=1, digits=2) if np.isfinite(lo) else f"{p:.2f} (n={n})"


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
        success = format_interval(r["success_rate_pct"], r["success_rate_pct_lo"], r["success_rate_pct_hi"], n,
                                  scale=1)
        return (f"{r['condition']} ({r['label']}): success {success} vs {r['reference_success_pct']:.1f}, P(better) "
                f"{_p_text(r['p_better_success'], r['p_better_success_lo'], r['p_better_success_hi'], n)}, "
                f"p = {r['p_better_success_p']:.2g}, Holm {r['p_better_success_p_holm']:.2g}")

    better, worse = rows[rows["difference"] == BETTER], rows[rows["difference"] == WORSE]
    if len(better):
        best = better.loc[better["p_better_success"].idxmax()]
        return (f"{name} ladder: {best['condition']} beats '{ref}' — {state(best)}; "
                f"{len(better)} of {len(rows)} conditions better, {len(worse)} worse.")
    if len(worse):
        low = worse.loc[worse["p_better_success"].idxmin()]
        return (f"{name} ladder: no condition beats '{ref}' and {low['condition']} loses to it — "
                f"{state(low)}; {len(worse)} of {len(rows)} conditions worse.")
    if int(rows["n_runs"].max()) < MIN_RUNS_PER_CITY:
        return (f"{name} ladder: no finding — fewer than {MIN_RUNS_PER_CITY} runs per city, so no "
                f"test of P(better) than '{ref}' (n={int(rows['n_runs'].min())} runs per condition).")
    closest = rows.loc[rows["p_better_success_p"].astype(float).idxmin()]
    return (f"{name} ladder: no difference found — no condition's Holm-adjusted p of P(better) than '{ref}' "
            f"= {COIN_FLIP:g} is at most {ALPHA:g} over the ladder's {len(rows)} comparisons (closest: "
            f"{state(closest)}); {_detectable(rows)}.")


def _detectable(rows: pd.DataFrame) -> str:
    """What the ladder could have found at its n: the smallest p its exact test can give, Holm-adjusted as
    the first of the family (:func:`~unav_core.study.analysis.stats.smallest_exact_p`)."""
    best = float(rows["smallest_possible_p"].min()) * len(rows)
    n = int(rows["n_runs"].min())
    if best > ALPHA:
        return (f"at n={n} runs per condition no difference of any size could have been found (the exact "
                f"test's smallest p, Holm over {len(rows)}: {min(best, 1.0):.2g} > {ALPHA:g})")
    return (f"at n={n} runs per condition a difference is found only where the runs separate (the exact test's "
            f"smallest p, Holm over {len(rows)}: {best:.2g})")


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


def findings_table(findings: dict[str, str], *, untrained: Sequence[str] = ()) -> pd.DataFrame:
    """One row per ladder (``ladder``, ``finding``, ``trained``: False for the ``untrained`` ladders,
    whose finding says where they run): the sentences notebook 14 ends in, saved as
    ``paper_tables/mechanism_findings`` for the README's results block."""
    if not findings:
        raise ValueError("findings_table: no ladder has a finding")
    return pd.DataFrame({"ladder": list(findings), "finding": list(findings.values()),
                         "trained": [k not in untrained for k in findings]})



HELPS, HURTS = "helps", "hurts"
"""How :func:`components_table` reads a difference: adding the component (or keeping it) raises, or lowers,
held-out success; else :data:`NO_DIFFERENCE`."""


def components_table(one_switch: pd.DataFrame, ladders: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """Each paper component measured both ways: added alone to the engineered model (the one-switch study,
    :func:`~unav_core.study.experiments.fidelity.one_switch_table`) and taken alone out of the as-written
    model (its leave-one-out rung, :func:`~unav_core.study.experiments.mechanisms.leave_one_out_rung`, from
    that ladder's :func:`mechanism_table`).

    ``added_effect_pts`` = variant − engineered and ``kept_effect_pts`` = as written − rung, held-out success
    in points: both the component's own effect, so equal signs mean it acts the same in both contexts. Each
    side's verdict (:data:`HELPS`, :data:`HURTS`, :data:`NO_DIFFERENCE`) is its table's Holm-adjusted rule
    (:func:`difference`), its n the runs per condition; a side without runs says why (``*_status``).
    """
    trained = "variant" in one_switch and "engineered" in set(one_switch["variant"])
    base = one_switch.set_index("variant").loc["engineered"] if trained else None
    rows = []
    for key in (d.key for d in one_switch_deviations()):
        rung = leave_one_out_rung(key)
        row: dict[str, Any] = {"component": key}
        added = one_switch[one_switch["variant"] == key] if trained else pd.DataFrame()
        if base is None or added.empty:
            row.update(added_status="no one-switch runs of this component in this profile")
        else:
            a = added.iloc[0]
            row.update(added_success_pct=a["success_rate_pct"], engineered_success_pct=base["success_rate_pct"],
                       added_effect_pts=a["success_rate_pct"] - base["success_rate_pct"], added_n_runs=a["n_runs"],
                       added_p_holm=a["p_better_success_p_holm"],
                       added=_reading(difference(a["p_better_success"], a["p_better_success_p_holm"]), kept=False),
                       added_status="ok")
        if isinstance(rung, str):
            row.update(left_out_rung="", kept_status=rung)
        else:
            ladder, label = rung[0].key, rung[1].label
            table = ladders.get(ladder)
            hit = table[table["condition"] == label] if table is not None and "condition" in table else pd.DataFrame()
            row["left_out_rung"] = f"{ladder}: {label}"
            if hit.empty:
                row.update(kept_status=(table.attrs.get("header") if table is not None and table.attrs.get("header")
                                        else f"the {ladder} ladder has no runs in this profile"))
            else:
                r = hit.iloc[0]
                row.update(as_written_success_pct=r["reference_success_pct"],
                           left_out_success_pct=r["success_rate_pct"],
                           kept_effect_pts=r["reference_success_pct"] - r["success_rate_pct"], kept_n_runs=r["n_runs"],
                           kept_p_holm=r["p_better_success_p_holm"], kept=_reading(r["difference"], kept=True),
                           kept_status="ok")
        rows.append(row)
    table = pd.DataFrame(rows)
    table.attrs["header"] = ("Each paper component both ways: added alone to the engineered model (one-switch "
                             "study, notebook 07) and taken alone out of the as-written model (its leave-one-out "
                             "rung, this notebook). Effects in points of held-out success, each the component's "
                             "own (variant - engineered; as written - rung); verdicts by each table's "
                             f"Holm-adjusted rule at {ALPHA:g}.")
    return table


def _reading(diff: str, *, kept: bool) -> str:
    """A table's difference as the component's: for a leave-one-out rung, the rung beating the as-written
    model means the component hurts."""
    if diff == NO_DIFFERENCE:
        return NO_DIFFERENCE
    return (HURTS if diff == BETTER else HELPS) if kept else (HELPS if diff == BETTER else HURTS)


def components_sentence(table: pd.DataFrame) -> str:
    """One sentence on :func:`components_table`: per component, each side's effect and verdict, or why it is missing."""
    parts = []
    for _, r in table.iterrows():
        added = (f"added to the engineered model {r['added_effect_pts']:+.1f} pts ({r['added']}, "
                 f"n={int(r['added_n_runs'])})" if r.get("added_status") == "ok" else "no one-switch runs")
        kept = (f"kept in the as-written model {r['kept_effect_pts']:+.1f} pts ({r['kept']}, n={int(r['kept_n_runs'])})"
                if r.get("kept_status") == "ok" else "no leave-one-out runs here")
        parts.append(f"{r['component']}: {added}; {kept}")
    return "Components both ways: " + "; ".join(parts) + "."
