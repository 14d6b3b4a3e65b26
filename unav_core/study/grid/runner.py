"""The experiment grid: named methods, run specifications, a content-keyed result store, a resumable runner.

A run is one :class:`RunSpec` (what to run: kind, method, city, seed, scenarios, profile, config
overrides). Its key, :func:`run_key`, hashes the whole spec together with
:func:`~unav_core.study.grid.versioning.code_version` (a digest of every ``unav_core`` source file),
so changing a config *or* the code gives a new key and stale results are never reused. A
finished run is stored once, as
``cache_dir("runs")/<key>.parquet``, written atomically by the driver (the process that calls
:func:`run_grid`) when a worker sends the result back; a failed run leaves ``<key>.error.json``
with its error and traceback. :func:`run_grid` computes only the keys without a parquet file, so
a grid that is stopped midway resumes where it stopped. Workers run on a local process pool or
on a Ray cluster (:mod:`unav_core.study.grid.executors`); the store is the same for both.

The run function ``fn(spec) -> pandas.DataFrame | dict`` is supplied by the caller (the training
and evaluation loops); it must be a module-level function so spawned workers can import it, and
it must seed everything from ``spec.seed``. Its frame must not use the spec column names in
:data:`SPEC_COLUMNS`; :func:`load_results` adds those.
"""

from __future__ import annotations

import json
import os
import pickle
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm.auto import tqdm

from ...cache import atomic_path, atomic_write_text, cache_dir, config_key
from ...config import Profile
from ...processes import interrupt_on_signals
from ..registry.spec import SPEC_COLUMNS, RunSpec
from . import versioning
from .executors import EXECUTORS, Outcome, Populations, Progress, compute_unit, run_local, run_ray, units_of


def run_key(spec: RunSpec, *, code: str | None = None) -> str:
    """Return the key of ``spec``: a hash of all its fields and the code version.

    Parameters
    ----------
    spec
        The run.
    code
        Code version to key with; :func:`~unav_core.study.grid.versioning.code_version` by default.
    """
    return config_key("run", asdict(spec), code if code is not None else versioning.code_version())


def runs_dir() -> Path:
    """Return the folder that holds one parquet file per finished run."""
    return cache_dir("runs")


def result_path(key: str, *, folder: Path | None = None) -> Path:
    """Return where the result of run ``key`` is (or will be) stored."""
    return (folder or runs_dir()) / f"{key}.parquet"


def error_path(key: str, *, folder: Path | None = None) -> Path:
    """Return where the error of a failed run ``key`` is recorded."""
    return (folder or runs_dir()) / f"{key}.error.json"


@dataclass
class GridReport:
    """What :func:`run_grid` did.

    Parameters
    ----------
    cached
        Keys whose results existed before the call (not recomputed).
    computed
        Keys computed and stored by this call.
    failed
        Key -> error message of every run that failed or whose worker died.
    seconds
        Wall time of the call.
    """

    cached: list[str] = field(default_factory=list)
    computed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """Whether every run of the grid has a stored result."""
        return not self.failed

    def raise_on_failure(self) -> None:
        """Raise :class:`GridError` listing the failed runs, if any."""
        if self.failed:
            raise GridError(self.summary())

    def summary(self) -> str:
        """Return a one-paragraph account: counts, then one line per failed run."""
        lines = [f"{len(self.cached)} cached, {len(self.computed)} computed, {len(self.failed)} failed "
                 f"in {self.seconds:.1f} s"]
        lines += [f"  failed {key}: {msg}" for key, msg in self.failed.items()]
        return "\n".join(lines)


def grid_workers(profile: Profile, workers: int | None, executor: Literal["local", "ray"]) -> int | None:
    """Runs in flight for ``executor``: ``workers`` if given, else the profile's ``workers`` on the
    local executor and ``None`` (every CPU of the cluster) on Ray."""
    return profile.workers if workers is None and executor == "local" else workers


class GridError(RuntimeError):
    """Runs of the grid failed or have no stored result; the message lists them and their errors."""


def run_grid(
    specs: Iterable[RunSpec],
    fn: Callable[[RunSpec], pd.DataFrame | Mapping[str, Any]],
    *,
    workers: int | None = None,
    progress: bool = True,
    executor: Literal["local", "ray"] = "local",
    address: str | None = None,
    populations: Populations | None = None,
) -> GridReport:
    """Compute every run of ``specs`` that has no stored result, in parallel workers.

    Parameters
    ----------
    specs
        The runs (duplicates are run once).
    fn
        Module-level run function ``fn(spec)`` returning a DataFrame (or a dict: one row).
    workers
        Runs in flight at once. Local: worker processes (spawn context), default one per core;
        ``1`` runs in this process, which is easier to debug (a crash then ends the grid, which
        resumes on the next call). Ray: default as many as the cluster has CPUs.
    progress
        Show a tqdm progress bar (done, running, failed).
    executor
        ``"local"``: a process pool on this machine; ``"ray"``: one Ray task per run (see
        :func:`unav_core.study.grid.executors.run_ray`). Either way this process stores the results.
    address
        Ray only: the cluster to join (``"auto"``: the one ``ray start`` runs here); ``None``
        starts a private Ray on this machine for the call.
    populations
        How runs that differ only by seed train together as one unit of work (one worker, one
        process), on either executor; default ``fn.populations`` if ``fn`` has one (the study's
        :func:`~unav_core.study.runs.kinds.run_spec` does), else every run alone. Per run nothing
        changes: its key, result file and failure record are its own; only runs without a stored
        result join a population.

    Returns
    -------
    GridReport
        Cached, computed and failed keys. Failures are recorded in ``<key>.error.json``, printed
        to stderr and retried by the next call; they are never dropped silently.
    Raises
    ------
    KeyboardInterrupt
        On SIGINT or SIGTERM (also in a background job, which starts with SIGINT ignored:
        :func:`~unav_core.processes.interrupt_on_signals`), after the workers are stopped; the runs
        stored so far stay, and the next call resumes with the rest.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"unknown executor {executor!r}: expected one of {', '.join(EXECUTORS)}")
    if address is not None and executor != "ray":
        raise ValueError(f"address={address!r} is for executor='ray'; the local executor has none")
    start = time.perf_counter()
    folder = runs_dir()
    todo: dict[str, RunSpec] = {}
    report = GridReport()
    for spec in specs:
        key = run_key(spec)
        if key in todo or key in report.cached:
            continue
        if result_path(key, folder=folder).exists():
            report.cached.append(key)
        else:
            todo[key] = spec
    bar = tqdm(total=len(report.cached) + len(todo), initial=len(report.cached), desc="runs",
               disable=not progress)
    tracker = Progress(bar)

    def record(key: str, outcome: Outcome | str) -> None:
        error = _store(key, todo[key], outcome, folder)
        if error is None:
            report.computed.append(key)
        else:
            report.failed[key] = error
        tracker.finished(failed=error is not None)

    if todo:
        _check_picklable(fn)
    populations = populations if populations is not None else getattr(fn, "populations", None)
    units, together = units_of(todo, populations), populations.run if populations is not None else None
    with interrupt_on_signals():  # SIGINT/SIGTERM raise here, also in a background job (SIGINT ignored)
        try:
            if executor == "ray" and units:
                run_ray(units, fn, record, tracker, address=address, workers=workers, together=together)
            elif units:
                workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
                if workers == 1 or len(units) == 1:
                    for unit in units:
                        tracker.started(len(unit))
                        for key, outcome in compute_unit(unit, fn, together):
                            record(key, outcome)
                else:
                    run_local(units, fn, record, tracker, workers=min(workers, len(units)), together=together)
        finally:
            bar.close()
    report.seconds = time.perf_counter() - start
    if report.failed:
        print(report.summary(), file=sys.stderr)
    return report


def _check_picklable(fn: Callable) -> None:
    try:
        pickle.dumps(fn)
    except Exception as exc:
        raise TypeError(f"run function {fn!r} cannot be sent to worker processes ({exc}); "
                        "define it at module level") from None


def _store(key: str, spec: RunSpec, outcome: Outcome | str, folder: Path) -> str | None:
    """Store a run's result under ``key`` (or record its error); return the error or None.

    ``outcome`` is what the worker sent back, or the executor's reason it has none.
    """
    if isinstance(outcome, str):
        error, trace = outcome, ""
    else:
        error, trace = outcome.error, outcome.traceback
    if error is None:
        try:
            _write_result(key, spec, outcome, folder)
            error_path(key, folder=folder).unlink(missing_ok=True)
            return None
        except Exception as exc:
            error, trace = f"{type(exc).__name__}: {exc}", traceback.format_exc()
    atomic_write_text(error_path(key, folder=folder), json.dumps(
        {"key": key, "spec": asdict(spec), "error": error, "traceback": trace}, indent=2))
    return error


def _write_result(key: str, spec: RunSpec, outcome: Outcome, folder: Path) -> None:
    clash = sorted(set(outcome.frame.columns) & set(SPEC_COLUMNS))
    if clash:
        raise ValueError(f"run function returned reserved spec columns {clash}; rename them "
                         "(load_results adds the spec columns itself)")
    table = pa.Table.from_pandas(outcome.frame, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[b"unav_spec"] = json.dumps({"key": key, "spec": asdict(spec), "code": outcome.code,
                                     "seconds": outcome.seconds}).encode()
    with atomic_path(result_path(key, folder=folder)) as tmp:
        pq.write_table(table.replace_schema_metadata(meta), tmp)


def load_results(specs: Sequence[RunSpec], *, missing: Literal["raise", "warn"] = "raise") -> pd.DataFrame:
    """Concatenate the stored results of ``specs``, each row tagged with its spec columns.

    Parameters
    ----------
    specs
        The runs to load (in this order).
    missing
        ``"raise"``: a run without a stored result raises :class:`GridError` naming it and its
        recorded error; ``"warn"``: such runs are left out with a warning listing them.
    """
    folder = runs_dir()
    frames, absent = [], []
    for spec in dict.fromkeys(specs):
        key = run_key(spec)
        path = result_path(key, folder=folder)
        if not path.exists():
            absent.append(f"{key} ({_describe(spec)}): {_recorded_error(key, folder)}")
            continue
        frame = pd.read_parquet(path)
        tags = {"run_key": key, "kind": spec.kind, "method": spec.method, "city": spec.city,
                "seed": spec.seed, "scenarios": ",".join(spec.scenarios), "profile": spec.profile,
                "overrides": json.dumps(spec.overrides, sort_keys=True)}
        frames.append(frame.assign(**tags)[[*SPEC_COLUMNS, *frame.columns]])
    if absent:
        message = f"{len(absent)} run(s) have no stored result:\n  " + "\n  ".join(absent)
        if missing == "raise":
            raise GridError(message + "\nrun the grid (run_grid) first")
        warnings.warn(message, stacklevel=2)
    if not frames:
        return pd.DataFrame(columns=list(SPEC_COLUMNS))
    return pd.concat(frames, ignore_index=True)


def _describe(spec: RunSpec) -> str:
    return f"{spec.kind} {spec.method} {spec.city} seed={spec.seed}"


def _recorded_error(key: str, folder: Path) -> str:
    path = error_path(key, folder=folder)
    if path.exists():
        return "failed: " + json.loads(path.read_text(encoding="utf-8"))["error"]
    return "not run yet"
