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
    -- ``method`` a key of :data:`unav_core.study.registry.methods.METHODS`, one row per method of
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
``reproduced``, ``contradicted``, ``inconclusive`` (decided by :mod:`.verdicts`: a claim by its
Holm-adjusted p-values over the claim family, from its support, the share of bootstrap resamples of
``runs.csv`` in which it holds, or for convergence claims from exact tests on the censored runs
(:mod:`.convergence`); a value by its interval against the paper's band, at every n the band may
assume), ``not testable at this budget`` (runs that trained fewer episodes than the paper),
``no data`` (table, row or value missing, or the row marked "no data") and, for values, ``not compared``
(the paper gives a qualitative label or no unit; a claim checks it instead). Claims over methods
need every method they name; claims over cities are judged on the cities with data and say which
those were. ``runs.csv`` (one row per run and evaluation, :func:`unav_core.study.analysis.results.per_run`)
is read beside the tables; without it every claim is inconclusive (nothing to resample).

Portability
-----------
The report names folders relative to the repository and lists every absolute path found in the
text outputs of ``paper_tables/``, ``figures/`` and ``benchmarks/results/`` (:mod:`.paths`).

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
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from ...cache import REPO_ROOT, atomic_write_text
from ...study.grid.versioning import library_version
from ..provenance import CURRENT, PROVENANCE_FILE, commit_text, output_status, read_provenance
from .claims import budget_rule, judge_claim
from .inputs import GENERATED_TABLES, CheckInputError, load_expected, load_generated
from .markdown import CLAIM_COLUMNS, render_report
from .paths import PathHit, absolute_paths
from .support import RunResamples, read_runs
from .values import compare_values
from .verdicts import CONTRADICTED, INCONCLUSIVE, NOT_TESTABLE, family_verdicts

DEFAULT_TABLES_DIR = REPO_ROOT / "paper_tables"
DEFAULT_EXPECTED_DIR = DEFAULT_TABLES_DIR / "expected"
SCANNED_FOLDERS = ("paper_tables", "figures", "benchmarks/results")
"""Output folders (relative to the tables' parent) scanned for absolute paths."""
REPORT_NAME = "check_report.md"
_NOT_OUTPUTS = {PROVENANCE_FILE, REPORT_NAME}


@dataclass
class CheckReport:
    """Outcome of :func:`run_check`.

    Parameters
    ----------
    values
        One row per compared paper value: ``table, row, column, paper, generated, low, high,
        difference, band, band_sensitivity, verdict, support, note`` (:func:`.values.compare_values`).
    claims
        One row per claim: ``id, claim, source, verdict, support, holds, p_holds, p_holds_holm,
        p_fails, p_fails_holm, detail`` (:func:`.claims.judge_claim`; the verdicts from the
        Holm-adjusted p-values over the claim family, :func:`.verdicts.family_verdicts`, then the
        budget rule, :func:`.claims.budget_rule`).
    missing_tables
        Generated tables that do not exist.
    outputs
        One row per file of ``paper_tables/`` and ``figures/``: ``output, status, commit, profile,
        date, detail`` (status from :func:`unav_core.report.provenance.output_status`).
    absolute
        Absolute paths found in the outputs (:func:`.paths.absolute_paths`).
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
    absolute: list[PathHit]
    strict: bool
    markdown: str
    path: Path

    @property
    def exit_code(self) -> int:
        """0, or 1 with ``strict`` when a value or claim is contradicted, inconclusive or not testable, a compared
        table is missing or not current, or an output holds an absolute path."""
        names = self.outputs["output"].str.rsplit("/", n=1).str[-1]
        compared = names.isin([f"{t}.csv" for t in GENERATED_TABLES])
        unsettled = (CONTRADICTED, INCONCLUSIVE, NOT_TESTABLE)
        failed = self.values["verdict"].isin(unsettled).any() or self.claims["verdict"].isin(unsettled).any() or bool(
            self.missing_tables) or (self.outputs.loc[compared, "status"] != CURRENT).any() or bool(self.absolute)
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
    spec, expected = load_expected(expected_dir)
    generated = {name: load_generated(generated_dir / f"{name}.csv") for name in GENERATED_TABLES}
    resamples = RunResamples(read_runs(generated_dir))
    values = compare_values(spec, expected, generated, resamples)
    judged = pd.DataFrame([judge_claim(c, generated, spec["tolerances"], resamples) for c in spec["claims"]])
    claims = budget_rule(family_verdicts(judged), resamples)[CLAIM_COLUMNS]
    missing = [name for name, table in generated.items() if table is None]
    return values, claims, missing, spec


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
    root = generated_dir.parent
    absolute = absolute_paths([generated_dir, figures_dir, *(root / f for f in SCANNED_FOLDERS[2:])], base=root,
                              skip=[REPORT_NAME])
    markdown = render_report(values, claims, spec, missing, outputs, absolute, generated_dir, expected_dir)
    atomic_write_text(path, markdown)
    if echo:
        print(markdown)
    return CheckReport(values, claims, missing, outputs, absolute, strict, markdown, path)


def output_provenance(folders: Sequence[Path]) -> pd.DataFrame:
    """One row per output file in ``folders`` (missing folders skipped) with its provenance status.

    Raises
    ------
    CheckInputError
        If a folder's provenance file is malformed.
    """
    library = library_version()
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
                        help="exit 1 if a value or claim is contradicted or inconclusive, a table is missing or not "
                        "current, or an output holds an absolute path")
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
