"""The reproduce runner: papermill execution, skipping unchanged notebooks, clear failures."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import psutil
import pytest
from hand_notebooks import write_notebook

from unav_core.cli import main
from unav_core.reproduce import NotebookError, always_run, estimate_pace, eta_seconds, notebooks, reproduce

STUDY_TESTS = Path(__file__).resolve().parent / "study" / "grid"
sys.path.insert(0, str(STUDY_TESTS))
from test_executors import wait_gone, worker_pids  # noqa: E402


def test_every_notebook_has_a_parameters_cell():
    import nbformat
    from papermill.translators import PythonTranslator

    books = notebooks()
    assert books and books[0].name == "01_dataset.ipynb"
    for book in books:
        nb = nbformat.read(book, as_version=4)
        tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, f"{book.name} needs exactly one cell tagged 'parameters'"
        names = {p.name for p in PythonTranslator.inspect(tagged[0])}
        assert {"profile", "out_dir"} <= names, f"{book.name}: papermill cannot parse its parameters"
        if "results.study_results(" in "".join(c.source for c in nb.cells):  # notebooks that run the grid
            assert {"workers", "executor", "address", "overrides"} <= names, book.name


def test_the_check_runs_after_every_notebook_whose_outputs_it_reads():
    books = notebooks()
    check = [b for b in books if always_run(b)]
    assert [b.name for b in check] == ["11_check.ipynb"] and books[-1] == check[0]
    others = [b.name for b in books[:-1]]
    assert others == sorted(others) and "14_mechanisms.ipynb" in others
    assert notebooks(["11", "02"])[-1].name == "11_check.ipynb"  # a selection keeps the rule


TABLES = ("table2_dataset", "scenarios", "dataset_states", "table5_cities", "table6_baselines",
          "table7_city_methods", "table8_ablation", "fig2_scenarios", "generalization", "convergence_episodes",
          "runs", "collapse", "performance_profiles", "spatial_holdout", "budget_curve", "deviations",
          "one_switch_deviations", "mechanism_memory", "mechanism_information", "mechanism_dynamics",
          "mechanism_fair_baselines", "mechanism_fair_baselines_selected", "mechanism_budget", "mechanism_findings")
FIGURES = ("fig_city_networks", "fig2_scenarios", "fig3_learning_curves", "fig4_paths", "fig_performance_profiles",
           "fig_budget_curve")


def test_smoke_profile_end_to_end(tmp_path):
    """Every notebook runs under papermill on the smoke profile and writes its outputs; a second
    run skips every notebook whose inputs are unchanged (all but the always-run check)."""
    out, runs = tmp_path / "out", tmp_path / "runs"
    logs: list[str] = []
    reproduce("smoke", out_dir=out, runs_dir=runs, log=logs.append)
    for name in TABLES:
        assert (out / "paper_tables" / f"{name}.csv").exists(), name
        assert (out / "paper_tables" / f"{name}.md").exists(), name
    for name in FIGURES:
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000, name
    assert list((out / "figures").glob("fig_traffic_*.png"))
    report = (out / "paper_tables" / "check_report.md").read_text()
    assert "## Claims" in report and "headline_success" in report
    table2 = pd.read_csv(out / "paper_tables" / "table2_dataset.csv")
    assert table2["city"].tolist() == ["baghdad", "mosul", "basra", "najaf", "diyala", "erbil"]
    assert (table2.loc[table2.city.isin(["basra", "najaf", "diyala"]), "status"] == "no data").all()
    assert table2.loc[table2.city == "basra", "nodes"].isna().all()
    assert "OpenStreetMap" in (out / "paper_tables" / "table2_dataset.md").read_text()
    t6 = pd.read_csv(out / "paper_tables" / "table6_baselines.csv")
    assert {"astar", "astar_replan", "oracle", "ppo", "ppo_lstm", "sac", "proposed"} <= set(t6["method"])
    assert t6["success_rate_pct"].between(0, 100).all()
    assert (t6["n_runs"] >= 1).all() and {"n_collapsed", "p_proposed_better"} <= set(t6.columns)
    runs_csv = pd.read_csv(out / "paper_tables" / "runs.csv")
    assert {"unseen_city", "seen_area", "unseen_area", "held_out"} <= set(runs_csv["eval_set"])
    t5 = pd.read_csv(out / "paper_tables" / "table5_cities.csv")
    assert (t5.loc[t5.city.isin(["basra", "najaf", "diyala"]), "status"] == "no data").all()
    logs.clear()
    reproduce("smoke", out_dir=out, runs_dir=runs, log=logs.append)
    skipped = [line for line in logs if "skipped" in line]
    assert len(skipped) == len(notebooks()) - 1, logs


def test_failing_notebook_names_itself(tmp_path, monkeypatch):

    import unav_core.reproduce as rep

    folder = tmp_path / "nbs"
    write_notebook(folder / "01_broken.ipynb", "raise ValueError('broken on purpose')")
    monkeypatch.setattr(rep, "NOTEBOOK_DIR", folder)
    with pytest.raises(NotebookError, match=r"01_broken.ipynb failed in cell .*ValueError: broken on purpose"):
        reproduce("smoke", out_dir=tmp_path, runs_dir=tmp_path / "runs")
    assert not (tmp_path / "runs" / ".01_broken.stamp").exists()


def test_unknown_profile_is_a_clear_error(capsys):
    with pytest.raises(ValueError, match="unknown profile 'fast'.*smoke"):
        reproduce("fast")
    assert main(["data", "build", "atlantis"]) == 1
    assert "unknown city 'atlantis'" in capsys.readouterr().err


GRID_CELL = """import sys
sys.path.insert(0, {tests!r})
from pathlib import Path
import test_executors as t
report = t.run_grid(t._specs(Path({tmp!r}), [0, 1, 2, 3], slow_seeds=[2, 3]), t.sleepy_run, workers=2,
                    executor=executor, address=address, progress=False)
report.raise_on_failure()"""

CLI = """import sys
from pathlib import Path
import unav_core.reproduce as r
r.NOTEBOOK_DIR, r.REPO_ROOT = Path(sys.argv[1]), Path(sys.argv[2])
from unav_core.cli import main
sys.exit(main(sys.argv[3:]))"""


def _grid_notebook(folder: Path, tmp: Path) -> None:
    """``01_grid.ipynb``: a real grid of four runs (two fast, two that wait for a flag file)."""

    write_notebook(folder / "01_grid.ipynb", GRID_CELL.format(tests=str(STUDY_TESTS), tmp=str(tmp)),
                   parameters='profile = "smoke"\nout_dir = ".."\nexecutor = "local"\naddress = None')


@pytest.mark.parametrize(("executor", "sig"), [("local", signal.SIGINT), ("local", signal.SIGKILL),
                                               ("ray", signal.SIGINT)])
def test_stopping_reproduce_leaves_nothing_behind_and_a_rerun_resumes(tmp_path, monkeypatch, executor, sig):
    """Ctrl-C (SIGINT to the process group) or SIGKILL of ``unav reproduce`` mid-grid: the kernel,
    the grid workers (and a private Ray) are gone within seconds; the rerun computes only the
    runs that had not finished (the finished ones come from the cache)."""
    from unav_core.study.grid.versioning import code_version

    code = code_version()
    books, repo = tmp_path / "nbs", tmp_path / "repo"
    _grid_notebook(books, tmp_path)
    (tmp_path / "flag").touch()
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("PYTHONPATH", str(STUDY_TESTS))  # Ray workers import the run function
    cli = subprocess.Popen([sys.executable, "-c", CLI, str(books), str(repo), "reproduce", "--profile", "smoke",
                            "--no-estimate", "--out-dir", str(tmp_path / "out"), "--executor", executor],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        workers = worker_pids(tmp_path, [2, 3], driver=cli, timeout_s=150)
        family = [p.pid for p in psutil.Process(cli.pid).children(recursive=True)]
        assert set(workers.values()) <= set(family)
        t0 = time.monotonic()
        if sig == signal.SIGINT:
            os.killpg(cli.pid, signal.SIGINT)  # what Ctrl-C does: the terminal's foreground group
        else:
            cli.kill()
        _, err = cli.communicate(timeout=30)
        assert time.monotonic() - t0 < 10, "reproduce took too long to stop"
        assert wait_gone(family, timeout_s=10) == []
    finally:
        if cli.poll() is None:
            cli.kill()
    if sig == signal.SIGINT:
        assert cli.returncode == 130, err
        assert "interrupted: stopped during 01_grid.ipynb (notebook 1 of 1; 0 finished before it)" in err

    (tmp_path / "flag").unlink()
    monkeypatch.setattr("unav_core.reproduce.NOTEBOOK_DIR", books)
    logs: list[str] = []
    reproduce("smoke", out_dir=tmp_path / "out", runs_dir=repo / "runs" / "smoke", log=logs.append)
    assert logs[-2].startswith("[1/1] 01_grid.ipynb done")
    assert logs[-1].startswith("all 1 notebooks in ") and "peak memory of the process tree" in logs[-1]
    if code_version() != code:  # run keys include the code version (the kernel cannot pin it)
        pytest.skip("unav_core was edited during the test, so the rerun's keys are new: resume not checkable")
    calls: dict[int, int] = {}
    for marker in (tmp_path / "calls").iterdir():
        seed = int(marker.name.split("-")[0])
        calls[seed] = calls.get(seed, 0) + 1
    assert calls == {0: 1, 1: 1, 2: 2, 3: 2}, sorted(p.name for p in (tmp_path / "calls").iterdir())


def test_executor_choice_is_checked():
    with pytest.raises(ValueError, match="unknown executor 'dask'"):
        reproduce("smoke", executor="dask")
    with pytest.raises(ValueError, match="needs executor 'ray'"):
        reproduce("smoke", address="auto")


def test_time_to_go_sums_the_last_timings_and_falls_back_on_each_notebooks_estimate_at_the_pace_so_far():
    last = {"01_a.ipynb": 60.0, "02_b.ipynb": 600.0}
    assert eta_seconds(["01_a.ipynb", "02_b.ipynb"], last, None) == 660.0
    assert eta_seconds([], {}, None) == 0.0
    estimated = {"03_c.ipynb": 900.0, "05_e.ipynb": 300.0}  # 04 trains nothing: not in the estimate
    assert eta_seconds(["02_b.ipynb", "03_c.ipynb", "04_d.ipynb"], last, estimated) == 1500.0
    # 03 took 1,350 s against its 900: the estimate so far ran 1.5x slow, so 05's 300 s count 450
    assert estimate_pace({"01_a.ipynb": 61.0, "03_c.ipynb": 1350.0}, estimated) == 1.5
    assert estimate_pace({"01_a.ipynb": 61.0}, estimated) == 1.0  # nothing that trains finished yet
    assert eta_seconds(["04_d.ipynb", "05_e.ipynb"], last, estimated, pace=1.5) == 450.0
    assert eta_seconds(["03_c.ipynb"], last, None) is None
    # the last run trained nothing in 02 (its runs were cached) but this one must: its estimate counts
    assert eta_seconds(["02_b.ipynb"], last, {"02_b.ipynb": 2000.0}) == 2000.0


def test_notebooks_get_only_declared_parameters_over_an_encrypted_kernel(tmp_path, monkeypatch, capfd, caplog):
    """No "Passed unknown parameter" for a notebook without ``executor``/``address``, no plain-TCP kernel
    warning; the progress line and ``timings.json`` name each notebook, and a skipped one as skipped."""
    import json

    import nbformat

    import unav_core.reproduce as rep

    folder = tmp_path / "nbs"
    write_notebook(folder / "01_quiet.ipynb", "print(sorted(k for k in dir() if not k.startswith('_')))")
    monkeypatch.setattr(rep, "NOTEBOOK_DIR", folder)
    logs: list[str] = []
    caplog.set_level("INFO")
    reproduce("smoke", out_dir=tmp_path, runs_dir=tmp_path / "runs", log=logs.append)
    err = capfd.readouterr().err + caplog.text
    assert "unknown parameter" not in err and "without encryption" not in err, err
    executed = nbformat.read(tmp_path / "runs" / "01_quiet.ipynb", as_version=4)
    injected = next(c for c in executed.cells if "injected-parameters" in c.metadata.get("tags", []))
    assert "profile" in injected.source and "executor" not in injected.source and "address" not in injected.source
    assert logs[1].startswith("[1/1] 01_quiet.ipynb done in ") and "min elapsed, about 0 min to go" in logs[1]
    timings = json.loads((tmp_path / "runs" / "timings.json").read_text())
    assert list(timings["notebooks_s"]) == ["01_quiet.ipynb"] and timings["skipped"] == []
    reproduce("smoke", out_dir=tmp_path, runs_dir=tmp_path / "runs", log=logs.append)
    assert json.loads((tmp_path / "runs" / "timings.json").read_text())["skipped"] == ["01_quiet.ipynb"]
