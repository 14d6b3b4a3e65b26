"""Outputs that do not depend on the machine: find absolute file paths written into them.

A committed output must read the same wherever it was regenerated, so paths in it are relative to
the repository (``../shared/osm``, ``data/fetched``; :func:`unav_core.maps.city_rows.portable_text`
writes them so). :func:`absolute_paths` scans the text outputs of some folders and lists every
absolute path it finds; ``unav check`` reports them.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ...maps.city_rows import ABSOLUTE_PATH

TEXT_SUFFIXES = (".csv", ".md", ".json", ".txt", ".yaml")
"""Files that are scanned (images and binaries are not)."""
FILESYSTEM_ROOTS = ("home", "Users", "root", "tmp", "work", "mnt", "opt", "srv", "var", "data", "scratch")
"""First components that make a match a file path even where this machine lacks the folder; a match
under another first component counts only if that folder exists here (so the path part of a URL
in an error message, ``url: /api/interpreter``, is not taken for a file)."""


def _is_file_path(path: str) -> bool:
    first = path.strip("/").split("/", 1)[0]
    return first in FILESYSTEM_ROOTS or Path("/", first).is_dir()


@dataclass(frozen=True)
class PathHit:
    """An absolute path at ``line`` of ``file`` (``file`` as given, relative where the folder was)."""

    file: str
    line: int
    path: str

    @property
    def root(self) -> str:
        """The path's first component, e.g. ``"/work"`` (what the report prints instead of the path)."""
        return "/" + self.path.strip("/").split("/", 1)[0]


def absolute_paths(folders: Iterable[str | Path], *, base: str | Path | None = None,
                   skip: Iterable[str] = ()) -> list[PathHit]:
    """Every absolute path in the text files of ``folders`` (missing folders skipped, not recursive).

    Parameters
    ----------
    folders
        Folders whose files are scanned.
    base
        Files are named relative to it (as given when None).
    skip
        File names not scanned (e.g. the report being written).
    """
    hits = []
    skip = set(skip)
    for folder in map(Path, folders):
        if not folder.is_dir():
            continue
        for path in sorted(folder.iterdir()):
            if not path.is_file() or path.suffix not in TEXT_SUFFIXES or path.name in skip:
                continue
            name = str(path.relative_to(base)) if base is not None and path.is_relative_to(base) else str(path)
            text = path.read_text(encoding="utf-8", errors="replace")
            for number, line in enumerate(text.splitlines(), start=1):
                hits += [PathHit(name, number, m.group(0)) for m in re.finditer(ABSOLUTE_PATH, line)
                         if _is_file_path(m.group(0))]
    return hits
