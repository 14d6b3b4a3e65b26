"""A function call in a fresh Python interpreter: libsumo allows one simulation per process.

:func:`run_isolated` pickles a call (a module-level function and its arguments) into a file of a
folder and runs ``python -m unav_core.traffic CALL`` (:mod:`unav_core.traffic.__main__`), which
unpickles it, calls it and exits with the int it returns. Both libsumo users go through it: the traffic
recording (:func:`unav_core.traffic.simulation.record_traffic`) and the closed-loop batches
(:func:`unav_core.sumo_eval.batch.main`). A new interpreter rather than a ``multiprocessing``
child: the caller's script needs no ``__main__`` guard, and the child's stderr (SUMO prints its
fatal errors there) comes back to the caller.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class IsolatedRun:
    """How an isolated call ended."""

    returncode: int
    """The int the function returned (its process's exit status), or the status of a process that died."""
    stderr: str
    """What the process wrote to stderr."""


def run_isolated(fn: Callable[..., int], *args, folder: Path, env: Mapping[str, str]) -> IsolatedRun:
    """Call ``fn(*args)`` in a fresh interpreter with environment ``env`` and wait for it.

    ``fn`` must be importable by its module and name (a module-level function) and ``args``
    picklable; the child sees this process's ``sys.path``, so it imports what the caller imports.
    The pickled call is written to a file of its own in ``folder`` (several calls may share one
    folder) and removed afterwards.
    """
    with tempfile.NamedTemporaryFile(dir=folder, prefix="call-", suffix=".pkl", delete=False) as fh:
        pickle.dump((fn, args), fh)
    try:
        path = os.pathsep.join(p for p in sys.path if p)
        proc = subprocess.run([sys.executable, "-m", "unav_core.traffic", fh.name],
                              env={**env, "PYTHONPATH": path}, capture_output=True, text=True)
    finally:
        Path(fh.name).unlink(missing_ok=True)
    return IsolatedRun(proc.returncode, proc.stderr)


def call_from_file(path: str | Path) -> int:
    """The child's side: unpickle the call at ``path``, run it, return its exit status."""
    fn, args = pickle.loads(Path(path).read_bytes())
    return int(fn(*args) or 0)
