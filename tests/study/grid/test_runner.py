import json
import os
import shutil
import signal
import subprocess
import sys
import uuid
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from unav_core.study.grid import versioning
from unav_core.study.grid.executors import Populations
from unav_core.study.grid.runner import (
    GridError,
    RunSpec,
    error_path,
    load_results,
    result_path,
    run_grid,
    run_key,
)
from unav_core.study.grid.versioning import PACKAGE_DIR, code_version, is_analysis_only, source_digest
from unav_core.study.registry.methods import method_label, methods_in


def random_walk_run(spec: RunSpec) -> pd.DataFrame:
    """A cheap real run: a seeded random walk on a ring of 10 nodes until it first returns home.

    Every call leaves a marker file (so tests count calls across processes). If the spec names a
    flag file that exists, the seed in ``fail_seed`` raises, or kills its own process with
    ``die: true``.
    """
    calls = Path(spec.overrides["calls_dir"])
    (calls / f"{spec.seed}-{uuid.uuid4().hex}").touch()
    if spec.seed == spec.overrides.get("fail_seed") and Path(spec.overrides["flag"]).exists():
        if spec.overrides.get("die"):
            os.kill(os.getpid(), signal.SIGKILL)
        raise RuntimeError(f"planned failure of seed {spec.seed}")
    rng = np.random.default_rng(spec.seed)
    node, steps = 0, 0
    while True:
        node = (node + rng.choice([-1, 1])) % 10
        steps += 1
        if node == 0:
            return pd.DataFrame({"episode": [0], "return_steps": [steps]})


def walks_together(specs) -> list[pd.DataFrame]:
    """A population unit of random walks: leaves ``<tmp>/populations/<seeds>-<id>``, then each walk."""
    folder = Path(specs[0].overrides["calls_dir"]).parent / "populations"
    folder.mkdir(exist_ok=True)
    (folder / f"{'_'.join(str(s.seed) for s in specs)}-{uuid.uuid4().hex}").touch()
    return [random_walk_run(s) for s in specs]


def _walk_population(spec: RunSpec):
    return None if spec.seed in spec.overrides.get("alone_seeds", ()) else replace(spec, seed=0)


WALK_POPULATIONS = Populations(_walk_population, lambda spec: 2, walks_together)
"""Walks differing only by seed go in populations of two (but the ``alone_seeds``)."""


def _populations(tmp_path) -> list[str]:
    folder = tmp_path / "populations"
    return sorted(p.name.split("-")[0] for p in folder.iterdir()) if folder.exists() else []


def _specs(tmp_path, seeds, **extra):
    calls = tmp_path / "calls"
    calls.mkdir(exist_ok=True)
    overrides = {"calls_dir": str(calls), "flag": str(tmp_path / "flag"), **extra}
    return [RunSpec("train_eval", "proposed", "erbil", s, ("dense",), "smoke", overrides) for s in seeds]


def _calls(tmp_path) -> dict[int, int]:
    counts: dict[int, int] = {}
    for p in (tmp_path / "calls").iterdir():
        seed = int(p.name.split("-")[0])
        counts[seed] = counts.get(seed, 0) + 1
    return counts


PINNED_CODE = "pinned-for-grid-tests"


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    # The resume tests compare keys across several grid calls; pin the code version so an edit to
    # any unav_core file meanwhile cannot change them. Real code versions: the key test below.
    monkeypatch.setattr(versioning, "code_version", lambda: PINNED_CODE)


def test_failed_run_is_recorded_and_only_it_is_recomputed(tmp_path):
    (tmp_path / "flag").touch()
    specs = _specs(tmp_path, [0, 1, 2, 3], fail_seed=2)
    first = run_grid(specs, random_walk_run, workers=2, progress=False)
    key2 = run_key(specs[2])
    assert sorted(first.computed) == sorted(run_key(s) for s in specs if s.seed != 2)
    assert first.failed == {key2: "RuntimeError: planned failure of seed 2"}
    assert json.loads(error_path(key2).read_text())["error"] == "RuntimeError: planned failure of seed 2"
    with pytest.raises(GridError, match="failed: RuntimeError: planned failure of seed 2"):
        load_results(specs)

    (tmp_path / "flag").unlink()
    second = run_grid(specs, random_walk_run, workers=2, progress=False)
    assert second.computed == [key2] and len(second.cached) == 3 and second.ok
    assert _calls(tmp_path) == {0: 1, 1: 1, 2: 2, 3: 1}
    assert not error_path(key2).exists()

    results = load_results(specs)
    assert results["seed"].tolist() == [0, 1, 2, 3]
    assert (results["method"] == "proposed").all() and (results["scenarios"] == "dense").all()
    again = [random_walk_run(s)["return_steps"].item() for s in specs]  # same seed, same result
    assert results["return_steps"].tolist() == again


@pytest.mark.parametrize("workers", [1, 2])
def test_runs_that_differ_by_seed_run_as_populations_and_stay_runs_of_their_own(tmp_path, workers):
    specs = _specs(tmp_path, range(5), alone_seeds=[4])
    report = run_grid(specs, random_walk_run, workers=workers, progress=False, populations=WALK_POPULATIONS)
    assert report.ok and sorted(report.computed) == sorted(run_key(s) for s in specs)
    assert _populations(tmp_path) == ["0_1", "2_3"]  # populations of up to two; seed 4 alone
    results = load_results(specs)  # one result per run, its own key and row, as if run alone
    assert results["return_steps"].tolist() == [random_walk_run(s)["return_steps"].item() for s in specs]
    result_path(run_key(specs[1])).unlink()  # a member without its result: only it runs again, alone
    again = run_grid(specs, random_walk_run, workers=workers, progress=False, populations=WALK_POPULATIONS)
    assert again.computed == [run_key(specs[1])] and len(again.cached) == 4
    assert _populations(tmp_path) == ["0_1", "2_3"] and _calls(tmp_path)[1] == 3
    pd.testing.assert_frame_equal(load_results(specs), results)


def test_grid_resumes_after_a_worker_process_is_killed(tmp_path):
    (tmp_path / "flag").touch()
    specs = _specs(tmp_path, range(6), fail_seed=1, die=True)
    first = run_grid(specs, random_walk_run, workers=2, progress=False)
    assert run_key(specs[1]) in first.failed and "worker process died" in first.failed[run_key(specs[1])]
    assert set(first.computed) | set(first.failed) == {run_key(s) for s in specs}
    assert all(result_path(k).exists() for k in first.computed)

    (tmp_path / "flag").unlink()
    second = run_grid(specs, random_walk_run, workers=2, progress=False)
    assert second.ok and sorted(second.computed) == sorted(first.failed)
    calls = _calls(tmp_path)
    assert all(calls[s.seed] == 1 for s in specs if run_key(s) in first.computed)
    assert len(load_results(specs)) == 6


def test_grid_process_killed_midway_resumes_without_recomputing(tmp_path):
    (tmp_path / "flag").touch()
    specs = _specs(tmp_path, [0, 1, 2, 3], fail_seed=2, die=True)
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); import test_runner as t; "
        "from pathlib import Path; t.versioning.code_version = lambda: t.PINNED_CODE; "
        "t.run_grid(t._specs(Path(sys.argv[2]), [0, 1, 2, 3], fail_seed=2, die=True), "
        "t.random_walk_run, workers=1, progress=False)"
    )
    env = {**os.environ, "UNAV_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run([sys.executable, "-c", script, str(Path(__file__).parent), str(tmp_path)],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    assert [result_path(run_key(s)).exists() for s in specs] == [True, True, False, False]

    (tmp_path / "flag").unlink()
    report = run_grid(specs, random_walk_run, workers=1, progress=False)
    assert sorted(report.cached) == sorted(run_key(s) for s in specs[:2])
    assert sorted(report.computed) == sorted(run_key(s) for s in specs[2:])
    assert _calls(tmp_path) == {0: 1, 1: 1, 2: 2, 3: 1}


def test_run_key_covers_config_and_code_version(tmp_path):
    base = RunSpec("train_eval", "ppo", "baghdad", 0, ("closures",), "quick", {"lr": 3e-4})
    variants = [
        RunSpec("train_eval", "ppo", "baghdad", 1, ("closures",), "quick", {"lr": 3e-4}),
        RunSpec("train_eval", "ppo", "baghdad", 0, ("closures",), "quick", {"lr": 1e-3}),
        RunSpec("train_eval", "sac", "baghdad", 0, ("closures",), "quick", {"lr": 3e-4}),
        RunSpec("train_eval", "ppo", "baghdad", 0, ("closures",), "smoke", {"lr": 3e-4}),
        RunSpec("train_eval", "ppo", "mosul", 0, ("closures",), "quick", {"lr": 3e-4}),
        RunSpec("plan_eval", "ppo", "baghdad", 0, ("closures",), "quick", {"lr": 3e-4}),
        RunSpec("train_eval", "ppo", "baghdad", 0, (), "quick", {"lr": 3e-4}),
    ]
    keys = {run_key(base), *(run_key(v) for v in variants)}
    assert len(keys) == 1 + len(variants)
    same = RunSpec("train_eval", "ppo", "Baghdad", 0, ["closures"], "quick", {"lr": 3e-4})
    assert run_key(same) == run_key(base) and same == base
    assert run_key(base, code="aaaa") != run_key(base, code="bbbb")
    assert run_key(base) == run_key(base, code=PINNED_CODE)
    assert len(code_version()) == 16  # the real digest (the module attribute is pinned)

    pkg = tmp_path / "pkg"
    shutil.copytree(PACKAGE_DIR, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = source_digest(pkg)
    assert len(before) == 16 and before == source_digest(pkg)
    with open(pkg / "study" / "grid" / "runner.py", "a") as fh:
        fh.write("\n# edited\n")
    assert source_digest(pkg) != before


def test_run_spec_rejects_bad_fields_and_labels_cover_every_method():
    with pytest.raises(ValueError, match="unknown method 'ppo2'"):
        RunSpec("train_eval", "ppo2", "erbil", 0)
    with pytest.raises(ValueError, match="unknown city 'london'"):
        RunSpec("train_eval", "ppo", "london", 0)
    with pytest.raises(ValueError, match="JSON-serialisable"):
        RunSpec("train_eval", "ppo", "erbil", 0, overrides={"x": object()})
    with pytest.raises(ValueError, match="sequence of names"):
        RunSpec("train_eval", "ppo", "erbil", 0, scenarios="dense")
    assert method_label("proposed", table="table8") == "Full proposed model"
    assert method_label("ppo_lstm", table="table7") == "DRL-LSTM"
    assert set(methods_in("table8")) - {"proposed"} == {"proposed_engineered", "no_lstm", "no_curriculum",
                                                       "distance_only", "no_shaping"}


def test_run_function_must_be_picklable_and_return_a_table(tmp_path):
    specs = _specs(tmp_path, [0, 1])
    with pytest.raises(TypeError, match="define it at module level"):
        run_grid(specs, lambda s: {"x": 1}, workers=1, progress=False)
    report = run_grid(specs[:1], _bad_columns_run, workers=1, progress=False)
    assert "reserved spec columns ['seed']" in report.failed[run_key(specs[0])]


def _bad_columns_run(spec: RunSpec) -> dict:
    return {"seed": spec.seed}


@pytest.mark.parametrize("edited, retrains", [
    ("agents/ppo/learner.py", True), ("env/core.py", True), ("tasks/curriculum.py", True),
    ("report/tables/study_tables.py", False), ("study/analysis/stats.py", False), ("report/check/verdicts.py", False),
])
def test_run_keys_follow_the_code_that_trains(tmp_path, edited, retrains):
    pkg = tmp_path / "pkg"
    shutil.copytree(PACKAGE_DIR, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    runs_before, library_before = source_digest(pkg, training_only=True), source_digest(pkg)
    with open(pkg / edited, "a") as fh:
        fh.write("\n# edited\n")
    assert (source_digest(pkg, training_only=True) != runs_before) is retrains
    assert source_digest(pkg) != library_before  # the outputs' provenance sees every edit


def test_the_run_function_imports_no_analysis_only_module():
    script = ("import sys, unav_core.study.runs.kinds, unav_core.study.grid.executors; "
              "print('\\n'.join(m for m in sys.modules if m.startswith('unav_core')))")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    for module in proc.stdout.split():
        relative = module.removeprefix("unav_core").lstrip(".").replace(".", "/")
        for path in (f"{relative}.py", f"{relative}/__init__.py"):
            if (PACKAGE_DIR / path).exists():
                assert not is_analysis_only(path), f"{module} runs inside a run but is left out of its key"
