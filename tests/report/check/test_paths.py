"""Outputs that read the same on every machine: repository-relative reasons, and a scan for absolute paths."""

from __future__ import annotations

import pandas as pd

from unav_core.cache import REPO_ROOT
from unav_core.maps.city_rows import complete_cities, portable_text
from unav_core.report.check import DEFAULT_EXPECTED_DIR, run_check
from unav_core.report.check.paths import absolute_paths
from unav_core.report.check.run import SCANNED_FOLDERS
from unav_core.report.tables import save_table

SHARED = REPO_ROOT.parent / "shared" / "osm"
FETCHED = REPO_ROOT / "data" / "fetched"


def test_paths_beside_the_repository_become_relative_others_stay(tmp_path):
    text = f"no file in {SHARED} and no osmnx download in {FETCHED}; km/h, https://a.org/x/y"
    assert portable_text(text) == ("no file in ../shared/osm and no osmnx download in data/fetched; km/h, "
                                   "https://a.org/x/y")
    # a clone at <tmp>/clone/repo: its parent's folders become relative, a path beside that parent stays
    root, other = tmp_path / "clone" / "repo", tmp_path / "elsewhere" / "x" / "y"
    text = f"no file in {root.parent / 'shared' / 'osm'} nor {root / 'data' / 'fetched'}; see {other}"
    assert portable_text(text, root=root) == f"no file in ../shared/osm nor data/fetched; see {other}"


def test_no_data_rows_carry_relative_reasons_and_the_scan_finds_what_is_left(tmp_path):
    reasons = {"basra": f"no road data for Basra: no file in {SHARED} and none in {FETCHED}"}
    table = complete_cities(pd.DataFrame({"city": ["baghdad"], "success_rate_pct": [80.0]}), reasons)
    save_table(table, "table5_cities", tmp_path)
    folder = tmp_path / "paper_tables"
    assert absolute_paths([folder]) == []  # the reasons were written relative
    assert "no file in ../shared/osm and none in data/fetched" in (folder / "table5_cities.csv").read_text()

    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "fig.json").write_text('{"source": "/home/someone/osm/basra.osm"}\n'
                                                   '{"error": "Max retries exceeded with url: /api/interpreter"}\n')
    hits = absolute_paths([folder, tmp_path / "figures"], base=tmp_path)
    assert [(h.file, h.line, h.path, h.root) for h in hits] == [
        ("figures/fig.json", 1, "/home/someone/osm/basra.osm", "/home")]

    report = run_check(folder, DEFAULT_EXPECTED_DIR, echo=False)
    assert [h.file for h in report.absolute] == ["figures/fig.json"]
    assert "1 absolute paths in 1 output files" in report.markdown and "`figures/fig.json` lines 1" in report.markdown
    assert "/home/someone" not in report.markdown
    assert absolute_paths([folder], skip=["check_report.md"]) == []


def test_the_committed_outputs_hold_no_absolute_path():
    hits = absolute_paths([REPO_ROOT / f for f in SCANNED_FOLDERS], base=REPO_ROOT)
    assert not hits, f"{len(hits)} absolute paths, e.g. {hits[0].file}:{hits[0].line}" if hits else ""
