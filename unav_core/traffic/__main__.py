"""The child process of :func:`unav_core.traffic.isolation.run_isolated`: ``python -m unav_core.traffic CALL``
runs the pickled call in the file ``CALL`` and exits with its status (libsumo allows one
simulation per process)."""

import sys

from .isolation import call_from_file

if __name__ == "__main__":
    sys.exit(call_from_file(sys.argv[1]))
