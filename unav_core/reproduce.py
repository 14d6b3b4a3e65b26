"""Run every notebook in order through papermill: the artifact's one reproduce command.

Executed notebooks are kept under ``runs/<profile>/``. A notebook is skipped when its
inputs (its own source, the library's source, the profile and parameters) are unchanged
since its last successful run; the first failing notebook stops the run with its name and
the failing cell's error. A notebook whose metadata sets ``unav.always_run`` (the final
check, which reads the tables every other notebook writes) runs every time.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from .cache import REPO_ROOT, atomic_write_text
from .config import get_profile
from .study.grid import code_version

NOTEBOOK_DIR = REPO_ROOT / "notebooks"


class NotebookError(RuntimeError):
    """A notebook raised; the message names it and carries the failing cell's error."""


def notebooks(selection: list[str] | None = None) -> list[Path]:
    """The numbered notebooks in order, optionally only those whose names start with ``selection``."""
    books = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb"))
    if selection:
        books = [b for b in books if any(b.name.startswith(s) for s in selection)]
        if not books:
            raise ValueError(f"no notebook in {NOTEBOOK_DIR} matches {selection!r}")
    return books


def _stamp(book: Path, parameters: dict) -> str:
    payload = json.dumps({"nb": hashlib.sha256(book.read_bytes()).hexdigest(), "code": code_version(),
                          "params": parameters}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def reproduce(profile: str = "quick", *, out_dir: Path | None = None, runs_dir: Path | None = None,
              only: list[str] | None = None, force: bool = False, log=print) -> list[Path]:
    """Execute the notebooks with papermill for ``profile``.

    Parameters
    ----------
    profile
        ``smoke``, ``quick`` or ``paper``.
    out_dir
        Where ``paper_tables/`` and ``figures/`` are written (default: the repository).
    runs_dir
        Where executed notebooks and stamps go (default: ``runs/<profile>``).
    only
        Run only notebooks whose file names start with one of these prefixes (e.g. ``["01"]``).
    force
        Re-run even notebooks whose inputs are unchanged.

    Returns
    -------
    The executed notebook paths.

    Raises
    ------
    NotebookError
        At the first notebook that fails.
    """
    import papermill as pm

    get_profile(profile)  # validates the name before anything runs
    out_dir = Path(out_dir or REPO_ROOT).resolve()
    runs_dir = Path(runs_dir or REPO_ROOT / "runs" / profile).resolve()
    runs_dir.mkdir(parents=True, exist_ok=True)
    parameters = {"profile": profile, "out_dir": str(out_dir)}
    books = notebooks(only)
    done = []
    for i, book in enumerate(books, 1):
        target = runs_dir / book.name
        stamp_file = runs_dir / f".{book.stem}.stamp"
        stamp = _stamp(book, parameters)
        always = json.loads(book.read_text(encoding="utf-8")).get("metadata", {}).get("unav", {}).get("always_run")
        if not force and not always and target.exists() and stamp_file.exists() and stamp_file.read_text() == stamp:
            log(f"[{i}/{len(books)}] {book.name}: inputs unchanged since the last successful run, skipped")
            done.append(target)
            continue
        log(f"[{i}/{len(books)}] {book.name} (profile {profile}) ...")
        t0 = time.perf_counter()
        try:
            pm.execute_notebook(str(book), str(target), parameters=parameters, cwd=str(NOTEBOOK_DIR),
                                kernel_name="python3", progress_bar=True, log_output=False)
        except pm.PapermillExecutionError as exc:
            stamp_file.unlink(missing_ok=True)
            raise NotebookError(f"{book.name} failed in cell {exc.exec_count}: {exc.ename}: {exc.evalue}"
                                 f"\n(executed copy with the traceback: {target})") from None
        atomic_write_text(stamp_file, stamp)
        log(f"[{i}/{len(books)}] {book.name} done in {time.perf_counter() - t0:.0f} s")
        done.append(target)
    return done
