"""The code versions: digests of the ``unav_core`` sources, one for runs and one for outputs.

* :func:`code_version` digests the code that *trains and evaluates* a run (every module but the
  analysis and reporting ones in :data:`ANALYSIS_ONLY`). It is part of every run key
  (:func:`unav_core.study.grid.runner.run_key`), what a worker reports back with its result
  (:class:`unav_core.study.grid.executors.Outcome`) and the key of closed-loop SUMO progress: a change to
  ``agents/``, ``env/`` or ``tasks/`` retrains, a change to a table renderer does not.
* :func:`library_version` digests every source file: what provenance records stamp on outputs and
  what a notebook's cache key holds, so an edited renderer re-renders (from the cached runs) and
  ``unav check`` marks the old outputs stale.

Callers that must see a pinned version (tests) read them as ``versioning.code_version()`` at call
time, so patching this module's attribute pins it for the grid and both executors.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[2]
"""The ``unav_core`` package folder whose sources the digests cover."""

ANALYSIS_ONLY: tuple[str, ...] = (
    "report", "reproduce.py", "cli.py", "study/analysis", "study/estimate", "study/experiments/budget.py",
    "study/experiments/fidelity.py", "study/experiments/mechanisms.py", "study/experiments/profile_estimate.py",
)
"""Paths (relative to :data:`PACKAGE_DIR`; a folder covers everything under it) that read, aggregate
or render runs and never run inside one: left out of :func:`code_version`. A test checks that the
run function's imports (``unav_core.study.runs.kinds``, ``unav_core.study.grid.executors``) touch none of them."""


def is_analysis_only(relative: str) -> bool:
    """Whether the source at ``relative`` (posix path under :data:`PACKAGE_DIR`) is in :data:`ANALYSIS_ONLY`."""
    return any(relative == p or relative.startswith(p + "/") for p in ANALYSIS_ONLY)


def source_digest(package_dir: Path, *, training_only: bool = False) -> str:
    """Return a sha256 digest of the ``*.py`` files under ``package_dir`` (paths and bytes).

    Parameters
    ----------
    package_dir
        Folder whose Python sources are hashed, recursively.
    training_only
        Leave out the files :func:`is_analysis_only` names.

    Returns
    -------
    str
        The first 16 hex digits of the digest.
    """
    h = hashlib.sha256()
    for path in sorted(Path(package_dir).rglob("*.py")):
        relative = path.relative_to(package_dir).as_posix()
        if training_only and is_analysis_only(relative):
            continue
        h.update(relative.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def code_version() -> str:
    """Return the digest of the sources that train and evaluate runs, as they are on disk now.

    Spawned workers import the sources from disk, so the key follows the files, not the modules
    this process imported; the digest is recomputed only when a file's size or mtime changes.
    """
    return _digest_for(_stats(), True)


def library_version() -> str:
    """Return the digest of every ``unav_core`` source on disk (what outputs' provenance records)."""
    return _digest_for(_stats(), False)


def _stats() -> tuple:
    return tuple((p.as_posix(), p.stat().st_mtime_ns, p.stat().st_size) for p in sorted(PACKAGE_DIR.rglob("*.py")))


@lru_cache(maxsize=16)
def _digest_for(stats: tuple, training_only: bool) -> str:
    """Return :func:`source_digest` of :data:`PACKAGE_DIR`, cached per ``stats`` (path, mtime, size of each file)."""
    return source_digest(PACKAGE_DIR, training_only=training_only)
