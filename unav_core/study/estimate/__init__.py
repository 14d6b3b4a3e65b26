"""The training-time estimate of a set of runs, from short probes of their groups.

Imports the stages below it (:mod:`~unav_core.study.runs` and lower).
"""
