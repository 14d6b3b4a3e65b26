"""Compare each value of the paper's tables with the generated one, within its tolerance band."""

from __future__ import annotations

from typing import Any

import pandas as pd

from .check_inputs import lookup
from .verdicts import NO_DATA, NOT_COMPARED, NOT_REPRODUCED, REPRODUCED, band_text, within


def compare_values(spec: dict, expected: dict[str, pd.DataFrame],
                   generated: dict[str, pd.DataFrame | None]) -> pd.DataFrame:
    """One row per value of the paper's tables that ``spec`` compares, with its verdict.

    Columns as :attr:`unav_core.report.check.CheckReport.values`; ``spec`` is the parsed ``claims.yaml``,
    ``expected`` and ``generated`` the tables of :func:`unav_core.report.check_inputs.load_expected` and
    :func:`unav_core.report.check_inputs.load_generated`.
    """
    rows = []
    for name, table in spec["tables"].items():
        keys = table["keys"]
        for _, paper_row in expected[name].iterrows():
            where = {k: paper_row[k] for k in keys}
            for column, mapping in table["columns"].items():
                paper = paper_row[column]
                if pd.isna(paper):
                    continue
                gen, why = lookup(generated[name], name, where, mapping["generated"])
                base = {"table": name, "row": " / ".join(where.values()), "column": column, "paper": paper,
                        "generated": gen}
                rows.append(base | _value_verdict(paper, gen, why, mapping, spec["tolerances"]))
    return pd.DataFrame(rows, columns=["table", "row", "column", "paper", "generated", "difference", "band",
                                       "verdict", "note"])


def _value_verdict(paper: Any, gen: float | None, why: str, mapping: dict, tolerances: dict) -> dict:
    tol_name = mapping.get("tolerance")
    if tol_name is None:
        return {"difference": None, "band": "", "verdict": NOT_COMPARED,
                "note": f"{mapping['generated']}: {mapping['why']}"}
    if gen is None:
        return {"difference": None, "band": band_text(tolerances[tol_name]), "verdict": NO_DATA, "note": why}
    inside, band = within(gen, float(paper), tolerances[tol_name])
    return {"difference": gen - float(paper), "band": band,
            "verdict": REPRODUCED if inside else NOT_REPRODUCED, "note": ""}
