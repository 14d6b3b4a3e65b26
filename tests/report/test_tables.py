import math

import pandas as pd
import pytest

from unav_core.report.provenance import provenance_line, read_provenance
from unav_core.report.tables import ODBL_ATTRIBUTION, complete_cities, no_data_rows, save_table, to_markdown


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


def test_save_table_rejects_bad_names_and_duplicate_columns(tmp_path):
    with pytest.raises(ValueError, match="plain file stem"):
        save_table(pd.DataFrame({"a": [1]}), "../escape", tmp_path)
    dup = pd.DataFrame([[1, 2]], columns=["a", "a"])
    with pytest.raises(ValueError, match="duplicate columns"):
        save_table(dup, "dup", tmp_path)
    assert not (tmp_path / "paper_tables" / "dup.csv").exists()


def test_no_data_rows_are_in_registry_order_with_reason_and_empty_values():
    rows = no_data_rows({"diyala": "no road file", "basra": "no road file"},
                        ["city", "success_rate_pct"], per={"method": ["astar", "proposed"]})
    assert rows[["city", "method"]].values.tolist() == [
        ["basra", "astar"], ["basra", "proposed"], ["diyala", "astar"], ["diyala", "proposed"]]
    assert (rows["status"] == "no data").all() and (rows["reason"] == "no road file").all()
    assert rows["success_rate_pct"].isna().all()
    assert list(rows.columns) == ["city", "success_rate_pct", "method", "status", "reason"]


def test_complete_cities_lists_all_six_cities_in_registry_order():
    df = pd.DataFrame({"city": ["erbil", "baghdad", "mosul"], "success_rate_pct": [80.0, 70.0, 60.0]})
    reasons = {c: f"no data for {c}" for c in ("najaf", "basra", "diyala")}
    out = complete_cities(df, reasons)
    assert out["city"].tolist() == ["baghdad", "mosul", "basra", "najaf", "diyala", "erbil"]
    assert out["status"].tolist() == ["ok", "ok", "no data", "no data", "no data", "ok"]
    assert out.loc[out["city"] == "erbil", "success_rate_pct"].item() == 80.0
    assert out.loc[out["city"] == "najaf", "reason"].item() == "no data for najaf"


def test_complete_cities_rejects_conflicts_and_non_registry_keys():
    df = pd.DataFrame({"city": ["erbil"], "x": [1.0]})
    with pytest.raises(ValueError, match="one or the other"):
        complete_cities(df, {"erbil": "missing"})
    with pytest.raises(ValueError, match="registry key 'basra'"):
        complete_cities(df, {"Basra": "missing"})
    with pytest.raises(ValueError, match="unknown city"):
        no_data_rows({"london": "x"}, ["city"])


def test_to_markdown_formats_ints_bools_and_missing():
    df = pd.DataFrame({"k": ["a"], "flag": [True], "v": [None]})
    assert to_markdown(df) == "| k | flag | v |\n|---|---|---|\n| a | True |  |\n"
