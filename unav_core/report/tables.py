"""Writing result tables: CSV for machines, Markdown for readers, every city always listed.

Every table is saved twice under ``<out_dir>/paper_tables/``: ``<name>.csv`` (the data, read back
by ``unav check``) and ``<name>.md`` (the same rows as a Markdown table, with an optional footer
line such as :data:`ODBL_ATTRIBUTION`, then a provenance line); both files are recorded in
``paper_tables/PROVENANCE.json`` (:mod:`unav_core.report.provenance`). Tables over cities list
all six registry cities in registry order; a city without data is a row with
``status = "no data"`` and its ``reason``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from itertools import product
from pathlib import Path
from typing import Any

import pandas as pd

from ..cache import atomic_path, atomic_write_text
from ..maps.cities import CITIES, get_city
from .provenance import provenance, provenance_line, record_outputs

ODBL_ATTRIBUTION = "Road data © OpenStreetMap contributors, ODbL 1.0"
"""Footer every table or figure derived from the road data must carry."""

STATUS_OK = "ok"
STATUS_NO_DATA = "no data"


def save_table(df: pd.DataFrame, name: str, out_dir: str | Path, *, footer: str | None = None,
               digits: int = 2, profile: str | None = None) -> tuple[Path, Path]:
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
    with atomic_path(csv_path) as tmp:
        df.to_csv(tmp, index=False)
    record = provenance(profile)
    notes = [line for line in (footer, provenance_line(record)) if line]
    atomic_write_text(md_path, to_markdown(df, digits=digits) + "".join(f"\n{line}\n" for line in notes))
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


def no_data_rows(reasons: Mapping[str, str], columns: Sequence[str], *, key: str = "city",
                 per: Mapping[str, Sequence[Any]] | None = None) -> pd.DataFrame:
    """Return the "no data" rows of the cities in ``reasons``, in registry order.

    Parameters
    ----------
    reasons
        City key -> why it has no data (e.g. the message of a ``NoDataError``).
    columns
        All columns of the table; those other than ``key``, ``per``'s keys, ``status`` and
        ``reason`` are left empty (NaN).
    key
        Column that holds the city key.
    per
        Further key columns and their values: one row per city and combination,
        e.g. ``{"method": ["astar", "proposed"]}`` for a city x method table.

    Raises
    ------
    ValueError
        If a key in ``reasons`` is not a registry city.
    """
    cities = _registry_order(reasons)
    per = dict(per or {})
    order = list(dict.fromkeys([*columns, key, *per, "status", "reason"]))
    rows = []
    for city, *combo in product(cities, *per.values()):
        row = dict.fromkeys(order, math.nan)
        row.update({key: city, **dict(zip(per, combo, strict=True)), "status": STATUS_NO_DATA,
                    "reason": reasons[city]})
        rows.append(row)
    return pd.DataFrame(rows, columns=order)


def complete_cities(df: pd.DataFrame, reasons: Mapping[str, str], *, key: str = "city",
                    per: Mapping[str, Sequence[Any]] | None = None) -> pd.DataFrame:
    """Return ``df`` with "no data" rows for ``reasons``'s cities, sorted into registry order.

    Rows of ``df`` get ``status = "ok"`` (unless they already have a status) and an empty reason.
    The sort is stable, so rows of one city keep their order.

    Raises
    ------
    ValueError
        If a city appears both in ``df`` and in ``reasons``, or is not a registry city.
    """
    both = sorted(set(df[key]) & set(reasons))
    if both:
        raise ValueError(f"cities {both} have rows and a no-data reason; give each city one or the other")
    ok = df.copy()
    if "status" not in ok:
        ok["status"] = STATUS_OK
    if "reason" not in ok:
        ok["reason"] = ""
    missing = no_data_rows(reasons, list(ok.columns), key=key, per=per)
    frames = [f for f in (ok, missing) if len(f)]
    out = pd.concat(frames, ignore_index=True) if frames else ok
    rank = {c: i for i, c in enumerate(_registry_order(set(out[key])))}
    return out.sort_values(key, key=lambda s: s.map(rank), kind="stable").reset_index(drop=True)


def _registry_order(keys) -> list[str]:
    """Return ``keys`` in registry order; each must be a registry key exactly (lower case)."""
    keys = set(keys)
    for k in keys:
        if get_city(k).key != k:
            raise ValueError(f"city {k!r} must be written as its registry key {get_city(k).key!r}")
    return [c.key for c in CITIES if c.key in keys]
