"""Child process of :func:`unav_core.sumo_eval.evaluate_closed_loop`: ``python -m unav_core.sumo_eval JOB OUT``."""

import sys

from .batch import main

sys.exit(main(*sys.argv[1:3]))
