"""The process guard every entry point uses: how a process stops, what it leaves, what it measures.

* :func:`stop_on_signals` — the ``unav`` commands (``train``, ``evaluate``, ``estimate``, ``data``,
  ``readme``): on SIGINT or SIGTERM print one line ("stopped … run again to resume"), end this
  process's children and exit with status 130.
* :func:`interrupt_on_signals` — long drivers that clean up themselves (:func:`unav_core.reproduce.reproduce`,
  :func:`unav_core.study.grid.runner.run_grid`): SIGINT and SIGTERM raise :class:`KeyboardInterrupt`,
  so their ``finally`` and ``except`` blocks stop kernels and workers on the way out.
* :func:`exit_with_parent` — grid workers die with the driver that spawned them, even when it is
  killed outright.
* :class:`PeakMemory` — the peak resident memory of a process and all its descendants.

Each works also where the shell that started the process ignores SIGINT (a background job, ``cmd &``):
it installs its own handler rather than trusting the inherited one. Outside the main thread (where
Python allows no signal handler) the signal guards do nothing. Thread limits are not here: they change
what a run computes (:func:`unav_core.study.grid.executors.limit_threads`).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)
"""The signals a user or a scheduler sends to stop a process (Ctrl-C, ``kill``)."""

STOPPED_EXIT_STATUS = 130
"""Exit status of a process stopped by a signal (128 + SIGINT, the shell's convention)."""

PR_SET_PDEATHSIG = 1
"""``prctl`` option (Linux ``<sys/prctl.h>``): signal this process gets when its parent dies."""


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def interrupt_on_signals() -> Iterator[None]:
    """Inside: SIGINT and SIGTERM raise :class:`KeyboardInterrupt`, also where SIGINT was ignored
    on entry (a background job) or SIGTERM would kill the process with no cleanup.

    A handler a caller installed itself (a Python function other than Python's own
    :func:`signal.default_int_handler`, e.g. :func:`stop_on_signals` around a command) is kept: the
    outermost guard decides. The previous handlers come back on exit.
    """
    if not _in_main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    for sig, handler in previous.items():
        if not callable(handler) or handler is signal.default_int_handler:
            signal.signal(sig, signal.default_int_handler)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


@contextmanager
def stop_on_signals(line: str) -> Iterator[None]:
    """Inside: on SIGINT or SIGTERM print ``line`` to stderr, end this process's children and exit
    with :data:`STOPPED_EXIT_STATUS` at once; the previous handlers come back on exit.

    Exiting from the handler, not by raising :class:`KeyboardInterrupt`, is safe because every write
    is atomic and a killed training run resumes from its checkpoint; an exception raised into
    PyTorch's C++ code would abort the process instead (``pybind11::error_already_set``).

    Parameters
    ----------
    line
        What the user reads: what stopped, what was kept and how to go on.
    """

    def stop(_signum, _frame) -> None:
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        print(f"\n{line}", file=sys.stderr, flush=True)  # on a line of its own, after any progress bar
        sys.stdout.flush()
        end_children()
        os._exit(STOPPED_EXIT_STATUS)

    if not _in_main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    for sig in STOP_SIGNALS:
        signal.signal(sig, stop)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def end_children(*, timeout_s: float = 5.0) -> None:
    """Terminate every descendant of this process and wait up to ``timeout_s`` seconds for them."""
    import psutil

    children = psutil.Process().children(recursive=True)
    for child in children:
        with contextlib.suppress(psutil.NoSuchProcess):
            child.terminate()
    psutil.wait_procs(children, timeout=timeout_s)


def exit_with_parent(parent_pid: int, *, poll_s: float = 0.5) -> None:
    """Make this process die as soon as ``parent_pid`` is no longer its parent.

    On Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``);
    elsewhere a daemon thread polls :func:`os.getppid` every ``poll_s`` seconds. A parent that
    died before this call is caught by the same check.
    """
    armed = False
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        armed = libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0
    if os.getppid() != parent_pid:
        os._exit(1)
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent_pid, poll_s), daemon=True,
                         name="exit-with-parent").start()


def _watch_parent(parent_pid: int, poll_s: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(poll_s)
    os._exit(1)


class PeakMemory:
    """Largest total RSS of this process and all its descendants (kernels, grid workers, SUMO),
    sampled every ``interval_s`` seconds in a background thread while the context is open.

    Attributes
    ----------
    peak_bytes
        The largest total seen so far (0 before the first sample).
    """

    def __init__(self, interval_s: float = 1.0) -> None:
        self.interval_s, self.peak_bytes = interval_s, 0

    def __enter__(self) -> PeakMemory:
        import psutil

        self._stop = threading.Event()
        me = psutil.Process()

        def sample() -> None:
            while not self._stop.wait(self.interval_s):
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
