"""The code version: a digest of the ``unav_core`` sources, part of every run key.

:func:`code_version` is what the grid keys runs with (:func:`unav_core.study.grid.run_key`), what a
worker reports back with its result (:class:`unav_core.study.executors.Outcome`) and what
provenance records stamp on outputs. Callers that must see a pinned version (tests) read it as
``versioning.code_version()`` at call time, so patching this module's attribute pins it for the
grid and both executors.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The ``unav_core`` package folder whose sources :func:`code_version` digests."""


def source_digest(package_dir: Path) -> str:
    """Return a sha256 digest of every ``*.py`` file under ``package_dir`` (paths and bytes).

    Parameters
    ----------
    package_dir
        Folder whose Python sources are hashed, recursively.

    Returns
    -------
    str
        The first 16 hex digits of the digest.
    """
    h = hashlib.sha256()
    for path in sorted(Path(package_dir).rglob("*.py")):
        h.update(path.relative_to(package_dir).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def code_version() -> str:
    """Return the digest of the ``unav_core`` sources as they are on disk now.

    Spawned workers import the sources from disk, so the key follows the files, not the modules
    this process imported; the digest is recomputed only when a file's size or mtime changes.
    """
    stats = tuple((p.as_posix(), p.stat().st_mtime_ns, p.stat().st_size)
                  for p in sorted(PACKAGE_DIR.rglob("*.py")))
    return _digest_for(stats)


@lru_cache(maxsize=8)
def _digest_for(stats: tuple) -> str:
    """Return :func:`source_digest` of :data:`PACKAGE_DIR`, cached per ``stats`` (path, mtime, size of each file)."""
    return source_digest(PACKAGE_DIR)
