"""The paper's study, in sub-packages by job, each importing only those before it
(``tests/test_architecture.py`` checks the order):

* :mod:`~unav_core.study.registry` — what a run is: the methods, the deviation register, the run spec, overrides;
* :mod:`~unav_core.study.grid` — running many runs: the content-keyed store, local and Ray executors, code versions;
* :mod:`~unav_core.study.runs` — one run: the Study's worlds, the run kinds, evaluation, a run's health;
* :mod:`~unav_core.study.estimate` — the measured training-time estimate;
* :mod:`~unav_core.study.analysis` — statistics and aggregation over runs × tasks;
* :mod:`~unav_core.study.experiments` — the notebooks' studies: budget curve, one-switch study, mechanism ladders.
"""
