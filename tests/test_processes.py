"""The process guard's rules, in this process (the real-signal tests are in ``test_cli_signals.py``,
``test_reproduce.py`` and ``study/grid/test_executors.py``: every entry point stops on SIGINT and SIGTERM)."""

from __future__ import annotations

import os
import signal
import threading

import pytest

from unav_core.processes import STOP_SIGNALS, PeakMemory, interrupt_on_signals, stop_on_signals


@pytest.fixture()
def restore_handlers():
    before = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
    yield
    for sig, handler in before.items():
        signal.signal(sig, handler)


def test_interrupt_on_signals_raises_where_sigint_was_ignored_and_restores(restore_handlers):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a background job
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    with interrupt_on_signals():
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert signal.getsignal(signal.SIGTERM) is signal.default_int_handler
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            threading.Event().wait(1.0)  # the handler raises at the next bytecode
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_interrupt_on_signals_keeps_a_callers_own_handler(restore_handlers):
    def mine(_signum, _frame):
        raise AssertionError("not called here")

    signal.signal(signal.SIGINT, mine)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    with interrupt_on_signals():
        assert signal.getsignal(signal.SIGINT) is mine  # the outer guard (e.g. a command's) decides
        assert signal.getsignal(signal.SIGTERM) is signal.default_int_handler


def test_signal_guards_do_nothing_outside_the_main_thread(restore_handlers):
    seen = []

    def worker():
        with interrupt_on_signals(), stop_on_signals("stopped"):
            seen.append(signal.getsignal(signal.SIGINT))

    before = signal.getsignal(signal.SIGINT)
    thread = threading.Thread(target=worker)
    thread.start()
    thread.join()
    assert seen == [before]


def test_peak_memory_counts_this_process():
    with PeakMemory(interval_s=0.01) as memory:
        block = bytearray(64 * 2**20)
        threading.Event().wait(0.2)
    assert memory.peak_bytes >= len(block)
