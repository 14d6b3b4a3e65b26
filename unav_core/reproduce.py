"""Run every notebook in order through papermill: the artifact's one reproduce command.

Executed notebooks are kept under ``runs/<profile>/``. A notebook is skipped when its
inputs (its own source, the library's source, the profile and parameters) are unchanged
since its last successful run; the first failing notebook stops the run with its name and
the failing cell's error. A notebook whose metadata sets ``unav.always_run`` (the check, which
reads the tables every other notebook writes) runs every time, and after all the others.

Ctrl-C (SIGINT) or SIGTERM stops the reproduction: papermill kills the running notebook's kernel
with its process group (the local grid workers; they also die with the kernel if this process is
killed outright, see :func:`unav_core.processes.exit_with_parent`), and
:class:`ReproductionInterruptedError` says where it stopped. Running the same command again resumes:
finished notebooks are skipped and finished grid runs are read from the cache.

With ``estimate=True`` (the ``unav reproduce`` default) the measured training estimate of
:mod:`unav_core.study.estimate.training` is printed before the first notebook, per notebook that trains;
after each notebook a line gives the time elapsed and the time still to go (:func:`eta_seconds`:
a notebook's last recorded time, else its estimate scaled by how the finished notebooks
compared with theirs). Per-notebook wall
times and the estimate go to ``runs/<profile>/timings.json``, rewritten after every notebook.

Each notebook receives only the parameters its ``parameters`` cell declares, and its kernel
talks to papermill over CurveZMQ-encrypted sockets (``transport_encryption = "required"``).
"""

from __future__ import annotations

import hashlib
import json
import time
from functools import cache
from pathlib import Path

from .cache import REPO_ROOT, atomic_write_text
from .config import get_profile
from .processes import PeakMemory, interrupt_on_signals
from .study.grid.executors import EXECUTORS
from .study.grid.versioning import library_version

NOTEBOOK_DIR = REPO_ROOT / "notebooks"


class NotebookError(RuntimeError):
    """A notebook raised; the message names it and carries the failing cell's error."""


class ReproductionInterruptedError(RuntimeError):
    """Ctrl-C or SIGTERM stopped the reproduction; the message says where and how to resume."""


def notebooks(selection: list[str] | None = None) -> list[Path]:
    """The numbered notebooks in order, optionally only those whose names start with ``selection``;
    the always-run notebooks (:func:`always_run`: the check, which reads every other notebook's
    outputs) come after all the others, so that they read this reproduction's outputs."""
    books = sorted(sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.ipynb")), key=always_run)  # stable: number order kept
    if selection:
        books = [b for b in books if any(b.name.startswith(s) for s in selection)]
        if not books:
            raise ValueError(f"no notebook in {NOTEBOOK_DIR} matches {selection!r}")
    return books


def eta_seconds(remaining: list[str], last_timings: dict[str, float], estimated_s: dict[str, float] | None, *,
                pace: float = 1.0) -> float | None:
    """Seconds still to go for the ``remaining`` notebooks.

    Each remaining notebook counts its time in the last recorded run (``last_timings``, by name), or
    its training estimate (``estimated_s``, by name: the estimate's per-notebook makespans of the
    training still to do; 0 for a notebook that trains nothing) times ``pace``, the measured ÷
    estimated time of the training notebooks this run has finished (:func:`estimate_pace`), where
    that is longer (the last run may have found its runs cached, or trained fewer of them) or no time
    is recorded. ``None`` when a notebook has no recorded time and there is no estimate. The
    estimate counts training only, so on a first run the time to go is a lower bound.
    """
    if estimated_s is None and any(b not in last_timings for b in remaining):
        return None
    estimated_s = estimated_s or {}
    return sum(max(last_timings.get(b, 0.0), pace * estimated_s.get(b, 0.0)) for b in remaining)


def estimate_pace(measured_s: dict[str, float], estimated_s: dict[str, float]) -> float:
    """Measured ÷ estimated seconds over the finished notebooks (``measured_s``) that the estimate
    expects to train (``estimated_s`` above zero); 1 before any has finished."""
    done = [b for b in measured_s if estimated_s.get(b, 0.0) > 0]
    return sum(measured_s[b] for b in done) / sum(estimated_s[b] for b in done) if done else 1.0


def _last_timings(runs_dir: Path) -> dict[str, float]:
    """Per-notebook seconds of the last recorded run in ``runs_dir`` (notebooks that ran, not skipped)."""
    path = runs_dir / "timings.json"
    if not path.exists():
        return {}
    recorded = json.loads(path.read_text())
    return {name: s for name, s in recorded.get("notebooks_s", {}).items()
            if name not in recorded.get("skipped", [])}


@cache
def _encrypted_kernel_manager() -> type:
    """papermill's kernel manager with CurveZMQ transport encryption required (no plain-TCP kernel)."""
    from jupyter_client.manager import AsyncKernelManager
    from traitlets import default

    class EncryptedKernelManager(AsyncKernelManager):
        @default("transport_encryption")
        def _transport_encryption_default(self) -> str:
            return "required"

    return EncryptedKernelManager


def declared_parameters(pm, book: Path, parameters: dict) -> dict:
    """The entries of ``parameters`` that ``book``'s ``parameters`` cell declares."""
    names = pm.inspect_notebook(str(book))
    return {k: v for k, v in parameters.items() if k in names}


def _stamp(book: Path, parameters: dict) -> str:
    payload = json.dumps({"nb": hashlib.sha256(book.read_bytes()).hexdigest(), "code": library_version(),
                          "params": parameters}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()


def reproduce(profile: str = "quick", *, out_dir: Path | None = None, runs_dir: Path | None = None,
              only: list[str] | None = None, force: bool = False, executor: str = "local",
              address: str | None = None, estimate: bool = False, probe_episodes: int = 300,
              log=print) -> list[Path]:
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
        passed to the notebooks that declare them. They change where runs execute, not their
        results, so they are not part of a notebook's skip stamp.
    estimate
        First measure and print the training estimate
        (:func:`~unav_core.study.experiments.profile_estimate.estimate_profile`; it builds the worlds, which the
        notebooks then read from the cache).
    probe_episodes
        Episodes of each probe of the estimate.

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
    last = _last_timings(runs_dir)
    record: dict = {"profile": profile, "notebooks_s": {}, "skipped": []}
    start = time.perf_counter()
    if estimate:
        from .study.experiments.profile_estimate import estimate_profile

        training = estimate_profile(profile, probe_episodes=probe_episodes)
        log(f"training estimate, measured before the start:\n{training.summary()}")
        record["estimate"] = training.record()
    to_run = [b.name for b in books if force or not _up_to_date(b, parameters, runs_dir)]
    done: list[Path] = []
    with interrupt_on_signals(), PeakMemory() as memory:
        for i, book in enumerate(books, 1):
            t0 = time.perf_counter()
            try:
                done.append(_run_notebook(pm, book, i, len(books), parameters, placement, runs_dir,
                                          run=book.name in to_run, log=log))
            except KeyboardInterrupt:
                (runs_dir / f".{book.stem}.stamp").unlink(missing_ok=True)
                raise ReproductionInterruptedError(
                    f"stopped during {book.name} (notebook {i} of {len(books)}; {len(done)} finished before "
                    f"it): its kernel and grid workers are stopped. Run the same command again to resume "
                    f"(finished notebooks are skipped, finished grid runs come from the cache)") from None
            record["notebooks_s"][book.name] = round(time.perf_counter() - t0, 1)
            if book.name not in to_run:
                record["skipped"].append(book.name)
                continue
            elapsed = time.perf_counter() - start
            estimated = record["estimate"]["notebooks_wall_s"] if estimate else None
            ran_now = {b: t for b, t in record["notebooks_s"].items() if b not in record["skipped"] and b not in last}
            eta = eta_seconds([b.name for b in books[i:] if b.name in to_run], last, estimated,
                              pace=estimate_pace(ran_now, estimated or {}))
            log(f"[{i}/{len(books)}] {book.name} done in {record['notebooks_s'][book.name]:.0f} s; "
                f"{elapsed / 60:.1f} min elapsed, " + ("time to go unknown (no earlier timings, no estimate)"
                                                        if eta is None else f"about {eta / 60:.0f} min to go"))
            atomic_write_text(runs_dir / "timings.json", json.dumps(record, indent=2) + "\n")
    total = time.perf_counter() - start
    log(f"all {len(books)} notebooks in {total / 60:.1f} min; peak memory of the process tree "
        f"{memory.peak_bytes / 2**30:.2f} GiB")
    record.update(total_s=round(total, 1), peak_memory_gib=round(memory.peak_bytes / 2**30, 2),
                  code_version=library_version())
    atomic_write_text(runs_dir / "timings.json", json.dumps(record, indent=2) + "\n")
    return done


def always_run(book: Path) -> bool:
    """Whether ``book``'s metadata sets ``unav.always_run``: it runs every time, after every other notebook."""
    return bool(json.loads(book.read_text(encoding="utf-8")).get("metadata", {}).get("unav", {}).get("always_run"))


def _up_to_date(book: Path, parameters: dict, runs_dir: Path) -> bool:
    """Whether ``book``'s executed copy is current: its stamp matches and it is not always run."""
    target, stamp_file = runs_dir / book.name, runs_dir / f".{book.stem}.stamp"
    return (not always_run(book) and target.exists() and stamp_file.exists()
            and stamp_file.read_text() == _stamp(book, parameters))


def _run_notebook(pm, book: Path, i: int, n: int, parameters: dict, placement: dict, runs_dir: Path, *,
                  run: bool, log) -> Path:
    """Execute one notebook (unless ``run`` is false: its inputs are unchanged); return its executed copy."""
    target = runs_dir / book.name
    stamp_file = runs_dir / f".{book.stem}.stamp"
    if not run:
        log(f"[{i}/{n}] {book.name}: inputs unchanged since the last successful run, skipped")
        return target
    log(f"[{i}/{n}] {book.name} (profile {parameters['profile']}) ...")
    try:
        pm.execute_notebook(str(book), str(target), parameters=declared_parameters(pm, book, {**parameters,
                                                                                             **placement}),
                            cwd=str(NOTEBOOK_DIR), kernel_name="python3", progress_bar=True, log_output=False,
                            kernel_manager_class=_encrypted_kernel_manager())
    except pm.PapermillExecutionError as exc:
        stamp_file.unlink(missing_ok=True)
        raise NotebookError(f"{book.name} failed in cell {exc.exec_count}: {exc.ename}: {exc.evalue}"
                             f"\n(executed copy with the traceback: {target})") from None
    atomic_write_text(stamp_file, _stamp(book, parameters))
    return target
