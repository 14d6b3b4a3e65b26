"""Notebook 14's ladder runner: a ladder the profile does not train writes every output of that ladder
(table, selection table, figure) saying so, so none of an earlier profile's run stays behind."""

from __future__ import annotations

import pandas as pd

from unav_core.config import get_profile
from unav_core.report import ladders
from unav_core.report.ladders import LadderRuns
from unav_core.report.provenance import read_provenance
from unav_core.study.runs.worlds import Study


def test_a_ladder_the_profile_does_not_train_replaces_its_outputs(tmp_path, monkeypatch):
    study = Study(get_profile("quick"), ("baghdad", "mosul", "erbil"), {})
    monkeypatch.setattr(ladders, "get_study", lambda profile: study)
    (tmp_path / "figures").mkdir()
    old = tmp_path / "figures" / "fig_mechanism_fair_baselines.png"
    old.write_bytes(b"an older profile's figure")
    runs = LadderRuns("quick", out_dir=tmp_path)
    table = runs.run("fair_baselines")
    assert table.empty and "not trained in the 'quick' profile" in runs.findings["fair_baselines"]
    assert "`make reproduce PROFILE=paper` trains it" in runs.findings["fair_baselines"]
    tables = tmp_path / "paper_tables"
    for name in ("mechanism_fair_baselines", "mechanism_fair_baselines_selected"):
        assert pd.read_csv(tables / f"{name}.csv").empty
        assert (tables / f"{name}.md").read_text(encoding="utf-8").startswith("Fair baselines ladder: not trained")
    assert old.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # replaced by the "not trained" figure
    recorded = read_provenance(tmp_path / "figures")
    assert recorded["fig_mechanism_fair_baselines.png"]["profile"] == "quick"
    runs.run("memory")  # a ladder without a validation selection writes no selection table
    assert (tables / "mechanism_memory.csv").is_file() and not (tables / "mechanism_memory_selected.csv").exists()
