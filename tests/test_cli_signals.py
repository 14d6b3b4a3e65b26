"""Real signals to a real ``unav`` process: it stops with one line and exit status 130, also when it
was started as a background job (SIGINT ignored on entry), and leaves no process of its group behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # what a shell does to a background job


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_unav_train_stops_on_a_signal_with_one_line_and_130(tmp_path, sig):
    env = {**os.environ, "UNAV_CACHE_DIR": str(tmp_path / "cache"), "PYTHONUNBUFFERED": "1"}
    command = [sys.executable, "-m", "unav_core.cli", "train", "--method", "ppo", "--city", "baghdad",
               "--seed", "0", "--profile", "smoke"]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=_ignore_sigint)
    deadline = time.monotonic() + 180
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(1.0)  # the first signals may land before the guard is in place: they are ignored, so repeat
        if proc.poll() is None:
            proc.send_signal(sig)
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("unav train did not stop on repeated signals within 180 s")
    out, err = proc.communicate()
    assert proc.returncode == 130, (proc.returncode, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
    lines = [line for line in err.splitlines() if line.startswith("stopped:")]
    assert lines == ["stopped: `unav train` was interrupted (SIGINT or SIGTERM). Run the same command again to "
                     "resume from the run's last checkpoint."], err[-2000:]
    for _ in range(50):
        if not _group_alive(proc.pid):
            break
        time.sleep(0.1)
    assert not _group_alive(proc.pid), "a process of unav train's group outlived it"
