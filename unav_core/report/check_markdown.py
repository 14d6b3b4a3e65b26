"""Render the ``unav check`` report as Markdown: summary, claims, values, tolerance bands, provenance."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from .check_inputs import GENERATED_TABLES
from .provenance import CURRENT
from .tables import to_markdown
from .verdicts import band_text, verdict_summary


def render_report(values: pd.DataFrame, claims: pd.DataFrame, spec: dict, missing: list[str],
                  outputs: pd.DataFrame, generated_dir: Path, expected_dir: Path) -> str:
    """Return the report text: summary, claims, values per table, tolerance bands, output provenance.

    ``values``, ``claims``, ``missing`` and ``outputs`` are as in :class:`unav_core.report.check.CheckReport`;
    ``spec`` is the parsed ``claims.yaml``.
    """
    status = dict(zip(outputs["output"], outputs["status"]))
    provenance = ", ".join(f"{n} {s}" for s, n in outputs["status"].value_counts().items()) or "no outputs"
    parts = [
        "# Reproduction check against the paper\n",
        f"Generated tables: `{generated_dir}`. Paper values, tolerance bands and claims: `{expected_dir}`.",
        "Verdicts: reproduced (inside the band / the claim holds), not reproduced, no data "
        "(not generated, or no data for the city), not compared (the paper gives a label or no unit).\n",
        f"**Summary** -- {verdict_summary(values, claims)}.\n",
        f"**Provenance** -- {provenance} (stale: written by other code than the current one; details in the "
        "last section).\n",
    ]
    if missing:
        parts.append("Tables not generated: " + ", ".join(f"`{m}.csv`" for m in missing) + ".\n")
    parts += ["## Claims\n", to_markdown(claims), "## Values\n"]
    shown = values.assign(paper=values["paper"].map(_show), generated=values["generated"].map(_show),
                          difference=values["difference"].map(_show_difference))
    for name, frame in shown.groupby("table", sort=False):
        table_status = status.get(f"{generated_dir.name}/{name}.csv", CURRENT)
        flag = "" if table_status == CURRENT else f" -- {table_status}"
        parts += [f"### {GENERATED_TABLES[name][0]} (`{name}.csv`){flag}\n", to_markdown(frame.drop(columns="table"))]
    bands = pd.DataFrame([{"metric": m, "band": band_text(t), "why": " ".join(str(t.get("why", "")).split())}
                          for m, t in spec["tolerances"].items()])
    parts += ["## Tolerance bands\n", to_markdown(bands), "## Provenance of the outputs\n", to_markdown(outputs)]
    return "\n".join(parts)


def _show_difference(value: Any) -> str:
    return "" if value is None or pd.isna(value) else f"{value:+.2f}"


def _show(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, int | float):
        return f"{value:g}" if abs(value) < 1e5 else f"{value:.0f}"
    return str(value)
