"""Every per-city table lists all six cities: "no data" rows in registry order."""

import pandas as pd
import pytest

from unav_core.maps.city_rows import complete_cities, no_data_rows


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
