"""The child process of :func:`unav_core.traffic.simulation.run_isolated`: ``python -m unav_core.traffic
spec.json`` runs one libsumo simulation (libsumo allows one instance per process) and writes its result."""

import json
import sys
from pathlib import Path

from ..cache import atomic_write_text
from .simulation import simulate
from .tools import SumoError

if __name__ == "__main__":
    spec = json.loads(Path(sys.argv[1]).read_text(encoding="utf-8"))
    try:
        result = simulate(spec)
    except SumoError as exc:
        print(exc, file=sys.stderr)
        sys.exit(1)
    atomic_write_text(Path(spec["result"]), json.dumps(result))
