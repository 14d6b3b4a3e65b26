"""Provenance of generated outputs: which code, profile and date produced each table and figure.

A provenance record is ``{"commit", "dirty", "library", "profile", "date"}``:

``commit``
    ``git rev-parse HEAD`` of the repository when the output was written (None outside a git checkout).
``dirty``
    Whether the code paths (:data:`CODE_PATHS`) differed from that commit (uncommitted or untracked
    files); None outside a git checkout.
``library``
    :func:`unav_core.study.grid.versioning.library_version`, the digest of the ``unav_core`` sources on disk. This
    is what decides staleness: an output whose library digest differs from the current one was
    made by other code.
``profile``
    The study profile (``smoke``, ``quick``, ``paper``), or None when the writer was not told.
``date``
    UTC time of writing, ISO 8601 to the second.

Each output folder (``paper_tables/``, ``figures/``) holds one :data:`PROVENANCE_FILE` mapping an
output's file name to its record plus the ``sha256`` of the file's bytes, so that an output
edited after it was written no longer matches its record. The file is updated under a lock on
the folder and replaced atomically.
"""

from __future__ import annotations

import fcntl
import json
import os
import subprocess
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..cache import REPO_ROOT, atomic_write_text, file_digest
from ..study.grid.versioning import library_version

PROVENANCE_FILE = "PROVENANCE.json"
CODE_PATHS = ("unav_core", "notebooks", "pyproject.toml", "environment.lock")
"""Repository paths whose changes make the working tree "dirty" for provenance."""

CURRENT, STALE, MODIFIED, UNKNOWN = "current", "stale", "modified after writing", "unknown provenance"
"""Statuses of an output (:func:`output_status`)."""


def provenance(profile: str | None) -> dict[str, Any]:
    """Return the provenance record of an output written now by this code.

    Parameters
    ----------
    profile
        The study profile the output was computed with (None if unknown).
    """
    commit, dirty = _git_state()
    return {"commit": commit, "dirty": dirty, "library": library_version(), "profile": profile,
            "date": datetime.now(UTC).isoformat(timespec="seconds")}


def _git(*args: str) -> str | None:
    try:
        done = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, check=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout


def _git_state() -> tuple[str | None, bool | None]:
    head = _git("rev-parse", "HEAD")
    if head is None:
        return None, None
    status = _git("--no-optional-locks", "status", "--porcelain", "--untracked-files=all", "--", *CODE_PATHS)
    return head.strip(), None if status is None else bool(status.strip())


def commit_text(record: dict[str, Any]) -> str:
    """The record's commit, shortened to 12 characters, with " (dirty)" when the tree differed."""
    commit = record.get("commit")
    return "unknown commit" if commit is None else commit[:12] + (" (dirty)" if record.get("dirty") else "")


def provenance_line(record: dict[str, Any]) -> str:
    """One human-readable line, e.g. for a Markdown table's footer."""
    profile = record.get("profile") or "not recorded"
    return (f"Provenance: commit {commit_text(record)}, library {record.get('library')}, profile {profile}, "
            f"{record.get('date')}")


@contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``folder`` (other writers of its provenance file wait)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def record_outputs(paths: Sequence[str | Path], record: dict[str, Any]) -> None:
    """Record ``record`` (and each file's sha256) for ``paths`` in their folders' provenance files.

    Parameters
    ----------
    paths
        Output files, already written; they may lie in different folders.
    record
        A :func:`provenance` record.

    Raises
    ------
    FileNotFoundError
        If an output does not exist (record it after writing it).
    """
    by_folder: dict[Path, list[Path]] = {}
    for p in map(Path, paths):
        if not p.is_file():
            raise FileNotFoundError(f"{p}: cannot record the provenance of an output that was not written")
        by_folder.setdefault(p.parent, []).append(p)
    for folder, files in by_folder.items():
        with _locked(folder):
            records = read_provenance(folder)
            records.update({f.name: record | {"sha256": file_digest(f)} for f in files})
            atomic_write_text(folder / PROVENANCE_FILE, json.dumps(records, indent=2, sort_keys=True) + "\n")


def read_provenance(folder: str | Path) -> dict[str, dict[str, Any]]:
    """Return file name -> record of ``folder``'s provenance file ({} when there is none).

    Raises
    ------
    ValueError
        If the provenance file is not a JSON object of records (delete it and regenerate the outputs).
    """
    path = Path(folder) / PROVENANCE_FILE
    if not path.is_file():
        return {}
    try:
        records = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc}); delete it and regenerate the outputs") from None
    if not isinstance(records, dict) or not all(isinstance(r, dict) for r in records.values()):
        raise ValueError(f"{path}: must map file names to provenance records; delete it and regenerate the outputs")
    return records


def output_status(path: str | Path, record: dict[str, Any] | None, library: str) -> tuple[str, str]:
    """Classify one output against its record and the current library digest.

    Returns
    -------
    tuple of str
        (status, detail): :data:`UNKNOWN` without a record, :data:`MODIFIED` when the file's bytes
        differ from the recorded sha256, :data:`STALE` when the recorded library digest differs from
        ``library``, else :data:`CURRENT`.
    """
    if record is None:
        return UNKNOWN, f"no entry in {PROVENANCE_FILE}"
    if record.get("sha256") != file_digest(Path(path)):
        return MODIFIED, "file differs from the one recorded (edited or overwritten without provenance)"
    if record.get("library") != library:
        return STALE, f"written by library {record.get('library')}, current code is {library}"
    return CURRENT, ""
