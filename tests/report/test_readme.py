import numpy as np
import pandas as pd
import pytest

from unav_core.cli import main as cli_main
from unav_core.report.check import DEFAULT_EXPECTED_DIR, DEFAULT_TABLES_DIR, compare_tables
from unav_core.report.check.verdicts import verdict_summary
from unav_core.report.provenance import provenance_line, read_provenance
from unav_core.report.readme import (
    DEFAULT_README,
    END,
    START,
    compact_table,
    current_block,
    results_block,
    update_readme,
)
from unav_core.report.tables import ODBL_ATTRIBUTION, save_table
from unav_core.report.tables.mechanism_tables import findings_table

INTRO = "# IraqiUNav\n\nSome text a person wrote.\n\n"
OUTRO = "\n\n## Later section\n\nMore text.\n"


def _tables(root, proposed_success=80.0):
    baselines = pd.DataFrame({"method": ["astar", "proposed"], "success_rate_pct": [70.0, proposed_success],
                              "collision_rate_pct": [12.0, 4.0]})
    save_table(baselines, "table6_baselines", root, footer=ODBL_ATTRIBUTION, profile="quick")
    ablation = pd.DataFrame({"method": ["proposed", "no_lstm"], "success_rate_pct": [proposed_success, 60.0]})
    save_table(ablation, "table8_ablation", root, footer=ODBL_ATTRIBUTION, profile="quick")
    return root / "paper_tables"


def _readme(tmp_path, block="typed-in numbers"):
    readme = tmp_path / "README.md"
    readme.write_text(f"{INTRO}{START}\n{block}\n{END}{OUTRO}", encoding="utf-8")
    return readme


def test_block_holds_both_tables_the_check_counts_and_the_provenance(tmp_path):
    tables = _tables(tmp_path)
    block = results_block(tables, DEFAULT_EXPECTED_DIR)
    for name in ("table6_baselines", "table8_ablation"):
        assert compact_table(pd.read_csv(tables / f"{name}.csv")) in block and f"({tables.name}/{name}.md)" in block
    values, claims, _, _ = compare_tables(tables, DEFAULT_EXPECTED_DIR)
    assert f"**Reproduction check** (`unav check`): {verdict_summary(values, claims)}." in block
    assert "Not generated: `table2_dataset.csv`" in block
    records = read_provenance(tables)  # the four files may be written in two different seconds
    dates = sorted(r["date"] for r in records.values())
    when = dates[0] if dates[0] == dates[-1] else f"{dates[0]} to {dates[-1]}"
    record = records["table6_baselines.csv"] | {"date": when}
    assert f"{provenance_line(record)} (4 of 4 files in `paper_tables/PROVENANCE.json`)" in block
    assert "profile quick" in block


def test_compact_table_shows_intervals_runs_and_collapses_by_hand():
    table = pd.DataFrame({"label": ["A*", "PPO"], "n_runs": [15, 15], "n_collapsed": [float("nan"), 2.0],
                          "success_rate_pct": [87.61, 73.19], "success_rate_pct_lo": [86.76, float("nan")],
                          "success_rate_pct_hi": [88.43, float("nan")], "collision_rate_pct": [10.81, 1.52],
                          "collision_rate_pct_lo": [10.06, 1.2], "collision_rate_pct_hi": [11.5, 1.76]})
    lines = compact_table(table).splitlines()
    assert lines[2] == "| A* | 87.6 [86.8, 88.4] | 10.8 [10.1, 11.5] | 15 |  |"
    assert lines[3] == "| PPO | 73.2 | 1.5 [1.2, 1.8] | 15 | 2 |"  # no interval: the point alone
    untrained = pd.concat([table, pd.DataFrame({"label": ["Without LSTM"], "status": ["not trained"]})])
    assert compact_table(untrained).splitlines()[4] == "| Without LSTM |  |  | not trained |  |"


def test_update_rewrites_only_the_block_and_is_idempotent(tmp_path):
    tables = _tables(tmp_path)
    readme = _readme(tmp_path)
    assert update_readme(readme, tables, expected_dir=DEFAULT_EXPECTED_DIR) is True
    text = readme.read_text(encoding="utf-8")
    assert text.startswith(INTRO + START + "\n") and text.endswith("\n" + END + OUTRO)
    assert "typed-in numbers" not in text
    assert current_block(text) == results_block(tables, DEFAULT_EXPECTED_DIR)
    assert update_readme(readme, tables, expected_dir=DEFAULT_EXPECTED_DIR) is False
    assert readme.read_text(encoding="utf-8") == text


def test_check_mode_reports_an_out_of_date_block_without_writing(tmp_path):
    tables = _tables(tmp_path)
    readme = _readme(tmp_path)
    update_readme(readme, tables, expected_dir=DEFAULT_EXPECTED_DIR)
    before = readme.read_text(encoding="utf-8")
    _tables(tmp_path, proposed_success=90.0)  # the tables are regenerated with other numbers
    assert update_readme(readme, tables, expected_dir=DEFAULT_EXPECTED_DIR, check=True) is True
    assert readme.read_text(encoding="utf-8") == before


def test_cli_readme_writes_and_checks(tmp_path, capsys):
    # the CLI reads the claims from <tables>/expected, as in the repository
    tables = _tables(tmp_path)
    (tables / "expected").symlink_to(DEFAULT_EXPECTED_DIR, target_is_directory=True)
    readme = _readme(tmp_path)
    args = ["readme", "--readme", str(readme), "--tables", str(tables)]
    assert cli_main([*args, "--check"]) == 1
    assert "out of date; run `unav readme`" in capsys.readouterr().out
    assert cli_main(args) == 0
    assert cli_main([*args, "--check"]) == 0
    assert "up to date" in capsys.readouterr().out


@pytest.mark.parametrize("text, match", [
    ("no markers here\n", "needs exactly one"),
    (f"{START}\n{START}\n{END}\n", r"found 2 and 1"),
    (f"{END}\nx\n{START}\n", "comes before"),
])
def test_bad_markers_name_the_file_and_the_fix(tmp_path, text, match):
    readme = tmp_path / "README.md"
    readme.write_text(text, encoding="utf-8")
    with pytest.raises(ValueError, match=match):
        update_readme(readme, _tables(tmp_path), expected_dir=DEFAULT_EXPECTED_DIR)
    assert cli_main(["readme", "--readme", str(readme), "--tables", str(tmp_path / "paper_tables")]) == 1


def test_the_repository_readme_block_equals_the_committed_tables():
    block = current_block(DEFAULT_README.read_text(encoding="utf-8"))
    assert block is not None, (f"{DEFAULT_README.name} has lost its {START} / {END} markers (a failure, not a "
                               "skip: the results block would silently go stale); put them back, run `unav readme`")
    assert block == results_block(DEFAULT_TABLES_DIR), "README's results block is out of date: run `unav readme`"


def test_block_lists_the_mechanism_findings_of_notebook_14_or_says_they_are_missing(tmp_path):
    tables = _tables(tmp_path)
    assert "`paper_tables/mechanism_findings.csv` is missing" in results_block(tables, DEFAULT_EXPECTED_DIR)
    findings = {"memory": "Memory ladder: no difference found.", "budget": "Budget ladder: ppo: still improving."}
    save_table(findings_table(findings), "mechanism_findings", tmp_path, footer=ODBL_ATTRIBUTION, profile="quick")
    block = results_block(tables, DEFAULT_EXPECTED_DIR)
    assert "- Memory ladder: no difference found.\n- Budget ladder: ppo: still improving." in block
    assert "is missing" not in block.split("**Mechanisms**")[1].split("\n\n")[0]
    # ladders the profile does not train: one line naming them, not one sentence each
    findings["fair_baselines"] = "Fair baselines ladder: not trained in the 'quick' profile (60 runs)."
    save_table(findings_table(findings, untrained=["fair_baselines"]), "mechanism_findings", tmp_path,
               footer=ODBL_ATTRIBUTION, profile="quick")
    block = results_block(tables, DEFAULT_EXPECTED_DIR)
    assert "- Not trained in this profile" in block and "the fair baselines ladders." in block
    assert "(60 runs)" not in block


def test_block_says_when_the_runs_trained_below_the_papers_budget(tmp_path):
    tables = _tables(tmp_path)
    assert "episodes each" not in results_block(tables, DEFAULT_EXPECTED_DIR)  # no runs.csv: nothing to say
    runs = pd.DataFrame({"method": ["ppo", "ppo"], "city": "erbil", "seed": 0, "eval_city": "erbil",
                         "eval_set": ["held_out", "unseen_city"], "action_mode": "greedy",
                         "success_rate_pct": 50.0, "train_episodes": [1_041, 20_000],
                         "train_budget_episodes": [1_000, 20_000], "budget_episodes": np.nan})
    budget_row = runs.iloc[:1].assign(train_episodes=2_000, train_budget_episodes=2_000, budget_episodes=2_000)
    save_table(pd.concat([runs, budget_row]), "runs", tmp_path, profile="quick")
    block = results_block(tables, DEFAULT_EXPECTED_DIR)
    # the configured budget of the held-out main runs: not the 1,041 episodes finished, not the budget curve's run
    assert "These runs trained 1,000 episodes each, 10% of the paper's 10,000" in block
    assert "the verdicts are about the 1,000-episode model" in block
    save_table(runs.assign(train_budget_episodes=10_000), "runs", tmp_path, profile="quick")
    assert "episodes each" not in results_block(tables, DEFAULT_EXPECTED_DIR)  # the paper's budget
