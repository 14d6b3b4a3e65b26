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


def test_dataset_notebook_smoke(tmp_path):
    logs: list[str] = []
    reproduce("smoke", out_dir=tmp_path / "out", runs_dir=tmp_path / "runs", only=["01"], log=logs.append)
    table = pd.read_csv(tmp_path / "out" / "paper_tables" / "table2_dataset.csv")
    assert table["city"].tolist() == ["baghdad", "mosul", "basra", "najaf", "diyala", "erbil"]
    assert (table.loc[table.city.isin(["basra", "najaf", "diyala"]), "status"] == "no data").all()
    assert table.loc[table.city == "basra", "nodes"].isna().all()
    assert (table.loc[table.city.isin(["baghdad", "mosul", "erbil"]), "nodes"] > 100).all()
    assert "OpenStreetMap" in (tmp_path / "out" / "paper_tables" / "table2_dataset.md").read_text()
    assert (tmp_path / "out" / "figures" / "fig_city_networks.png").stat().st_size > 10_000
    assert (tmp_path / "runs" / "01_dataset.ipynb").exists()
    reproduce("smoke", out_dir=tmp_path / "out", runs_dir=tmp_path / "runs", only=["01"], log=logs.append)
    assert "skipped" in logs[-1]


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
