"""``unav check``: compare the generated tables with the paper's, value by value and claim by claim.

The paper's values, tolerance bands and claims are read from ``paper_tables/expected/`` (CSV files
and ``claims.yaml``); nothing else in the code knows them. The generated tables are read from
``paper_tables/``, written by the notebooks with :func:`unav_core.report.tables.save_table`.

Generated tables (the contract for the notebooks)
--------------------------------------------------
All rates are percentages 0-100 (not fractions); lengths in metres; episodes are training
episodes. Tables over cities list all six registry cities (``city`` = registry key) with
``status`` (``"ok"`` | ``"no data"``) and ``reason``; a ``"no data"`` row gives "no data"
verdicts. Further columns (confidence intervals, labels, ...) are allowed and ignored.

``table2_dataset.csv`` (Table 2)
    ``city, status, reason, nodes, edges`` -- nodes and undirected road segments (a two-way road
    counts once) of the compiled study-area graph.
``table5_cities.csv`` (Table 5, proposed method per city)
    ``city, status, reason, success_rate_pct, collision_rate_pct, path_length_m, convergence_episodes``
``table6_baselines.csv`` (Table 6, all cities pooled)
    ``method, label, success_rate_pct, collision_rate_pct, path_length_m, convergence_episodes``
    -- ``method`` a key of :data:`unav_core.study.methods.METHODS`, one row per method of
    ``methods_in("table6")``; ``convergence_episodes`` empty for planners.
``table7_city_methods.csv`` (Table 7)
    ``city, method, label, status, reason, success_rate_pct, collision_rate_pct, path_length_m``
    -- one row per city and method (at least astar, ppo, ppo_lstm, proposed).
``table8_ablation.csv`` (Table 8)
    ``method, label, success_rate_pct, collision_rate_pct, convergence_episodes`` -- one row per
    method of ``methods_in("table8")`` (``proposed`` is the full model).
``generalization.csv`` (leave-one-city-out; no table in the paper, checked by a claim)
    ``city, status, reason, seen_success_rate_pct, success_rate_pct, generalization_score``
    -- ``city`` the held-out city, ``success_rate_pct`` its success rate when unseen,
    ``generalization_score`` = unseen / seen success rate.

Verdicts
--------
Values: ``reproduced`` (inside the tolerance band of ``claims.yaml``), ``not reproduced``,
``no data`` (table, row or value missing, or the row marked "no data"), ``not compared`` (the
paper gives a qualitative label or no unit; a claim checks it instead). Claims: ``reproduced``,
``not reproduced``, ``no data``. Claims over methods need every method they name; claims over
cities are judged on the cities with data and say which those were.

Provenance
----------
Every file in ``paper_tables/`` and ``figures/`` is listed with its status from the folder's
``PROVENANCE.json`` (:mod:`unav_core.report.provenance`): ``current``, ``stale`` (written by
code whose library digest differs from the current one), ``modified after writing`` (its bytes
differ from the recorded ones) or ``unknown provenance`` (no record). With ``strict``, a compared
table that is not current fails the check.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from ..cache import REPO_ROOT, atomic_write_text
from ..maps.cities import CITIES
from ..maps.city_rows import STATUS_NO_DATA
from ..study.methods import METHODS
from ..study.versioning import code_version
from .provenance import CURRENT, PROVENANCE_FILE, commit_text, output_status, read_provenance
from .tables import to_markdown

DEFAULT_TABLES_DIR = REPO_ROOT / "paper_tables"
DEFAULT_EXPECTED_DIR = DEFAULT_TABLES_DIR / "expected"
REPORT_NAME = "check_report.md"

GENERATED_TABLES: dict[str, tuple[str, tuple[str, ...]]] = {
    "table2_dataset": ("Table 2", ("city",)),
    "table5_cities": ("Table 5", ("city",)),
    "table6_baselines": ("Table 6", ("method",)),
    "table7_city_methods": ("Table 7", ("city", "method")),
    "table8_ablation": ("Table 8", ("method",)),
    "generalization": ("cross-city generalization", ("city",)),
}
"""Generated table name -> (what it reproduces, its key columns); schemas in the module docstring."""

REPRODUCED, NOT_REPRODUCED, NO_DATA, NOT_COMPARED = "reproduced", "not reproduced", "no data", "not compared"
VERDICTS = (REPRODUCED, NOT_REPRODUCED, NO_DATA, NOT_COMPARED)
_NOT_OUTPUTS = {PROVENANCE_FILE, REPORT_NAME}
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


@dataclass
class CheckReport:
    """Outcome of :func:`run_check`.

    Parameters
    ----------
    values
        One row per compared paper value: ``table, row, column, paper, generated, difference,
        band, verdict, note``.
    claims
        One row per claim: ``id, claim, source, verdict, detail``.
    missing_tables
        Generated tables that do not exist.
    outputs
        One row per file of ``paper_tables/`` and ``figures/``: ``output, status, commit, profile,
        date, detail`` (status from :func:`unav_core.report.provenance.output_status`).
    strict
        Whether :attr:`exit_code` fails on anything not reproduced.
    markdown
        The report text (also written to ``check_report.md``).
    path
        Where the report was written.
    """

    values: pd.DataFrame
    claims: pd.DataFrame
    missing_tables: list[str]
    outputs: pd.DataFrame
    strict: bool
    markdown: str
    path: Path

    @property
    def exit_code(self) -> int:
        """0, or 1 with ``strict`` when a value or claim is not reproduced, or a compared table is
        missing or not current."""
        names = self.outputs["output"].str.rsplit("/", n=1).str[-1]
        compared = names.isin([f"{t}.csv" for t in GENERATED_TABLES])
        failed = (self.values["verdict"] == NOT_REPRODUCED).any() or (
            self.claims["verdict"] == NOT_REPRODUCED).any() or bool(self.missing_tables) or (
            self.outputs.loc[compared, "status"] != CURRENT).any()
        return int(self.strict and failed)

    def counts(self) -> dict[str, dict[str, int]]:
        """Return verdict counts for ``"values"`` and ``"claims"`` and status counts for ``"outputs"``."""
        return {"values": self.values["verdict"].value_counts().to_dict(),
                "claims": self.claims["verdict"].value_counts().to_dict(),
                "outputs": self.outputs["status"].value_counts().to_dict()}

    def provenance_summary(self) -> str:
        """Output status counts, then one line per status other than current naming its outputs."""
        counts = self.outputs["status"].value_counts()
        text = "provenance: " + (", ".join(f"{n} {status}" for status, n in counts.items()) or "no outputs")
        for status, frame in self.outputs[self.outputs["status"] != CURRENT].groupby("status", sort=False):
            text += f"\n  {status}: " + ", ".join(frame["output"])
        return text

    def _repr_markdown_(self) -> str:
        return self.markdown


def compare_tables(generated_dir: str | Path = DEFAULT_TABLES_DIR, expected_dir: str | Path = DEFAULT_EXPECTED_DIR
                   ) -> tuple[pd.DataFrame, pd.DataFrame, list[str], dict]:
    """Compare the generated tables with the paper's without writing anything.

    Returns
    -------
    tuple
        ``(values, claims, missing_tables, spec)`` as in :class:`CheckReport`; ``spec`` is the
        parsed ``claims.yaml``.

    Raises
    ------
    CheckInputError
        As :func:`run_check`.
    """
    generated_dir, expected_dir = Path(generated_dir), Path(expected_dir)
    spec, expected = _load_expected(expected_dir)
    generated = {name: _load_generated(generated_dir / f"{name}.csv") for name in GENERATED_TABLES}
    values = _compare_values(spec, expected, generated)
    claims = pd.DataFrame([_judge_claim(c, generated, spec["tolerances"]) for c in spec["claims"]],
                          columns=["id", "claim", "source", "verdict", "detail"])
    missing = [name for name, table in generated.items() if table is None]
    return values, claims, missing, spec


def verdict_summary(values: pd.DataFrame, claims: pd.DataFrame) -> str:
    """E.g. ``"values: 9 reproduced, 20 not reproduced; claims: 5 reproduced, 12 not reproduced"``."""
    parts = []
    for what, frame in (("values", values), ("claims", claims)):
        counts = frame["verdict"].value_counts()
        parts.append(f"{what}: " + (", ".join(f"{counts[v]} {v}" for v in VERDICTS if v in counts) or "none"))
    return "; ".join(parts)


def run_check(generated_dir: str | Path = DEFAULT_TABLES_DIR,
              expected_dir: str | Path = DEFAULT_EXPECTED_DIR, *, strict: bool = False,
              report_path: str | Path | None = None, echo: bool = True,
              figures_dir: str | Path | None = None) -> CheckReport:
    """Compare the generated tables with the paper's, list every output's provenance, write the report.

    Parameters
    ----------
    generated_dir
        Folder with the generated ``<table>.csv`` files (``paper_tables/``).
    expected_dir
        Folder with the paper's tables and ``claims.yaml`` (``paper_tables/expected/``).
    strict
        Make :attr:`CheckReport.exit_code` non-zero when anything is not reproduced or missing.
    report_path
        Where to write the Markdown report; ``<generated_dir>/check_report.md`` by default.
    echo
        Print the report.
    figures_dir
        Folder of the generated figures, listed with their provenance; ``figures/`` beside
        ``generated_dir`` by default (skipped when absent).

    Raises
    ------
    CheckInputError
        If an expected file is malformed, a generated table lacks a key column, repeats a key or
        has a percentage outside 0-100, or a provenance file is malformed. A missing generated
        table is not an error: its values get "no data" verdicts.
    """
    generated_dir, expected_dir = Path(generated_dir), Path(expected_dir)
    values, claims, missing, spec = compare_tables(generated_dir, expected_dir)
    figures_dir = Path(figures_dir) if figures_dir is not None else generated_dir.parent / "figures"
    outputs = output_provenance([generated_dir, figures_dir])
    path = Path(report_path) if report_path is not None else generated_dir / REPORT_NAME
    markdown = _render(values, claims, spec, missing, outputs, generated_dir, expected_dir)
    atomic_write_text(path, markdown)
    if echo:
        print(markdown)
    return CheckReport(values, claims, missing, outputs, strict, markdown, path)


def output_provenance(folders: Sequence[Path]) -> pd.DataFrame:
    """One row per output file in ``folders`` (missing folders skipped) with its provenance status.

    Raises
    ------
    CheckInputError
        If a folder's provenance file is malformed.
    """
    library = code_version()
    rows = []
    for folder in (f for f in folders if f.is_dir()):
        try:
            records = read_provenance(folder)
        except ValueError as exc:
            raise CheckInputError(str(exc)) from None
        for path in sorted(folder.iterdir()):
            if not path.is_file() or path.name in _NOT_OUTPUTS or path.name.startswith("."):
                continue
            record = records.get(path.name)
            status, detail = output_status(path, record, library)
            record = record or {}
            rows.append({"output": f"{folder.name}/{path.name}", "status": status,
                         "commit": commit_text(record) if record else "", "profile": record.get("profile") or "",
                         "date": record.get("date") or "", "detail": detail})
    return pd.DataFrame(rows, columns=["output", "status", "commit", "profile", "date", "detail"])


def main_check(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``unav check``; returns the process exit code (2 on malformed input)."""
    parser = argparse.ArgumentParser(prog="unav check", description="compare the generated tables with "
                                     "the paper's, value by value and claim by claim")
    parser.add_argument("--tables", type=Path, default=DEFAULT_TABLES_DIR, help="generated tables folder")
    parser.add_argument("--expected", type=Path, default=DEFAULT_EXPECTED_DIR, help="paper's tables folder")
    parser.add_argument("--figures", type=Path, default=None, help="generated figures folder "
                        "(default: figures/ beside TABLES)")
    parser.add_argument("--report", type=Path, default=None,
                        help="report path (default: TABLES/check_report.md)")
    parser.add_argument("--strict", action="store_true",
                        help="exit 1 if anything is not reproduced, or a table is missing or not current")
    args = parser.parse_args(argv)
    try:
        report = run_check(args.tables, args.expected, strict=args.strict, report_path=args.report,
                           figures_dir=args.figures)
    except CheckInputError as exc:
        print(f"unav check: {exc}", file=sys.stderr)
        return 2
    print(report.provenance_summary(), file=sys.stderr)
    print(f"report written to {report.path}", file=sys.stderr)
    return report.exit_code


# ---------------------------------------------------------------------------------------- loading

def _load_expected(folder: Path) -> tuple[dict, dict[str, pd.DataFrame]]:
    claims_file = folder / "claims.yaml"
    if not claims_file.is_file():
        raise CheckInputError(f"{claims_file}: missing; the paper's claims and tolerances must be there")
    spec = yaml.safe_load(claims_file.read_text(encoding="utf-8"))
    for section in ("tolerances", "tables", "claims"):
        if not isinstance(spec, dict) or section not in spec:
            raise CheckInputError(f"{claims_file}: no '{section}' section")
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


def _load_generated(path: Path) -> pd.DataFrame | None:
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


def _lookup(table: pd.DataFrame | None, name: str, where: dict[str, str],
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
    if str(row.get("status", "")).strip() == STATUS_NO_DATA:
        reason = row.get("reason")
        return None, str(reason) if isinstance(reason, str) and reason else f"row {label} marked no data"
    if column not in table:
        return None, f"no column {column!r} in {file}"
    value = pd.to_numeric(row[column], errors="coerce")
    if pd.isna(value):
        return None, f"{column} empty for {label} in {file}"
    return float(value), ""


# ---------------------------------------------------------------------------------------- values

def _compare_values(spec: dict, expected: dict[str, pd.DataFrame],
                    generated: dict[str, pd.DataFrame | None]) -> pd.DataFrame:
    rows = []
    for name, table in spec["tables"].items():
        keys = table["keys"]
        for _, paper_row in expected[name].iterrows():
            where = {k: paper_row[k] for k in keys}
            for column, mapping in table["columns"].items():
                paper = paper_row[column]
                if pd.isna(paper):
                    continue
                gen, why = _lookup(generated[name], name, where, mapping["generated"])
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
        return {"difference": None, "band": _band_text(tolerances[tol_name]), "verdict": NO_DATA, "note": why}
    inside, band = _within(gen, float(paper), tolerances[tol_name])
    return {"difference": gen - float(paper), "band": band,
            "verdict": REPRODUCED if inside else NOT_REPRODUCED, "note": ""}


def _within(value: float, paper: float, tol: dict) -> tuple[bool, str]:
    width = tol["abs"] if "abs" in tol else tol["rel"] * abs(paper)
    return abs(value - paper) <= width + 1e-9, _band_text(tol)


def _band_text(tol: dict) -> str:
    if "abs" in tol:
        return f"±{tol['abs']:g} pp" if tol.get("unit") == "percentage points" else f"±{tol['abs']:g}"
    return f"±{100 * tol['rel']:g}%"


# ---------------------------------------------------------------------------------------- claims

def _judge_claim(claim: dict, generated: dict[str, pd.DataFrame | None], tolerances: dict) -> dict:
    table = generated[claim["table"]]
    if claim["rule"] == "value":
        claim = claim | {"band": tolerances[claim["tolerance"]]}
    if table is None:
        verdict, detail = NO_DATA, f"{claim['table']}.csv not generated"
    else:
        verdict, detail = _RULES[claim["rule"]](claim, table)
    if claim.get("note"):
        detail = f"{detail} (reading: {claim['note']})"
    return {"id": claim["id"], "claim": claim["text"], "source": claim["source"], "verdict": verdict,
            "detail": detail}


def _values(claim: dict, table: pd.DataFrame | None, keys: Sequence[str], *, group: str | None = None
            ) -> tuple[dict[str, float], dict[str, str]]:
    """Return the metric of each key that has one, and why the others have none."""
    found, missing = {}, {}
    for k in keys:
        where = {claim["key"]: k} | ({claim["group"]: group} if group is not None else {})
        value, why = _lookup(table, claim["table"], where, claim["metric"])
        if value is None:
            missing[k] = why
        else:
            found[k] = value
    return found, missing


def _fmt(values: dict[str, float]) -> str:
    return ", ".join(f"{k} {_num(v)}" for k, v in values.items())


def _num(v: float) -> str:
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:.2f}"


def _no_data(missing: dict[str, str]) -> tuple[str, str]:
    return NO_DATA, "; ".join(f"{k}: {why}" for k, why in missing.items())


def _rule_value(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, [claim["subject"]])
    if missing:
        return _no_data(missing)
    gen = found[claim["subject"]]
    inside, band = _within(gen, float(claim["paper"]), claim["band"])
    return (REPRODUCED if inside else NOT_REPRODUCED,
            f"generated {_num(gen)} vs paper {claim['paper']} "
            f"(difference {gen - claim['paper']:+.2f}, band {band})")


def _rule_order(claim: dict, table) -> tuple[str, str]:
    if claim.get("group") is None:
        return _order_once(claim, table, None)
    results = {g: _order_once(claim, table, g) for g in dict.fromkeys(table[claim["group"]])}
    checked = {g: r for g, r in results.items() if r[0] != NO_DATA}
    if not checked:
        return NO_DATA, "no " + claim["group"] + " has all values"
    failed = {g: r[1] for g, r in checked.items() if r[0] == NOT_REPRODUCED}
    skipped = sorted(set(results) - set(checked))
    note = f"checked {', '.join(checked)}" + (f"; no data for {', '.join(skipped)}" if skipped else "")
    if failed:
        return NOT_REPRODUCED, note + "; fails in " + "; ".join(f"{g}: {d}" for g, d in failed.items())
    return REPRODUCED, note


def _order_once(claim: dict, table, group: str | None) -> tuple[str, str]:
    found, missing = _values(claim, table, claim["order"], group=group)
    if missing:
        return _no_data(missing)
    seq = [found[k] for k in claim["order"]]
    holds = all(a > b for a, b in zip(seq, seq[1:], strict=False))
    return (REPRODUCED if holds else NOT_REPRODUCED), _fmt(found)


def _rule_extreme(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, claim["among"])
    lacking = {k: missing[k] for k in claim["expect"] if k in missing}
    if lacking:
        return _no_data(lacking)
    others = {k: v for k, v in found.items() if k not in claim["expect"]}
    if not others:
        return NO_DATA, f"nothing to compare {', '.join(claim['expect'])} with: " + "; ".join(
            missing.values())
    expect = [found[k] for k in claim["expect"]]
    if claim["which"] == "max":
        holds = min(expect) > max(others.values())
    else:
        holds = max(expect) < min(others.values())
    detail = f"{_fmt(found)} ({len(found)} of {len(claim['among'])} with data)"
    return (REPRODUCED if holds else NOT_REPRODUCED), detail


def _rule_compare(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, [claim["subject"], *claim["others"]])
    if missing:
        return _no_data(missing)
    subject = found[claim["subject"]]
    bad = [k for k in claim["others"]
           if not (subject < found[k] if claim["relation"] == "<" else subject > found[k])]
    detail = _fmt(found) + (f"; fails against {', '.join(bad)}" if bad else "")
    return (NOT_REPRODUCED if bad else REPRODUCED), detail


def _rule_groups(claim: dict, table) -> tuple[str, str]:
    lower, miss_lo = _values(claim, table, claim["lower"])
    higher, miss_hi = _values(claim, table, claim["higher"])
    if not lower or not higher:
        return _no_data(miss_lo | miss_hi)
    holds = max(lower.values()) < min(higher.values())
    detail = f"lower: {_fmt(lower)}; higher: {_fmt(higher)}"
    if miss_lo or miss_hi:
        detail += f"; no data for {', '.join([*miss_lo, *miss_hi])}"
    return (REPRODUCED if holds else NOT_REPRODUCED), detail


def _rule_threshold(claim: dict, table) -> tuple[str, str]:
    found, missing = _values(claim, table, list(dict.fromkeys(table[claim["key"]])))
    if not found:
        return _no_data(missing)
    bad = [k for k, v in found.items() if v < claim["at_least"]]
    detail = f"{_fmt(found)} (at least {claim['at_least']})"
    if missing:
        detail += f"; no data for {', '.join(missing)}"
    return (NOT_REPRODUCED if bad else REPRODUCED), detail


_RULES = {"value": _rule_value, "order": _rule_order, "extreme": _rule_extreme, "compare": _rule_compare,
          "groups": _rule_groups, "threshold": _rule_threshold}


# ---------------------------------------------------------------------------------------- report

def _render(values: pd.DataFrame, claims: pd.DataFrame, spec: dict, missing: list[str], outputs: pd.DataFrame,
            generated_dir: Path, expected_dir: Path) -> str:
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
    bands = pd.DataFrame([{"metric": m, "band": _band_text(t), "why": " ".join(str(t.get("why", "")).split())}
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
