"""Read and validate the inputs of ``unav check``: the paper's expected tables and claims, and the generated tables.

The expected side is ``claims.yaml`` (tolerance bands, which columns of which tables are compared,
the claims) and the paper's CSV tables beside it; the generated side is the ``<table>.csv`` files
of :data:`GENERATED_TABLES`, whose schemas are given in :mod:`unav_core.report.check`. A malformed
input raises :class:`CheckInputError`; :func:`lookup` reads one generated value or says why there
is none.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pandas as pd
import yaml

from ...maps.cities import CITIES
from ...maps.city_rows import STATUS_NO_DATA, portable_text
from ...study.registry.methods import METHODS
from ..tables.study_tables import STATUS_NOT_TRAINED

GENERATED_TABLES: dict[str, tuple[str, tuple[str, ...]]] = {
    "table2_dataset": ("Table 2", ("city",)),
    "table5_cities": ("Table 5", ("city",)),
    "table6_baselines": ("Table 6", ("method",)),
    "table7_city_methods": ("Table 7", ("city", "method")),
    "table8_ablation": ("Table 8", ("method",)),
    "generalization": ("cross-city generalization", ("city",)),
}
"""Generated table name -> (what it reproduces, its key columns); schemas in :mod:`unav_core.report.check`."""

_KEY_VALUES = {"city": {c.key for c in CITIES}, "method": set(METHODS)}
_RULE_FIELDS = {
    "value": ("subject", "metric", "paper", "tolerance"),
    "order": ("metric", "order"),
    "extreme": ("metric", "which", "among", "expect"),
    "compare": ("metric", "subject", "relation", "others"),
    "groups": ("metric", "lower", "higher"),
    "threshold": ("metric", "at_least"),
}


def _known_tables() -> str:
    return ", ".join(GENERATED_TABLES)


class CheckInputError(ValueError):
    """An expected or generated table is malformed; the message names the file and the fix."""


def load_expected(folder: Path) -> tuple[dict, dict[str, pd.DataFrame]]:
    """Return the parsed ``claims.yaml`` of ``folder`` and the paper's tables it compares, by name.

    Raises
    ------
    CheckInputError
        If ``claims.yaml`` or a table it lists is missing or malformed, or a claim is incomplete.
    """
    claims_file = folder / "claims.yaml"
    if not claims_file.is_file():
        raise CheckInputError(f"{claims_file}: missing; the paper's claims and tolerances must be there")
    spec = yaml.safe_load(claims_file.read_text(encoding="utf-8"))
    for section in ("tolerances", "tables", "claims"):
        if not isinstance(spec, dict) or section not in spec:
            raise CheckInputError(f"{claims_file}: no '{section}' section")
    for name, tol in spec["tolerances"].items():
        _validate_tolerance(name, tol, claims_file)
    expected = {}
    for name, table in spec["tables"].items():
        if name not in GENERATED_TABLES:
            raise CheckInputError(f"{claims_file}: table {name!r} is not one of {_known_tables()}")
        if tuple(table["keys"]) != GENERATED_TABLES[name][1]:
            raise CheckInputError(f"{claims_file}: table {name!r} must have keys {list(GENERATED_TABLES[name][1])}")
        path = folder / f"{name}.csv"
        if not path.is_file():
            raise CheckInputError(f"{path}: missing, but {claims_file.name} lists table {name!r}")
        frame = _read_csv(path, table["keys"])
        for column, mapping in table["columns"].items():
            if column not in frame:
                raise CheckInputError(f"{path}: no column {column!r} (listed in {claims_file.name})")
            tol = mapping.get("tolerance")
            if tol is not None and tol not in spec["tolerances"]:
                raise CheckInputError(f"{claims_file}: {name}.{column} uses unknown tolerance {tol!r}")
            if tol is None and not mapping.get("why"):
                raise CheckInputError(f"{claims_file}: {name}.{column} has neither a tolerance nor a 'why'")
        expected[name] = frame
    for claim in spec["claims"]:
        _validate_claim(claim, spec, claims_file)
    return spec, expected


def _validate_tolerance(name: str, tol: dict, claims_file: Path) -> None:
    where = f"{claims_file}: tolerance {name!r}"
    kinds = [k for k in ("abs", "rel", "binomial") if isinstance(tol, dict) and k in tol]
    if len(kinds) != 1:
        raise CheckInputError(f"{where}: give exactly one of abs, rel or binomial (found {kinds or 'none'})")
    if kinds == ["binomial"]:
        spec = tol["binomial"]
        if not (isinstance(spec, dict) and float(spec.get("n", 0)) > 0 and float(spec.get("rounding", -1)) >= 0):
            raise CheckInputError(f"{where}: binomial needs n > 0 (episodes) and rounding >= 0 (points), "
                                  f"got {spec!r}")
        if tol.get("unit") != "percentage points":
            raise CheckInputError(f"{where}: a binomial band is for rates; set unit: percentage points")
    elif float(tol[kinds[0]]) < 0:
        raise CheckInputError(f"{where}: {kinds[0]} must be >= 0")


def _validate_claim(claim: dict, spec: dict, claims_file: Path) -> None:
    where = f"{claims_file}: claim {claim.get('id', '?')!r}"
    rule = claim.get("rule")
    if rule not in _RULE_FIELDS:
        raise CheckInputError(f"{where}: rule {rule!r} is not one of {', '.join(_RULE_FIELDS)}")
    needed = ("id", "text", "source", "table", "key", *_RULE_FIELDS[rule])
    absent = [f for f in needed if f not in claim]
    if absent:
        raise CheckInputError(f"{where}: missing fields {absent}")
    if claim["table"] not in GENERATED_TABLES:
        raise CheckInputError(f"{where}: table {claim['table']!r} is not one of {_known_tables()}")
    keys = GENERATED_TABLES[claim["table"]][1]
    if {claim["key"], *([claim["group"]] if claim.get("group") else [])} != set(keys):
        raise CheckInputError(f"{where}: key (and group) must be the keys of {claim['table']}: {list(keys)}")
    if rule == "value" and claim["tolerance"] not in spec["tolerances"]:
        raise CheckInputError(f"{where}: unknown tolerance {claim['tolerance']!r}")
    if rule == "extreme" and claim["which"] not in ("max", "min"):
        raise CheckInputError(f"{where}: which must be 'max' or 'min'")
    if rule == "compare" and claim["relation"] not in ("<", ">"):
        raise CheckInputError(f"{where}: relation must be '<' or '>'")
    known = _KEY_VALUES.get(claim["key"])
    named = [claim.get("subject"), *claim.get("order", []), *claim.get("among", []), *claim.get("expect", []),
             *claim.get("others", []), *claim.get("lower", []), *claim.get("higher", [])]
    unknown = [k for k in named if k is not None and known is not None and k not in known]
    if unknown:
        raise CheckInputError(f"{where}: unknown {claim['key']} keys {unknown}")


def _read_csv(path: Path, keys: Sequence[str]) -> pd.DataFrame:
    try:
        frame = pd.read_csv(path, dtype={k: str for k in keys})
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise CheckInputError(f"{path}: not a readable CSV table ({exc})") from None
    absent = [k for k in keys if k not in frame]
    if absent:
        raise CheckInputError(f"{path}: key columns {absent} missing; the table must have columns "
                              f"{list(keys)}")
    for k in keys:
        frame[k] = frame[k].str.strip()
        known = _KEY_VALUES.get(k)
        bad = sorted(set(frame[k]) - known) if known is not None else []
        if bad:
            raise CheckInputError(f"{path}: unknown {k} values {bad}; use the registry keys "
                                  f"({', '.join(sorted(known))})")
    dupes = frame[frame.duplicated(list(keys), keep=False)]
    if len(dupes):
        rows = sorted({", ".join(map(str, r)) for r in dupes[list(keys)].itertuples(index=False)})
        raise CheckInputError(f"{path}: repeated rows for {list(keys)} = {rows}; keep one row per key")
    return frame


def load_generated(path: Path) -> pd.DataFrame | None:
    """Return the generated table at ``path`` (None when it does not exist), its file name in ``attrs["file"]``.

    Raises
    ------
    CheckInputError
        If a key column is missing or repeats a key, or a percentage lies outside 0-100.
    """
    if not path.is_file():
        return None
    keys = list(GENERATED_TABLES[path.stem][1])
    frame = _read_csv(path, keys)
    frame.attrs["file"] = path.name
    for column in frame.columns:
        if column.endswith("_pct") and pd.api.types.is_numeric_dtype(frame[column]):
            bad = frame[column][(frame[column] < 0) | (frame[column] > 100)]
            if len(bad):
                raise CheckInputError(f"{path}: column {column!r} has values {bad.tolist()} outside 0-100; "
                                      "write rates as percentages")
    return frame


def lookup(table: pd.DataFrame | None, name: str, where: dict[str, str],
           column: str) -> tuple[float | None, str]:
    """Return (value, '') or (None, why there is no value) for one generated cell."""
    if table is None:
        return None, f"{name}.csv not generated"
    file = table.attrs["file"]
    mask = pd.Series(True, index=table.index)
    for k, v in where.items():
        mask &= table[k] == v
    label = ", ".join(f"{k}={v}" for k, v in where.items())
    if not mask.any():
        return None, f"no row {label} in {file}"
    row = table[mask].iloc[0]
    status = str(row.get("status", "")).strip()
    if status in (STATUS_NO_DATA, STATUS_NOT_TRAINED):
        reason = row.get("reason")
        return None, portable_text(reason) if isinstance(reason, str) and reason else f"row {label} marked {status}"
    if column not in table:
        return None, f"no column {column!r} in {file}"
    value = pd.to_numeric(row[column], errors="coerce")
    if pd.isna(value):
        return None, f"{column} empty for {label} in {file}"
    return float(value), ""
