"""Writing result tables: CSV for machines, Markdown for readers, every city always listed.

Every table is saved twice under ``<out_dir>/paper_tables/``: ``<name>.csv`` (the data, read back
by ``unav check``) and ``<name>.md`` (the same rows as a Markdown table, with an optional footer
line such as :data:`ODBL_ATTRIBUTION`, then a provenance line); both files are recorded in
``paper_tables/PROVENANCE.json`` (:mod:`unav_core.report.provenance`). Tables over cities list
all six registry cities in registry order; a city without data is a row with
``status = "no data"`` and its ``reason``. Paths beside the repository in a table's text (a "no
data" reason naming ``/…/shared/osm``) are written relative to it
(:func:`unav_core.maps.city_rows.portable_text`), so no output differs by where the clone sits.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from ...cache import atomic_path, atomic_write_text
from ...maps.city_rows import portable_text
from ..provenance import provenance, provenance_line, record_outputs

ODBL_ATTRIBUTION = "Road data © OpenStreetMap contributors, ODbL 1.0"
"""Footer every table or figure derived from the road data must carry."""



def _portable(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` with every text cell passed through :func:`~unav_core.maps.city_rows.portable_text`."""
    text = [c for c in df.columns if df[c].dtype == object or pd.api.types.is_string_dtype(df[c])]
    return df.assign(**{c: df[c].map(lambda v: portable_text(v) if isinstance(v, str) else v) for c in text})


def save_table(df: pd.DataFrame, name: str, out_dir: str | Path, *, footer: str | None = None,
               header: str | None = None, digits: int = 2, profile: str | None = None) -> tuple[Path, Path]:
    """Write ``df`` to ``<out_dir>/paper_tables/<name>.csv`` and ``.md`` atomically, with provenance.

    Parameters
    ----------
    df
        The table; its index is not written (put keys in columns).
    name
        File stem, e.g. ``"table5_cities"``: letters, digits, ``_`` and ``-`` only.
    out_dir
        Repository root (or any output root); the files go to its ``paper_tables`` folder.
    footer
        Line written under the Markdown table (not into the CSV), e.g. :data:`ODBL_ATTRIBUTION`.
    header
        Text written above the Markdown table (what its columns mean, how its intervals were
        computed); ``df.attrs["header"]`` (set by the table builders) when None.
    digits
        Decimals shown for floats in the Markdown table (the CSV keeps full precision).
    profile
        Study profile the table was computed with, recorded in its provenance.

    Returns
    -------
    tuple of Path
        The CSV and Markdown paths.

    Raises
    ------
    ValueError
        If ``name`` is not a plain file stem or ``df`` has duplicate column names.
    """
    if not name or not all(ch.isalnum() or ch in "_-" for ch in name):
        raise ValueError(f"table name {name!r} must be a plain file stem (letters, digits, '_', '-')")
    if df.columns.duplicated().any():
        dupes = sorted(set(df.columns[df.columns.duplicated()]))
        raise ValueError(f"table {name!r} has duplicate columns {dupes}: rename them before saving")
    folder = Path(out_dir) / "paper_tables"
    csv_path, md_path = folder / f"{name}.csv", folder / f"{name}.md"
    header = header if header is not None else df.attrs.get("header")
    header = portable_text(header) if header else header
    df = _portable(df)
    with atomic_path(csv_path) as tmp:
        df.to_csv(tmp, index=False)
    record = provenance(profile)
    notes = [line for line in (footer, provenance_line(record)) if line]
    top = f"{header}\n\n" if header else ""
    atomic_write_text(md_path, top + to_markdown(df, digits=digits) + "".join(f"\n{line}\n" for line in notes))
    record_outputs([csv_path, md_path], record)
    return csv_path, md_path


def to_markdown(df: pd.DataFrame, *, digits: int = 2) -> str:
    """Return ``df`` as a GitHub Markdown pipe table (missing values shown as an empty cell)."""
    header = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(v, digits) for v in row) + " |")
    return "\n".join(lines) + "\n"


def _cell(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)) or value is pd.NA:
        return ""
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value).replace("|", "\\|").replace("\n", " ")
