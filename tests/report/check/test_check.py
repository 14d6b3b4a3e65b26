import json
import shutil

import matplotlib.pyplot as plt
import pandas as pd
import pytest
import yaml

from unav_core.cli import main as cli_main
from unav_core.maps.city_rows import complete_cities
from unav_core.report.check import DEFAULT_EXPECTED_DIR, CheckInputError, main_check, run_check
from unav_core.report.figures import save_figure
from unav_core.report.tables import save_table
from unav_core.study.registry.methods import METHODS, method_label

NO_ROADS = {c: f"no road file for {c}" for c in ("basra", "najaf", "diyala")}


def _verdict(report, table, row, column):
    hit = report.values.query("table == @table and row == @row and column == @column")
    assert len(hit) == 1, (table, row, column)
    return hit.iloc[0]


def _claim(report, claim_id):
    return report.claims.set_index("id").loc[claim_id]


def _write_fixture(root):
    """Generated tables with hand-picked values and intervals around the paper's (see the comments)."""
    baselines = pd.DataFrame({
        "method": ["astar", "ppo", "ppo_lstm", "sac", "proposed", "astar_replan", "oracle"],
        # Table 6 success 71 / 81 / 84 (bands [61.0, 79.5] / [71.7, 88.0] / [75.1, 90.4]):
        # astar's interval inside, ppo's crossing the lower edge, sac's entirely below
        "success_rate_pct": [70.0, 75.0, 80.0, 60.0, 92.0, 78.0, 99.0],
        "success_rate_pct_lo": [68.0, 60.0, 78.0, 55.0, 90.0, 76.0, None],
        "success_rate_pct_hi": [72.0, 76.0, 82.0, 65.0, 94.0, 80.0, None],
        # Table 6 collision: astar 12.5 (band [7.3, 20.5]): 30 [28, 32] lies above it
        "collision_rate_pct": [30.0, 5.0, 5.5, 6.0, 3.0, 9.0, 0.0],
        "collision_rate_pct_lo": [28.0, 4.0, 5.0, 5.0, 2.0, 8.0, None],
        "collision_rate_pct_hi": [32.0, 6.0, 6.0, 7.0, 4.0, 10.0, None],
        "convergence_episodes": [None, 900.0, 800.0, 700.0, 500.0, None, None],
    })
    save_table(baselines, "table6_baselines", root)
    cities = pd.DataFrame({
        "city": ["baghdad", "mosul", "erbil"],
        # Erbil is not the best city here, so erbil_best_city does not hold
        "success_rate_pct": [88.0, 95.0, 90.0],
        "collision_rate_pct": [3.0, 4.0, 3.0],
        "path_length_m": [2500.0, 2600.0, 2400.0],
        "convergence_episodes": [400.0, 600.0, 450.0],
    })
    save_table(complete_cities(cities, NO_ROADS), "table5_cities", root)


def test_values_and_claims_get_the_right_verdicts(tmp_path):
    _write_fixture(tmp_path)
    tables = tmp_path / "paper_tables"
    report = run_check(tables, DEFAULT_EXPECTED_DIR, echo=False)

    inside = _verdict(report, "table6_baselines", "astar", "success_rate_pct")
    assert (inside["verdict"], inside["difference"], inside["band"]) == ("reproduced", -1.0, "[60.96, 79.49]")
    assert "table's interval" in inside["note"]
    assert _verdict(report, "table6_baselines", "ppo", "success_rate_pct")["verdict"] == "inconclusive"
    assert _verdict(report, "table6_baselines", "sac", "success_rate_pct")["verdict"] == "contradicted"
    assert _verdict(report, "table6_baselines", "astar", "collision_rate_pct")["verdict"] == "contradicted"
    basra = _verdict(report, "table5_cities", "basra", "success_rate_pct")
    assert (basra["verdict"], basra["note"]) == ("no data", "no road file for basra")
    no_interval = _verdict(report, "table5_cities", "baghdad", "success_rate_pct")
    assert (no_interval["verdict"], "no interval" in no_interval["note"]) == ("inconclusive", True)
    assert _verdict(report, "table5_cities", "erbil", "path_length_paper_units")["verdict"] == "not compared"
    assert _verdict(report, "table8_ablation", "no_lstm", "success_rate_pct")["verdict"] == "no data"

    # without runs.csv no claim has support: each is inconclusive, ``holds`` says what the tables show
    claims = report.claims.set_index("id")
    assert claims.loc["baselines_success_order", "holds"] is False  # sac 60 < ppo 75
    assert claims.loc["astar_highest_collision", "holds"] is True
    assert claims.loc["headline_success", "holds"] is True  # 92 inside [83.8, 96.0]
    # its interval [90, 94] lies inside the band at the assumed n = 100 and at 500 ([88.1, 94.1]), not at
    # 1,000 ([89.0, 93.5]): the paper states no n, so the verdict flips with it and is inconclusive
    assert claims.loc["headline_success", "verdict"] == "inconclusive"
    assert "n=100: reproduced; n=500: reproduced; n=1000: inconclusive" in claims.loc["headline_success", "detail"]
    assert claims.loc["table6_convergence_labels", ["verdict", "holds"]].tolist() == ["inconclusive", True]
    assert claims.loc["erbil_best_city", "holds"] is False and "3 of 6 with data" in claims.loc["erbil_best_city",
                                                                                               "detail"]
    assert claims.loc["diyala_najaf_hardest", "verdict"] == "no data"
    # "Fast" baghdad 400, erbil 450 (basra no data) < "Medium" mosul 600
    assert claims.loc["table5_convergence_labels", "holds"] is True
    assert claims.loc["no_shaping_worst", "verdict"] == "no data"  # table 8 not generated

    text = (tables / "check_report.md").read_text(encoding="utf-8")
    assert text == report.markdown
    assert ("| astar | success_rate_pct | 71 | 70 | 68 | 72 | -1.00 | [60.96, 79.49] | n=100: reproduced; "
            "n=500: reproduced; n=1000: reproduced | reproduced |") in text
    assert "`table8_ablation.csv`" in text.split("## Claims")[0]  # listed as not generated
    assert "[deviations.md](deviations.md)" in text
    assert report.exit_code == 0
    assert run_check(tables, DEFAULT_EXPECTED_DIR, strict=True, echo=False).exit_code == 1


def test_missing_tables_give_no_data_not_a_crash(tmp_path, capsys):
    report = run_check(tmp_path, DEFAULT_EXPECTED_DIR)
    assert set(report.values["verdict"]) == {"no data", "not compared"}
    assert set(report.claims["verdict"]) == {"no data"}
    assert "table6_baselines.csv not generated" in capsys.readouterr().out
    assert main_check(["--tables", str(tmp_path)]) == 0
    assert main_check(["--tables", str(tmp_path), "--strict"]) == 1
    assert cli_main(["check", "--tables", str(tmp_path), "--strict"]) == 1


def _write_paper_tables(root):
    """The paper's own values as generated tables, plus a generalization table that meets its claim."""
    spec = yaml.safe_load((DEFAULT_EXPECTED_DIR / "claims.yaml").read_text(encoding="utf-8"))
    for name, table in spec["tables"].items():
        paper = pd.read_csv(DEFAULT_EXPECTED_DIR / f"{name}.csv")
        renamed = {col: m["generated"] for col, m in table["columns"].items() if "tolerance" in m}
        save_table(paper[[*table["keys"], *renamed]].rename(columns=renamed), name, root, profile="quick")
    gen = pd.DataFrame({"city": ["baghdad", "mosul", "erbil"], "seen_success_rate_pct": [90.0, 90.0, 90.0],
                        "success_rate_pct": [85.0, 88.0, 90.0], "generalization_score": [0.94, 0.98, 1.0]})
    save_table(complete_cities(gen, NO_ROADS), "generalization", root, profile="quick")


def test_the_papers_own_tables_satisfy_every_claim_they_can_check(tmp_path):
    """Feeding the transcribed values back as generated tables must reproduce everything checkable.

    This catches transcription errors and claims that contradict the paper's own tables.
    """
    _write_paper_tables(tmp_path)
    report = run_check(tmp_path / "paper_tables", DEFAULT_EXPECTED_DIR, echo=False)
    compared = report.values[report.values["verdict"] != "not compared"]
    assert (compared["difference"] == 0).all() and (compared["verdict"] != "contradicted").all()
    exact = compared[compared["table"] == "table2_dataset"]
    assert (exact["verdict"] == "reproduced").all()  # counts: their interval is the value
    assert (compared.loc[compared["table"] != "table2_dataset", "verdict"] == "inconclusive").all()  # no interval
    assert set(report.claims["verdict"]) <= {"inconclusive", "no data"}  # no runs.csv: no support
    assert False not in set(report.claims["holds"])
    reproduced = set(report.claims[report.claims["holds"] == True]["id"])  # noqa: E712
    assert {"headline_success", "headline_collision", "baselines_success_order", "astar_highest_collision",
            "city_method_order", "erbil_best_city", "diyala_najaf_hardest", "ablations_lower_success",
            "ablations_slower_convergence", "curriculum_converges_faster", "no_shaping_worst"} <= reproduced


def test_expected_files_use_registry_keys_and_the_papers_labels():
    for name, table in (("table6_baselines", "table6"), ("table8_ablation", "table8")):
        paper = pd.read_csv(DEFAULT_EXPECTED_DIR / f"{name}.csv")
        assert [method_label(m, table=table) for m in paper["method"]] == paper["paper_label"].tolist()
    t7 = pd.read_csv(DEFAULT_EXPECTED_DIR / "table7_city_methods.csv")
    assert all(f"{method_label(m, table='table7')} SR" == lab for m, lab in zip(t7["method"], t7["paper_label"]))
    assert set(t7["method"]) <= set(METHODS)


def test_malformed_generated_tables_raise_one_clear_error(tmp_path, capsys):
    tables = tmp_path / "paper_tables"
    save_table(pd.DataFrame({"name": ["astar"], "success_rate_pct": [70.0]}), "table6_baselines", tmp_path)
    with pytest.raises(CheckInputError, match=r"table6_baselines.csv: key columns \['method'\] missing"):
        run_check(tables, DEFAULT_EXPECTED_DIR, echo=False)
    save_table(pd.DataFrame({"method": ["astar"], "success_rate_pct": [170.0]}), "table6_baselines", tmp_path)
    with pytest.raises(CheckInputError, match="outside 0-100; write rates as percentages"):
        run_check(tables, DEFAULT_EXPECTED_DIR, echo=False)
    save_table(pd.DataFrame({"method": ["astar", "astar"]}), "table6_baselines", tmp_path)
    assert main_check(["--tables", str(tables)]) == 2
    assert "repeated rows" in capsys.readouterr().err


def test_malformed_claims_file_names_the_claim_and_the_fix(tmp_path):
    expected = tmp_path / "expected"
    shutil.copytree(DEFAULT_EXPECTED_DIR, expected)
    text = (expected / "claims.yaml").read_text(encoding="utf-8")
    (expected / "claims.yaml").write_text(text.replace("order: [proposed, sac, ppo, astar]",
                                                       "order: [proposed, sac, ppo, a_star]"), encoding="utf-8")
    with pytest.raises(CheckInputError, match=r"claim 'baselines_success_order': unknown method keys \['a_star'\]"):
        run_check(tmp_path, expected, echo=False)


def test_outputs_written_by_other_code_are_stale_and_unrecorded_ones_unknown(tmp_path, capsys):
    _write_paper_tables(tmp_path)
    tables = tmp_path / "paper_tables"
    fig, ax = plt.subplots()
    save_figure(fig, tmp_path / "figures" / "fig_x.png", profile="quick")
    plt.close(fig)
    report = run_check(tables, DEFAULT_EXPECTED_DIR, strict=True, echo=False)
    assert set(report.outputs["status"]) == {"current"}
    assert "figures/fig_x.png" in set(report.outputs["output"])

    # table 6 as if written by another version of the library; a CSV written without provenance
    provenance_file = tables / "PROVENANCE.json"
    records = json.loads(provenance_file.read_text(encoding="utf-8"))
    records["table6_baselines.csv"]["library"] = "0000000000000000"
    provenance_file.write_text(json.dumps(records), encoding="utf-8")
    pd.DataFrame({"a": [1]}).to_csv(tables / "extra.csv", index=False)

    report = run_check(tables, DEFAULT_EXPECTED_DIR, strict=True, echo=False)
    status = report.outputs.set_index("output")["status"]
    assert status["paper_tables/table6_baselines.csv"] == "stale"
    assert status["paper_tables/table6_baselines.md"] == "current"
    assert status["paper_tables/extra.csv"] == "unknown provenance"
    assert report.counts()["outputs"] == {"current": len(status) - 2, "stale": 1, "unknown provenance": 1}
    assert "### Table 6 (`table6_baselines.csv`) -- stale" in report.markdown
    assert "| paper_tables/extra.csv | unknown provenance |" in report.markdown
    assert main_check(["--tables", str(tables)]) == 0
    err = capsys.readouterr().err
    assert "stale: paper_tables/table6_baselines.csv" in err
    assert "unknown provenance: paper_tables/extra.csv" in err
    assert main_check(["--tables", str(tables), "--strict"]) == 1
