"""Where the runs of the grid execute: a local process pool or a Ray cluster.

Both executors do the same thing with a unit of work — one run, or a population of runs that
train together (:class:`Populations`): a worker calls :func:`compute_unit` (the run function, its
error caught) and sends one :class:`Outcome` per run back to the driver, which stores it
(:func:`unav_core.study.grid.runner.run_grid` writes the content-keyed result store). Only the driver
writes results, so resume, failure records and the skip-what-is-done logic do not depend on the
executor, and a cluster needs no shared result folder.

Stopping: a local worker exits when the process that started it dies (:func:`~unav_core.processes.exit_with_parent`);
an interrupted driver (Ctrl-C) kills its workers (local) or cancels its tasks (Ray) before the
interrupt propagates. A cluster kills the tasks of a driver that died. A private Ray (no address)
is watched by a guardian process (:func:`guard`) that kills whatever of it outlives the driver:
Ray's own fate sharing leaves its dashboard and runtime-env agents behind when the driver is
killed outright.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

import pandas as pd
import psutil

from ...cache import cache_dir
from ...processes import exit_with_parent
from ..registry.spec import RunSpec
from . import versioning

EXECUTORS: tuple[str, ...] = ("local", "ray")
"""Names accepted by ``run_grid(executor=...)`` and ``unav reproduce --executor``."""

RAY_MAX_RETRIES = 2
"""Times Ray resubmits a run whose worker process died (a run that raises is never resubmitted)."""


@dataclass
class Outcome:
    """What a worker sends back for one run.

    Parameters
    ----------
    frame
        The run's result (``None`` if it failed).
    error
        ``"Type: message"`` of the exception the run raised (``None`` if it succeeded).
    traceback
        Formatted traceback of that exception (empty on success).
    seconds
        Wall time of the run function in the worker.
    code
        :func:`unav_core.study.grid.versioning.code_version` as the worker sees it on its own disk.
    """

    frame: pd.DataFrame | None
    error: str | None
    traceback: str
    seconds: float
    code: str


class Progress:
    """The driver's progress bar: done / running / failed runs.

    Parameters
    ----------
    bar
        A tqdm bar whose total is the whole grid (cached runs counted as done).
    """

    def __init__(self, bar) -> None:
        self.bar = bar
        self.running = 0
        self.failed = 0

    def started(self, runs: int = 1) -> None:
        """``runs`` runs were handed to a worker."""
        self.running += runs
        self._show()

    def finished(self, *, failed: bool) -> None:
        """A run came back (stored or failed)."""
        self.running -= 1
        self.failed += int(failed)
        self.bar.update(1)
        self._show()

    def _show(self) -> None:
        self.bar.set_postfix(running=self.running, failed=self.failed, refresh=False)


@dataclass(frozen=True)
class Populations:
    """How a run function trains runs that differ only by seed as one population (one unit of work).

    Parameters
    ----------
    key
        ``key(spec)``: runs with equal keys train together; ``None``: the run trains alone.
    size
        ``size(spec)``: at most this many runs in one population.
    run
        ``run(specs)``: the run function's results of ``specs`` (one each, in order), trained together.
    """

    key: Callable[[RunSpec], Any]
    size: Callable[[RunSpec], int]
    run: Callable[[Sequence[RunSpec]], list[Any]]


Unit = tuple[tuple[str, RunSpec], ...]
"""One unit of work: the (key, spec) of each run in it (one run, or a population)."""


def units_of(todo: Mapping[str, RunSpec], populations: Populations | None) -> list[Unit]:
    """``todo`` cut into units: the runs of one population key, in ``todo``'s order, in chunks of at
    most its size; every other run alone."""
    groups: dict[Any, list[tuple[str, RunSpec]]] = {}
    for key, spec in todo.items():
        group = populations.key(spec) if populations is not None else None
        groups.setdefault(("alone", key) if group is None else ("population", group), []).append((key, spec))
    units = []
    for runs in groups.values():
        size = max(1, populations.size(runs[0][1])) if populations is not None else 1
        units += [tuple(runs[i:i + size]) for i in range(0, len(runs), size)]
    return units


Record = Callable[[str, "Outcome | str"], None]
"""``record(key, outcome)``: the driver's callback for a finished run; a string instead of an
:class:`Outcome` is an error of the executor itself (worker died, node lost)."""


def compute(spec: RunSpec, fn: Callable[[RunSpec], Any]) -> Outcome:
    """Call ``fn(spec)`` and return its result as a frame, or the error it raised.

    A dict result becomes a one-row frame; any other type is an error of the run.
    """
    t0 = time.perf_counter()
    try:
        frame = as_frame(fn(spec))
        return Outcome(frame, None, "", time.perf_counter() - t0, versioning.code_version())
    except Exception as exc:
        return Outcome(None, f"{type(exc).__name__}: {exc}", traceback.format_exc(),
                       time.perf_counter() - t0, versioning.code_version())


def compute_unit(unit: Unit, fn: Callable[[RunSpec], Any], together: Callable[[Sequence[RunSpec]], list[Any]] | None
                 ) -> list[tuple[str, Outcome]]:
    """:func:`compute` for a unit: a single run by ``fn``, a population by ``together`` (each run's
    ``seconds`` its share of the population's wall time; an error fails every run of it)."""
    if len(unit) == 1 or together is None:
        return [(key, compute(spec, fn)) for key, spec in unit]
    t0 = time.perf_counter()
    try:
        frames = [as_frame(result) for result in together([spec for _, spec in unit])]
        seconds = (time.perf_counter() - t0) / len(unit)
        return [(key, Outcome(frame, None, "", seconds, versioning.code_version()))
                for (key, _), frame in zip(unit, frames, strict=True)]
    except Exception as exc:
        failed = Outcome(None, f"{type(exc).__name__}: {exc}", traceback.format_exc(), time.perf_counter() - t0,
                         versioning.code_version())
        return [(key, failed) for key, _ in unit]


def as_frame(result: pd.DataFrame | Mapping[str, Any]) -> pd.DataFrame:
    """Return a run function's result as a frame with a fresh index."""
    if isinstance(result, pd.DataFrame):
        return result.reset_index(drop=True)
    if isinstance(result, Mapping):
        return pd.DataFrame([dict(result)])
    raise TypeError(f"run function must return a pandas DataFrame or a dict, got {type(result).__name__}")


def worker_threads(workers: int, cores: int | None = None) -> int:
    """Math-library threads of each of ``workers`` local workers sharing ``cores`` (default:
    ``os.cpu_count()``): an equal share, at least one."""
    return max(1, (cores or os.cpu_count() or 1) // workers)


def limit_threads(threads: int) -> None:
    """Limit this process's math-library and torch threads so workers do not oversubscribe cores."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(threads)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)


def _init_local_worker(threads: int, parent_pid: int) -> None:
    exit_with_parent(parent_pid)
    limit_threads(threads)


def run_local(units: Sequence[Unit], fn: Callable, record: Record, progress: Progress, *,
              workers: int, together: Callable | None = None) -> None:
    """Run ``units`` in ``workers`` spawned processes (a population by ``together``), calling ``record`` per run.

    At most ``workers`` units are in flight. A worker that dies fails the runs in flight (the pool
    cannot tell whose run killed it) and the rest go to a fresh pool, a unit the broken pool
    refused at submission included. Ctrl-C (or any exception in the driver) kills the workers
    before it propagates.
    """
    threads = worker_threads(workers)
    context = multiprocessing.get_context("spawn")

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_local_worker,
                                   initargs=(threads, os.getpid()))

    pool, broken = new_pool(), False
    pending = iter(units)
    carried: Unit | None = None  # a unit the broken pool refused, first in line for the fresh one
    in_flight: dict[Future, Unit] = {}
    try:
        while True:
            while not broken and len(in_flight) < workers and (unit := carried or next(pending, None)) is not None:
                carried = None
                try:
                    in_flight[pool.submit(compute_unit, unit, fn, together)] = unit
                except BrokenProcessPool:  # a worker died since the last wait returned
                    broken, carried = True, unit
                    break
                progress.started(len(unit))
            if broken and not in_flight:
                pool.shutdown(wait=True)
                pool, broken = new_pool(), False
                continue
            if not in_flight:
                break
            done, _ = wait(in_flight, return_when=FIRST_COMPLETED)
            for future in done:
                unit = in_flight.pop(future)
                try:
                    outcomes: list[tuple[str, Outcome | str]] = future.result()
                except BrokenProcessPool as exc:
                    broken = True
                    outcomes = [(key, f"worker process died ({exc}) before this run was stored; "
                                      "run the grid again to resume") for key, _ in unit]
                for key, outcome in outcomes:
                    record(key, outcome)
    except BaseException:
        _kill_pool(pool)
        raise
    pool.shutdown(wait=True)


def _kill_pool(pool: ProcessPoolExecutor) -> None:
    """Kill a pool's workers now (a plain shutdown would wait for the running runs)."""
    workers = list((pool._processes or {}).values())  # the pool has no public way to kill them
    for process in workers:
        process.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in workers:
        process.join(timeout=5)


def driver_environment() -> dict[str, str]:
    """The driver's ``UNAV_*`` settings, its cache folder resolved, for the tasks it sends out:
    a task reads the road data and the cache at the driver's paths on whichever node it runs."""
    settings = {name: value for name, value in os.environ.items() if name.startswith("UNAV_")}
    return {**settings, "UNAV_CACHE_DIR": str(cache_dir())}


def _ray_task(unit: Unit, fn: Callable, together: Callable | None, environment: Mapping[str, str]
              ) -> list[tuple[str, Outcome]]:
    """One unit in a Ray worker: the driver's ``UNAV_*`` settings, one torch thread, :func:`compute_unit`."""
    os.environ.update(environment)
    limit_threads(1)
    return compute_unit(unit, fn, together)


def run_ray(units: Sequence[Unit], fn: Callable, record: Record,
            progress: Progress, *, address: str | None, workers: int | None,
            max_retries: int = RAY_MAX_RETRIES, together: Callable | None = None) -> None:
    """Run ``units`` as Ray tasks (one CPU each; a population by ``together``), calling ``record`` per run.

    Every task gets :func:`driver_environment`: it opens the road data and the cache (worlds,
    training checkpoints) at the driver's paths, which must exist on every node, as shared
    storage for a retried run to resume its checkpoint on another node.

    Parameters
    ----------
    address
        Ray cluster to join (``"auto"``: the one ``ray start`` runs on this node); ``None``
        starts a private local Ray with every core, stopped again at the end. An already
        initialised Ray (``ray.init`` by the caller) is used as it is.
    workers
        At most this many units in flight; ``None``: as many as the cluster has CPUs (re-read as
        nodes join).
    max_retries
        Times a run whose worker died is resubmitted; a run that raises is recorded, not retried.
    """
    import ray

    started = not ray.is_initialized()
    guardian = None
    if started:
        before = {p.pid for p in psutil.Process().children(recursive=True)}
        ray.init(address=address, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
        if address is None:
            guardian = guard([p for p in psutil.Process().children(recursive=True) if p.pid not in before])
    task = ray.remote(num_cpus=1, max_retries=max_retries)(_ray_task)
    environment = driver_environment()
    pending = iter(units)
    in_flight: dict[Any, Unit] = {}
    try:
        while True:
            capacity = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
            while len(in_flight) < capacity and (unit := next(pending, None)) is not None:
                in_flight[task.remote(unit, fn, together, environment)] = unit
                progress.started(len(unit))
            if not in_flight:
                break
            done, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in done:
                unit = in_flight.pop(ref)
                for key, outcome in _ray_outcomes(ray, ref, unit, max_retries):
                    record(key, outcome)
    except BaseException:
        for ref in in_flight:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
        if guardian is not None:
            guardian.communicate(timeout=30)


def guard(processes: list[psutil.Process]) -> subprocess.Popen:
    """Start a guardian that kills ``processes`` as soon as this process dies or is done.

    The guardian (its own session, so Ctrl-C does not reach it) waits for end-of-file on its
    stdin, a pipe from this process: the pipe closes when this process exits, however it exits,
    or when the caller closes it (``communicate()``). It then SIGKILLs those of ``processes``
    that still run (matched by pid and start time, so a reused pid is left alone) and exits.
    """
    ids = [f"{p.pid}:{p.create_time()!r}" for p in processes]
    return subprocess.Popen([sys.executable, "-c", "from unav_core.study.grid.executors import _guardian; _guardian()",
                             *ids], stdin=subprocess.PIPE, start_new_session=True)


def _guardian() -> None:
    sys.stdin.buffer.read()
    for item in sys.argv[1:]:
        pid, created = item.split(":")
        try:
            process = psutil.Process(int(pid))
            if process.create_time() == float(created):
                process.kill()
        except psutil.NoSuchProcess:
            pass


def _ray_outcomes(ray, ref, unit: Unit, max_retries: int) -> list[tuple[str, Outcome | str]]:
    """The outcomes of a finished task's runs, or why they have none: Ray could not start the run
    function (e.g. it is not importable there), its worker died on every try, or the worker runs
    other code than the driver."""
    try:
        outcomes: list[tuple[str, Outcome]] = ray.get(ref)
    except ray.exceptions.RayTaskError as exc:  # raised outside the run function: not retried
        lines = [line for line in str(exc).splitlines() if line.strip()]
        why = f"Ray could not run the task on its worker: {lines[-1] if lines else type(exc).__name__}"
        return [(key, why) for key, _ in unit]
    except ray.exceptions.RayError as exc:  # the worker or its node died on every try
        lines = str(exc).splitlines()
        why = (f"Ray task lost after {max_retries} retries ({type(exc).__name__}: "
               f"{lines[0] if lines else ''}); run the grid again to resume")
        return [(key, why) for key, _ in unit]
    driver_code = versioning.code_version()
    return [(key, outcome if outcome.code == driver_code else
             f"the worker runs unav_core code version {outcome.code}, the driver "
             f"{driver_code}: install the same code on every node of the cluster") for key, outcome in outcomes]
