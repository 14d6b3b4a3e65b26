"""Running many runs: the grid's result store and driver, its local and Ray executors and the code versions in
every run key.

Imports only :mod:`unav_core.study.registry` of the study.
"""
