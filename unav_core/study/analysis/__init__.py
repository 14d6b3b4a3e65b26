"""Statistics and aggregation on runs × tasks: estimators and intervals (:mod:`.stats`), per-run and per-cell
results (:mod:`.results`).

Imports the stages below it; nothing here runs inside a run.
"""
