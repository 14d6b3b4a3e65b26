"""Run every notebook in order through papermill: the artifact's one reproduce command.

Executed notebooks are kept under ``runs/<profile>/``. A notebook is skipped when its
inputs (its own source, the library's source, the profile and parameters) are unchanged
since its last successful run; the first failing notebook stops the run with its name and
the failing cell's error. A notebook whose metadata sets ``unav.always_run`` (the final
check, which reads the tables every other notebook writes) runs every time.

Ctrl-C (SIGINT) or SIGTERM stops the reproduction: papermill kills the running notebook's kernel
with its process group (the local grid workers; they also die with the kernel if this process is
killed outright, see :func:`unav_core.study.executors.exit_with_parent`), and
:class:`ReproductionInterruptedError` says where it stopped. Running the same command again resumes:
finished notebooks are skipped and finished grid runs are read from the cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .cache import REPO_ROOT, atomic_write_text
from .config import get_profile
from .study.executors import EXECUTORS
from .study.versioning import code_version

NOTEBOOK_DIR = REPO_ROOT / "notebooks"


class NotebookError(RuntimeError):
    """A notebook raised; the message names it and carries the failing cell's error."""


class ReproductionInterruptedError(RuntimeError):
    """Ctrl-C or SIGTERM stopped the reproduction; the message says where and how to resume."""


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


@contextmanager
def _stop_signals_interrupt() -> Iterator[None]:
    """Make SIGINT and SIGTERM raise :class:`KeyboardInterrupt` here, even where the shell that
    started this process ignores SIGINT (background jobs); the old handlers come back after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.getsignal(sig) for sig in signals}
    for sig in signals:
        signal.signal(sig, signal.default_int_handler)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def reproduce(profile: str = "quick", *, out_dir: Path | None = None, runs_dir: Path | None = None,
              only: list[str] | None = None, force: bool = False, executor: str = "local",
              address: str | None = None, log=print) -> list[Path]:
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
    executor, address
        Where the experiment grid runs (``"local"`` or ``"ray"``, and the Ray cluster's address),
        passed to the notebooks as parameters. They change where runs execute, not their results,
        so they are not part of a notebook's skip stamp.

    Returns
    -------
    The executed notebook paths.

    Raises
    ------
    NotebookError
        At the first notebook that fails.
    ReproductionInterruptedError
        On Ctrl-C or SIGTERM, once the running notebook's kernel is stopped.
    """
    import papermill as pm

    get_profile(profile)  # validates the name before anything runs
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if address is not None and executor != "ray":
        raise ValueError(f"a Ray address ({address!r}) needs executor 'ray', got {executor!r}")
    out_dir = Path(out_dir or REPO_ROOT).resolve()
    runs_dir = Path(runs_dir or REPO_ROOT / "runs" / profile).resolve()
    runs_dir.mkdir(parents=True, exist_ok=True)
    parameters = {"profile": profile, "out_dir": str(out_dir)}
    placement = {"executor": executor, "address": address}
    books = notebooks(only)
    done: list[Path] = []
    timings: dict[str, float] = {}
    start = time.perf_counter()
    with _stop_signals_interrupt(), _PeakMemory() as memory:
        for i, book in enumerate(books, 1):
            t0 = time.perf_counter()
            try:
                done.append(_run_notebook(pm, book, i, len(books), parameters, placement, runs_dir,
                                          force=force, log=log))
                timings[book.name] = round(time.perf_counter() - t0, 1)
            except KeyboardInterrupt:
                (runs_dir / f".{book.stem}.stamp").unlink(missing_ok=True)
                raise ReproductionInterruptedError(
                    f"stopped during {book.name} (notebook {i} of {len(books)}; {len(done)} finished before "
                    f"it): its kernel and grid workers are stopped. Run the same command again to resume "
                    f"(finished notebooks are skipped, finished grid runs come from the cache)") from None
    total = time.perf_counter() - start
    log(f"all {len(books)} notebooks in {total / 60:.1f} min; peak memory of the process tree "
        f"{memory.peak_bytes / 2**30:.2f} GiB")
    atomic_write_text(runs_dir / "timings.json", json.dumps(
        {"profile": profile, "notebooks_s": timings, "total_s": round(total, 1),
         "peak_memory_gib": round(memory.peak_bytes / 2**30, 2), "code_version": code_version()}, indent=2) + "\n")
    return done


class _PeakMemory:
    """Largest total RSS of this process and all its descendants (kernels, grid workers, SUMO),
    sampled every second in a background thread while the reproduction runs."""

    def __enter__(self) -> _PeakMemory:
        import psutil

        self.peak_bytes, self._stop = 0, threading.Event()
        me = psutil.Process()

        def sample() -> None:
            while not self._stop.wait(1.0):
                total = 0
                for proc in [me, *me.children(recursive=True)]:
                    with contextlib.suppress(psutil.Error):  # a child that just ended
                        total += proc.memory_info().rss
                self.peak_bytes = max(self.peak_bytes, total)

        self._thread = threading.Thread(target=sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def _run_notebook(pm, book: Path, i: int, n: int, parameters: dict, placement: dict, runs_dir: Path, *,
                  force: bool, log) -> Path:
    """Execute one notebook unless its stamp says its inputs are unchanged; return its executed copy."""
    target = runs_dir / book.name
    stamp_file = runs_dir / f".{book.stem}.stamp"
    stamp = _stamp(book, parameters)
    always = json.loads(book.read_text(encoding="utf-8")).get("metadata", {}).get("unav", {}).get("always_run")
    if not force and not always and target.exists() and stamp_file.exists() and stamp_file.read_text() == stamp:
        log(f"[{i}/{n}] {book.name}: inputs unchanged since the last successful run, skipped")
        return target
    log(f"[{i}/{n}] {book.name} (profile {parameters['profile']}) ...")
    t0 = time.perf_counter()
    try:
        pm.execute_notebook(str(book), str(target), parameters={**parameters, **placement},
                            cwd=str(NOTEBOOK_DIR), kernel_name="python3", progress_bar=True, log_output=False)
    except pm.PapermillExecutionError as exc:
        stamp_file.unlink(missing_ok=True)
        raise NotebookError(f"{book.name} failed in cell {exc.exec_count}: {exc.ename}: {exc.evalue}"
                             f"\n(executed copy with the traceback: {target})") from None
    atomic_write_text(stamp_file, stamp)
    log(f"[{i}/{n}] {book.name} done in {time.perf_counter() - t0:.0f} s")
    return target
