"""``unav check``: compare the generated tables with the paper's, value by value and claim by claim.

One job per module: :mod:`.inputs` reads and validates the paper's and the generated tables,
:mod:`.support` recomputes table cells from bootstrap resamples of the runs, :mod:`.values` and
:mod:`.claims` judge values and claims (:mod:`.convergence` the convergence claims, on the censored
runs), :mod:`.verdicts` holds every threshold, :mod:`.paths` finds absolute paths in outputs,
:mod:`.markdown` writes the report and :mod:`.run` ties them together (the command's entry point
and the schemas of the generated tables).
"""

from .inputs import GENERATED_TABLES, CheckInputError
from .run import (
                  DEFAULT_EXPECTED_DIR,
                  DEFAULT_TABLES_DIR,
                  REPORT_NAME,
                  CheckReport,
                  compare_tables,
                  main_check,
                  output_provenance,
                  run_check,
)

__all__ = ["DEFAULT_EXPECTED_DIR", "DEFAULT_TABLES_DIR", "GENERATED_TABLES", "REPORT_NAME", "CheckInputError",
           "CheckReport", "compare_tables", "main_check", "output_provenance", "run_check"]
