"""The reproduce runner: papermill execution, skipping unchanged notebooks, clear failures."""

from __future__ import annotations

import pandas as pd
import pytest

from unav_core.cli import main
from unav_core.reproduce import NotebookError, notebooks, reproduce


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


TABLES = ("table2_dataset", "scenarios", "dataset_states", "table5_cities", "table6_baselines",
          "table7_city_methods", "table8_ablation", "fig2_scenarios", "generalization", "convergence_episodes")
FIGURES = ("fig_city_networks", "fig2_scenarios", "fig3_learning_curves", "fig4_paths")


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
    t5 = pd.read_csv(out / "paper_tables" / "table5_cities.csv")
    assert (t5.loc[t5.city.isin(["basra", "najaf", "diyala"]), "status"] == "no data").all()
    logs.clear()
    reproduce("smoke", out_dir=out, runs_dir=runs, log=logs.append)
    skipped = [line for line in logs if "skipped" in line]
    assert len(skipped) == len(notebooks()) - 1, logs


def test_failing_notebook_names_itself(tmp_path, monkeypatch):
    import nbformat

    import unav_core.reproduce as rep

    book = nbformat.v4.new_notebook()
    book.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    params = nbformat.v4.new_code_cell('profile = "quick"\nout_dir = ".."')
    params.metadata["tags"] = ["parameters"]
    book.cells = [params, nbformat.v4.new_code_cell("raise ValueError('broken on purpose')")]
    folder = tmp_path / "nbs"
    folder.mkdir()
    nbformat.write(book, folder / "01_broken.ipynb")
    monkeypatch.setattr(rep, "NOTEBOOK_DIR", folder)
    with pytest.raises(NotebookError, match=r"01_broken.ipynb failed in cell .*ValueError: broken on purpose"):
        reproduce("smoke", out_dir=tmp_path, runs_dir=tmp_path / "runs")
    assert not (tmp_path / "runs" / ".01_broken.stamp").exists()


def test_unknown_profile_is_a_clear_error(capsys):
    with pytest.raises(ValueError, match="unknown profile 'fast'.*smoke"):
        reproduce("fast")
    assert main(["data", "build", "atlantis"]) == 1
    assert "unknown city 'atlantis'" in capsys.readouterr().err
