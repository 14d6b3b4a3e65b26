"""Executors of the grid: a real local Ray gives the local pool's results, retries a killed task,
records a deterministic failure once; workers of either executor die with the driver."""

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pandas as pd
import psutil
import pytest
from test_runner import PINNED_CODE, WALK_POPULATIONS, _calls, _populations, _specs, random_walk_run

from unav_core.study.grid import runner, versioning
from unav_core.study.grid.runner import error_path, load_results, run_grid, run_key

HERE = Path(__file__).resolve().parent


def sleepy_run(spec: runner.RunSpec) -> dict:
    """A run that leaves ``<calls_dir>/<seed>-<pid>-<id>`` and, for the seeds in ``slow_seeds``,
    waits while the flag file exists (at most 120 s), so tests can signal it mid-run."""
    calls = Path(spec.overrides["calls_dir"])
    (calls / f"{spec.seed}-{os.getpid()}-{uuid.uuid4().hex}").touch()
    if spec.seed in spec.overrides.get("slow_seeds", ()):
        deadline = time.monotonic() + 120
        while Path(spec.overrides["flag"]).exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    return {"twice_seed": 2 * spec.seed, "pid": os.getpid()}


def worker_pids(tmp_path: Path, seeds, *, driver: subprocess.Popen | None = None,
                timeout_s: float = 90.0) -> dict[int, int]:
    """Seed -> pid of the worker running it, once every seed in ``seeds`` has started (an
    assertion error if ``driver`` exits first or the time runs out)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        markers = (tmp_path / "calls").iterdir() if (tmp_path / "calls").exists() else ()
        started = {int(p.name.split("-")[0]): int(p.name.split("-")[1]) for p in markers}
        if set(seeds) <= set(started):
            return {s: started[s] for s in seeds}
        if driver is not None and driver.poll() is not None:
            raise AssertionError(f"the driver exited ({driver.returncode}) before runs {sorted(seeds)} started:\n"
                                 f"{driver.stderr.read() if driver.stderr else ''}")
        time.sleep(0.1)
    raise AssertionError(f"runs {sorted(seeds)} did not start within {timeout_s} s")


def wait_gone(pids, *, timeout_s: float) -> list[int]:
    """Pids still alive (zombies count as gone) after up to ``timeout_s`` seconds."""
    deadline = time.monotonic() + timeout_s
    alive = list(pids)
    while alive and time.monotonic() < deadline:
        alive = [p for p in alive if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.1)
    return alive


def pin_code_version() -> None:
    """Pin the code version (as test_runner does) so edits to unav_core during a test keep its keys."""
    versioning.code_version = lambda: PINNED_CODE


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setattr(versioning, "code_version", lambda: PINNED_CODE)


@pytest.fixture(scope="module")
def local_ray():
    """A real local Ray with two CPUs; its workers import this folder's run functions and pin the
    code version like the driver."""
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(HERE)},
                          "worker_process_setup_hook": "test_executors.pin_code_version"})
    yield ray
    ray.shutdown()


def test_ray_gives_the_local_executors_results(tmp_path, monkeypatch, local_ray):
    specs = _specs(tmp_path, range(6))
    local = run_grid(specs, random_walk_run, workers=2, progress=False)
    expected = load_results(specs)
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "ray_cache"))
    remote = run_grid(specs, random_walk_run, executor="ray", progress=False)
    assert local.ok and remote.ok and len(remote.computed) == 6
    pd.testing.assert_frame_equal(load_results(specs).drop(columns="run_key"), expected.drop(columns="run_key"))
    again = run_grid(specs, random_walk_run, executor="ray", progress=False)
    assert len(again.cached) == 6 and not again.computed
    assert _calls(tmp_path) == {s: 2 for s in range(6)}  # once per executor, none on the cached call


def test_ray_runs_populations_as_one_task_each(tmp_path, local_ray):
    specs = _specs(tmp_path, range(5), alone_seeds=[4])
    report = run_grid(specs, random_walk_run, executor="ray", progress=False, populations=WALK_POPULATIONS)
    assert report.ok and len(report.computed) == 5
    assert _populations(tmp_path) == ["0_1", "2_3"]
    assert load_results(specs)["return_steps"].tolist() == [random_walk_run(s)["return_steps"].item() for s in specs]


def test_ray_retries_a_task_whose_worker_is_killed(tmp_path, local_ray):
    (tmp_path / "flag").touch()
    specs = _specs(tmp_path, range(4), slow_seeds=[1])

    def kill_seed_1():
        os.kill(worker_pids(tmp_path, [1])[1], signal.SIGKILL)
        (tmp_path / "flag").unlink()

    killer = threading.Thread(target=kill_seed_1)
    killer.start()
    report = run_grid(specs, sleepy_run, executor="ray", progress=False)
    killer.join()
    assert report.ok and len(report.computed) == 4
    assert _calls(tmp_path)[1] == 2  # killed once, retried once
    assert load_results(specs)["twice_seed"].tolist() == [0, 2, 4, 6]


def test_ray_records_a_deterministic_failure_once(tmp_path, local_ray):
    (tmp_path / "flag").touch()
    specs = _specs(tmp_path, range(3), fail_seed=1)
    report = run_grid(specs, random_walk_run, executor="ray", progress=False)
    key = run_key(specs[1])
    assert report.failed == {key: "RuntimeError: planned failure of seed 1"}
    assert "planned failure" in error_path(key).read_text()
    assert _calls(tmp_path) == {0: 1, 1: 1, 2: 1}  # raised once, not retried


def test_ray_refuses_a_worker_with_other_code(tmp_path, monkeypatch, local_ray):
    monkeypatch.setattr(versioning, "code_version", lambda: "driver-code")
    report = run_grid(_specs(tmp_path, [0]), random_walk_run, executor="ray", progress=False)
    assert "install the same code on every node" in next(iter(report.failed.values()))


def test_executor_arguments_are_checked(tmp_path):
    specs = _specs(tmp_path, [0])
    with pytest.raises(ValueError, match="unknown executor 'dask'"):
        run_grid(specs, random_walk_run, executor="dask")
    with pytest.raises(ValueError, match="address='auto' is for executor='ray'"):
        run_grid(specs, random_walk_run, address="auto")


DRIVER = """
import sys
sys.path.insert(0, sys.argv[1])
from pathlib import Path
import test_executors as t
t.run_grid(t._specs(Path(sys.argv[2]), [0, 1], slow_seeds=[0, 1]), t.sleepy_run, workers=2,
           executor=sys.argv[3], progress=False)
"""


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # what a shell does to a background job


@pytest.mark.parametrize(("executor", "sig"), [("local", signal.SIGKILL), ("local", signal.SIGINT),
                                               ("local", signal.SIGTERM), ("ray", signal.SIGKILL),
                                               ("ray", signal.SIGINT)])
def test_workers_die_with_their_driver(tmp_path, executor, sig):
    """SIGKILL, SIGINT or SIGTERM of the grid's driver mid-run: its workers (and a private Ray) leave
    no process behind. The signal goes to the driver alone, so the driver itself must stop workers
    that never saw it (a plain pool shutdown would wait for the running runs). The driver is a plain
    script started as a background job is (SIGINT ignored on entry): ``run_grid`` itself makes
    SIGINT and SIGTERM raise."""
    (tmp_path / "flag").touch()
    env = {**os.environ, "UNAV_CACHE_DIR": str(tmp_path / "cache"), "PYTHONPATH": str(HERE)}
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, str(HERE), str(tmp_path), executor], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True,
                              preexec_fn=_ignore_sigint)
    try:
        workers = worker_pids(tmp_path, [0, 1], driver=driver)
        family = [p.pid for p in psutil.Process(driver.pid).children(recursive=True)]
        assert set(workers.values()) <= set(family)
        os.kill(driver.pid, sig)
        _, err = driver.communicate(timeout=15)
        assert wait_gone(family, timeout_s=15) == []
        if sig != signal.SIGKILL:
            assert driver.returncode != 0 and b"KeyboardInterrupt" in err
    finally:
        if driver.poll() is None:
            driver.kill()
