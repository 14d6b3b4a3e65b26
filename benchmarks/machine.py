"""The machine a benchmark ran on, and where its figures go: the one module every benchmark script imports.

It imports no benchmark script (a leaf: ``tests/test_architecture.py`` checks that the scripts import
one another without a cycle) and neither torch nor the study code, so a script can call it before
anything heavy is loaded.

* :func:`machine` — commit (and whether ``unav_core/`` or ``benchmarks/`` differ from it), date, CPU
  model, cores, 1-minute load average and torch version, recorded beside every figure;
* :func:`describe` — the same as one line, printed at the top of a script's output;
* :func:`results_path` and :func:`write_results` — ``benchmarks/results/<name>.json``, written
  atomically (an interrupted run leaves the previous file whole).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
from collections.abc import Mapping
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from unav_core.cache import atomic_write_text

REPO = Path(__file__).resolve().parent.parent
RESULTS_DIR = REPO / "benchmarks" / "results"


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), else :func:`platform.processor`, else ``"unknown"``."""
    try:
        lines = Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines()
    except OSError:
        lines = []
    model = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), "")
    return model or platform.processor() or "unknown"


def _git(*args: str) -> subprocess.CompletedProcess | None:
    try:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None


def machine() -> dict[str, Any]:
    """Where and on what a measurement ran.

    Returns
    -------
    dict
        ``commit`` (``"unknown"`` outside a git clone), ``code_modified_since_commit`` (whether
        ``unav_core/`` or ``benchmarks/`` differ from it; None when git cannot tell), ``date`` (UTC,
        ISO 8601), ``cpu`` (:func:`cpu_model`), ``cores``, ``load_average_1min`` (at the call: other
        work on the machine moves absolute rates) and ``torch`` (its version, None if not installed).
    """
    head = _git("rev-parse", "HEAD")
    commit = head.stdout.strip() if head is not None and head.returncode == 0 else "unknown"
    diff = _git("diff", "--quiet", "HEAD", "--", "unav_core", "benchmarks")
    modified = None if diff is None or diff.returncode not in (0, 1) else diff.returncode == 1
    try:
        torch_version = version("torch")
    except PackageNotFoundError:
        torch_version = None
    return {"commit": commit, "code_modified_since_commit": modified,
            "date": datetime.now(UTC).isoformat(timespec="seconds"), "cpu": cpu_model(), "cores": os.cpu_count(),
            "load_average_1min": os.getloadavg()[0], "torch": torch_version}


def describe(info: Mapping[str, Any]) -> str:
    """One line of :func:`machine`'s record: ``"AMD EPYC, 2 cores, load average 0.9, commit 17756d268845"``."""
    modified = " (code modified since)" if info["code_modified_since_commit"] else ""
    return (f"{info['cpu']}, {info['cores']} cores, load average {info['load_average_1min']:.1f}, "
            f"commit {info['commit'][:12]}{modified}")


def results_path(name: str) -> Path:
    """``benchmarks/results/<name>.json``: where the script ``name`` writes its figures by default."""
    return RESULTS_DIR / f"{name}.json"


def write_results(path: Path, results: Mapping[str, Any]) -> None:
    """Write ``results`` as indented JSON with sorted keys to ``path``, atomically (folders created)."""
    atomic_write_text(path, json.dumps(results, indent=2, sort_keys=True) + "\n")
