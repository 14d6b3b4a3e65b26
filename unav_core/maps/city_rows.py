"""Per-city tables list all six registry cities: the "no data" rows of cities without road data.

A city without road data here is a row with ``status = "no data"`` and its ``reason`` in every
per-city table, never left out and never given another city's numbers. Reasons name folders
relative to the repository (``../shared/osm``, ``data/fetched``; :func:`portable_text`), so a
table reads the same on every machine.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from itertools import product
from typing import Any

import pandas as pd

from ..cache import REPO_ROOT
from .cities import CITIES, get_city

STATUS_OK = "ok"
STATUS_NO_DATA = "no data"

ABSOLUTE_PATH = r"(?<![\w.:/~\\-])/(?:[\w.\-]+/)+[\w.\-]*"
"""An absolute POSIX path of at least two components (``/work/shared/osm``) that is not part of a
URL or a unit (``km/h``)."""


def portable_text(text: str, *, root: str | os.PathLike = REPO_ROOT) -> str:
    """Rewrite the absolute paths in ``text`` that lie beside the repository ``root`` (under its
    parent folder) relative to ``root``: ``/work/main/data/fetched`` -> ``data/fetched``,
    ``/work/shared/osm`` -> ``../shared/osm``. Other absolute paths are kept.
    """
    root = os.path.abspath(root)
    parent = os.path.dirname(root)

    def relative(match: re.Match) -> str:
        path = match.group(0)
        inside = os.path.commonpath([os.path.abspath(path), parent]) == parent
        return os.path.relpath(path, root) if inside and parent != "/" else path
    return re.sub(ABSOLUTE_PATH, relative, text)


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
                    "reason": portable_text(reasons[city])})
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
