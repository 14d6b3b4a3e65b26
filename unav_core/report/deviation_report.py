"""``paper_tables/deviations.md`` (and ``.csv``): the deviation register as a table, with what each
switch was measured to change.

One row per :data:`~unav_core.study.registry.deviations.DEVIATIONS` entry: what the paper says, what the
artifact does and why, the overrides that restore the paper's reading (or why none can), and the
measured effect from the one-switch study (:func:`unav_core.study.experiments.fidelity.measured_effects`),
"not yet measured" until its runs exist.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from ..study.registry.deviations import DEVIATIONS
from .tables import save_table

NOT_MEASURED = "not yet measured"
OUTSIDE_STUDY = "not measured (not one of the one-switch study's switches)"
NO_SWITCH = "no switch to measure"

FOOTER = ("Restore: run overrides (`--set section.field=value`) on the row's method that give the paper's reading. "
          "Measured effect: the engineered model with that switch alone, from the one-switch study "
          "(`unav_core.study.experiments.fidelity.one_switch_table`; IQM over runs, 95 % CI, P(better) against the "
          "engineered model).")


def register_frame(effects: Mapping[str, str] | None = None) -> pd.DataFrame:
    """The register as a table; ``effects`` maps deviation keys to their measured effect."""
    effects = effects or {}
    unknown = sorted(set(effects) - {d.key for d in DEVIATIONS})
    if unknown:
        raise ValueError(f"measured effects for unknown deviations {unknown}: keys must be register entries")
    rows = []
    for d in DEVIATIONS:
        if d.key in effects:
            effect = effects[d.key]
        else:
            effect = NOT_MEASURED if d.one_switch else OUTSIDE_STUDY if d.restore else NO_SWITCH
        rows.append({"id": d.key, "topic": d.topic, "paper": d.paper, "artifact": d.artifact, "why": d.why,
                     "restore": (f"{d.method}: " + json.dumps(d.restore, sort_keys=True)) if d.restore
                     else d.not_restorable,
                     "in_as_written_model": d.one_switch, "measured_effect": effect})
    return pd.DataFrame(rows)


def write_deviations(out_dir: str | Path, *, effects: Mapping[str, str] | None = None,
                     profile: str | None = None) -> tuple[Path, Path]:
    """Write ``<out_dir>/paper_tables/deviations.csv`` and ``.md`` (with provenance)."""
    return save_table(register_frame(effects), "deviations", out_dir, footer=FOOTER, profile=profile)
