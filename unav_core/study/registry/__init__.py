"""What a run is: the methods, the deviation register, the run spec and the overrides that build a run's configs.

The lowest stage of :mod:`unav_core.study`: it imports nothing else of the study.
"""
