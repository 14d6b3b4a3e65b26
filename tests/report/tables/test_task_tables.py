"""Tables of a task set (notebook 03) on a real crop, checked against the task arrays."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from unav_core.report.tables.task_tables import dataset_states, level_table, term_correlations, term_summary
from unav_core.tasks.difficulty import TERMS
from unav_core.tasks.scenario_types import SCENARIO_KEYS
from unav_core.tasks.scenarios import build_task_set


@pytest.fixture(scope="module")
def tasks(erbil_crop):
    # an obstacle occupancy per scenario, so every term varies
    rng = np.random.default_rng(0)
    occupancy = {key: rng.uniform(0.0, 0.2, erbil_crop.n_edges) for key in SCENARIO_KEYS}
    return build_task_set(erbil_crop, n_tasks=600, n_eval=20, horizon_s=600.0, seed=0, occupancy=occupancy)


def test_term_summary(tasks):
    df = term_summary(tasks).set_index("term")
    assert list(df.index) == [*TERMS, "D"]
    assert df.loc["d", "unit"] == "m" and df.loc["D", "unit"] == ""
    assert df.loc["c", "median"] == pytest.approx(np.median(tasks.raw_c))
    assert df.loc["D", "mean"] == pytest.approx(tasks.D.mean())
    assert (df["p10"] <= df["median"]).all() and (df["median"] <= df["p90"]).all()


def test_level_table_counts_every_task_once(tasks):
    df = level_table(tasks)
    assert list(df["level"]) == list(range(1, tasks.n_levels + 1))
    assert df["tasks"].sum() == len(tasks) and (df["train"] + df["eval"] == df["tasks"]).all()
    assert df["eval"].sum() == (tasks.split == "eval").sum()
    np.testing.assert_allclose(df["T_low"], tasks.thresholds[:-1])
    assert df["mean_D"].is_monotonic_increasing
    assert (df["mean_D"] >= df["T_low"]).all() and (df["mean_D"] < df["T_high"]).all()


def test_term_correlations_are_a_symmetric_rank_table(tasks):
    df = term_correlations(tasks)
    m = df.set_index("term").drop(columns="city")
    assert list(m.index) == list(m.columns) == [*TERMS, "D"]
    np.testing.assert_allclose(np.diag(m), 1.0)
    np.testing.assert_allclose(m.to_numpy(), m.to_numpy().T)
    expected = pd.Series(tasks.raw_d).rank().corr(pd.Series(tasks.raw_c).rank())
    assert m.loc["d", "c"] == pytest.approx(expected)


def test_dataset_states_totals_and_no_data_rows(tasks):
    df = dataset_states([("erbil", tasks, ""), ("basra", None, "no road data"), ("again", tasks, "")])
    assert list(df["city"]) == ["erbil", "basra", "again", "all"]
    row = df.set_index("city")
    assert row.loc["basra", "status"] == "no data" and row.loc["basra", "reason"] == "no road data"
    assert pd.isna(row.loc["basra", "tasks"]) and df["tasks"].dtype == "Int64"
    assert row.loc["erbil", "tasks"] == len(tasks)
    assert row.loc["erbil", "route_states"] == (tasks.hops + 1).sum()
    assert row.loc["erbil", "start_nodes"] == np.unique(tasks.start).size
    assert row.loc["all", "tasks"] == 2 * len(tasks) and row.loc["all", "eval_tasks"] == 2 * 6 * 20
    only_missing = dataset_states([("basra", None, "no road data")])
    assert list(only_missing["city"]) == ["basra"]  # no total without data
