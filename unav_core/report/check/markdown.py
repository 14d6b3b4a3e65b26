"""Render the ``unav check`` report as Markdown: summary, rules, claims, values, bands, portability, provenance."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from ...maps.city_rows import portable_text
from ..provenance import CURRENT
from ..tables import to_markdown
from .inputs import GENERATED_TABLES
from .paths import PathHit
from .verdicts import band_text, rules_text, verdict_summary

CLAIM_COLUMNS = ["id", "claim", "source", "verdict", "support", "holds", "p_holds", "p_holds_holm", "p_fails",
                 "p_fails_holm", "detail"]
"""Columns of :attr:`unav_core.report.check.CheckReport.claims`."""
DEVIATIONS_NAME = "deviations.md"
"""Where the artifact differs from the paper (written beside the report by
``unav_core.report.deviations_*``); the report links it."""


def render_report(values: pd.DataFrame, claims: pd.DataFrame, spec: dict, missing: list[str],
                  outputs: pd.DataFrame, absolute: list[PathHit], generated_dir: Path, expected_dir: Path) -> str:
    """Return the report text: summary, rules, claims, values per table, bands, portability, provenance.

    ``values``, ``claims``, ``missing``, ``outputs`` and ``absolute`` are as in
    :class:`unav_core.report.check.CheckReport`; ``spec`` is the parsed ``claims.yaml``. Folders
    are named relative to the repository.
    """
    status = dict(zip(outputs["output"], outputs["status"]))
    provenance = ", ".join(f"{n} {s}" for s, n in outputs["status"].value_counts().items()) or "no outputs"
    parts = [
        "# Reproduction check against the paper\n",
        f"Generated tables: `{portable_text(str(generated_dir))}`. Paper values, tolerance bands and claims: "
        f"`{portable_text(str(expected_dir))}`. Where this artifact differs from the paper: "
        f"[{DEVIATIONS_NAME}]({DEVIATIONS_NAME}).\n",
        f"**Summary** -- {verdict_summary(values, claims)}.\n",
        f"**Rules** -- {rules_text()}\n",
        f"**Provenance** -- {provenance} (stale: written by other code than the current one; details in the "
        "last section).\n",
        f"**Portability** -- {_portability(absolute)}\n",
    ]
    if missing:
        parts.append("Tables not generated: " + ", ".join(f"`{m}.csv`" for m in missing) + ".\n")
    shown_claims = claims.assign(support=claims["support"].map(_show_support),
                                 **{c: claims[c].map(_show_p) for c in ("p_holds", "p_holds_holm", "p_fails",
                                                                         "p_fails_holm")}).drop(columns="holds")
    parts += ["## Claims\n", to_markdown(shown_claims), "## Values\n"]
    shown = values.assign(**{c: values[c].map(_show) for c in ("paper", "generated", "low", "high")},
                          difference=values["difference"].map(_show_difference),
                          support=values["support"].map(_show_support))
    for name, frame in shown.groupby("table", sort=False):
        table_status = status.get(f"{generated_dir.name}/{name}.csv", CURRENT)
        flag = "" if table_status == CURRENT else f" -- {table_status}"
        parts += [f"### {GENERATED_TABLES[name][0]} (`{name}.csv`){flag}\n", to_markdown(frame.drop(columns="table"))]
    bands = pd.DataFrame([{"metric": m, "band": band_text(t), "why": " ".join(str(t.get("why", "")).split())}
                          for m, t in spec["tolerances"].items()])
    parts += ["## Tolerance bands\n", to_markdown(bands), "## Provenance of the outputs\n", to_markdown(outputs)]
    return "\n".join(parts)


def _portability(absolute: list[PathHit]) -> str:
    if not absolute:
        return "no absolute path in the text outputs."
    by_file: dict[str, list[PathHit]] = {}
    for hit in absolute:
        by_file.setdefault(hit.file, []).append(hit)
    def lines(hits: list[PathHit]) -> str:
        numbers = list(dict.fromkeys(h.line for h in hits))
        return ", ".join(map(str, numbers[:5])) + (" ..." if len(numbers) > 5 else "")
    listed = "; ".join(f"`{f}` lines {lines(hits)} ({len(hits)}, under `{hits[0].root}`)"
                       for f, hits in by_file.items())
    return (f"{len(absolute)} absolute paths in {len(by_file)} output files (they differ on every machine; "
            f"regenerate the outputs): {listed}.")


def _show_support(value: Any) -> str:
    return "" if value is None or pd.isna(value) else f"{100 * value:.0f}%"


def _show_p(value: Any) -> str:
    return "" if value is None or pd.isna(value) else f"{value:.3g}"


def _show_difference(value: Any) -> str:
    return "" if value is None or pd.isna(value) else f"{value:+.2f}"


def _show(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, int | float):
        return f"{value:g}" if abs(value) < 1e5 else f"{value:.0f}"
    return str(value)
