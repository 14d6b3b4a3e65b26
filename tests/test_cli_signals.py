"""Real signals to a real ``unav`` process: it stops with one line and exit status 130, also when it
was started as a background job (SIGINT ignored on entry) and when the signal lands in the middle of
training (inside PyTorch), and leaves no process of its group behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

STOPPED = ("stopped: `unav train` was interrupted (SIGINT or SIGTERM). Run the same command again to resume "
           "from the run's last checkpoint.")


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # what a shell does to a background job


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _read_all(stream, into: bytearray) -> None:
    for chunk in iter(lambda: stream.read1(4096), b""):
        into.extend(chunk)


# at the start only SIGINT: a background job ignores it until the handler is in place, while a SIGTERM
# that early ends the process by default before it has started anything
@pytest.mark.parametrize(("sig", "when"), [(signal.SIGINT, "at_start"), (signal.SIGINT, "while_training"),
                                           (signal.SIGTERM, "while_training")],
                         ids=["SIGINT-at_start", "SIGINT-while_training", "SIGTERM-while_training"])
def test_unav_train_stops_on_a_signal_with_one_line_and_130(tmp_path, sig, when):
    env = {**os.environ, "UNAV_CACHE_DIR": str(tmp_path / "cache"), "PYTHONUNBUFFERED": "1"}
    command = [sys.executable, "-m", "unav_core.cli", "train", "--method", "ppo", "--city", "baghdad",
               "--seed", "0", "--profile", "smoke"]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True, preexec_fn=_ignore_sigint)
    err = bytearray()
    reader = threading.Thread(target=_read_all, args=(proc.stderr, err), daemon=True)
    reader.start()
    deadline = time.monotonic() + 180
    if when == "while_training":  # the progress bar's rate shows once episodes are being trained
        while b"ep/s" not in err and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        assert proc.poll() is None, "training ended before the signal could be sent"
        proc.send_signal(sig)
    while proc.poll() is None and time.monotonic() < deadline:
        if when == "at_start":  # signals before the handler is in place are ignored: repeat them
            proc.send_signal(sig)
        time.sleep(1.0)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("unav train did not stop on the signal within 180 s")
    out = proc.stdout.read()
    reader.join(timeout=10)
    text = err.decode(errors="replace")
    assert proc.returncode == 130, (proc.returncode, text[-2000:])
    assert "Traceback" not in text and "terminate called" not in text, text[-2000:]
    assert [line for line in text.splitlines() if line.startswith("stopped:")] == [STOPPED], text[-2000:]
    assert b"trained ppo" not in out  # it stopped, it did not finish
    for _ in range(50):
        if not _group_alive(proc.pid):
            break
        time.sleep(0.1)
    assert not _group_alive(proc.pid), "a process of unav train's group outlived it"


def test_a_command_run_in_process_gives_back_the_signal_handlers(capsys):
    from unav_core.cli import main

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert main(["data", "list"]) == 0
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    assert "baghdad" in capsys.readouterr().out
