import math

import pandas as pd
import pytest

from unav_core.cache import REPO_ROOT
from unav_core.report.provenance import provenance_line, read_provenance
from unav_core.report.tables import ODBL_ATTRIBUTION, save_table, to_markdown


def test_save_table_round_trips_csv_and_writes_markdown_with_footer(tmp_path):
    df = pd.DataFrame({"city": ["baghdad", "erbil"], "n": [3, 4], "rate": [12.345, math.nan],
                       "note": ["a|b", "ok"]})
    csv, md = save_table(df, "table_x", tmp_path, footer=ODBL_ATTRIBUTION, digits=1, profile="smoke")
    assert csv == tmp_path / "paper_tables" / "table_x.csv"
    pd.testing.assert_frame_equal(pd.read_csv(csv), df)
    record = read_provenance(csv.parent)["table_x.md"]
    assert md.read_text(encoding="utf-8") == (
        "| city | n | rate | note |\n"
        "|---|---|---|---|\n"
        "| baghdad | 3 | 12.3 | a\\|b |\n"
        "| erbil | 4 |  | ok |\n"
        "\nRoad data © OpenStreetMap contributors, ODbL 1.0\n"
        f"\n{provenance_line(record)}\n"
    )
    assert "profile smoke" in provenance_line(record)
    assert ODBL_ATTRIBUTION not in csv.read_text(encoding="utf-8")
    # no temp files
    assert sorted(p.name for p in csv.parent.iterdir()) == ["PROVENANCE.json", "table_x.csv", "table_x.md"]


def test_save_table_writes_paths_beside_the_repository_relative(tmp_path):
    shared = REPO_ROOT.parent / "shared" / "osm"
    df = pd.DataFrame({"city": ["basra"], "n": [0], "reason": [f"put basra.osm in {shared} (or set UNAV_OSM_DIR)"]})
    df.attrs["header"] = f"Road data from {shared}."
    csv, md = save_table(df, "table_y", tmp_path)
    assert pd.read_csv(csv).loc[0, "reason"] == "put basra.osm in ../shared/osm (or set UNAV_OSM_DIR)"
    text = md.read_text(encoding="utf-8")
    assert str(shared) not in text and text.startswith("Road data from ../shared/osm.")
    assert df.loc[0, "reason"].startswith(f"put basra.osm in {shared}")  # the caller's frame is left as it was


def test_save_table_rejects_bad_names_and_duplicate_columns(tmp_path):
    with pytest.raises(ValueError, match="plain file stem"):
        save_table(pd.DataFrame({"a": [1]}), "../escape", tmp_path)
    dup = pd.DataFrame([[1, 2]], columns=["a", "a"])
    with pytest.raises(ValueError, match="duplicate columns"):
        save_table(dup, "dup", tmp_path)
    assert not (tmp_path / "paper_tables" / "dup.csv").exists()


def test_to_markdown_formats_ints_bools_and_missing():
    df = pd.DataFrame({"k": ["a"], "flag": [True], "v": [None]})
    assert to_markdown(df) == "| k | flag | v |\n|---|---|---|\n| a | True |  |\n"
