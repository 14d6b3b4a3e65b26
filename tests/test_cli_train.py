"""``unav train`` and ``unav evaluate`` (:mod:`unav_core.cli_train`): the grid's run folders, resume, held-out
metrics, clear errors."""

from __future__ import annotations

import json
import re
import shutil

import pytest

from unav_core.cli import main
from unav_core.cli_train import parse_overrides
from unav_core.study.experiments.single_runs import SPEC_FILE, train_spec
from unav_core.study.runs.kinds import study_specs, train_dir
from unav_core.study.runs.worlds import get_study

TRAIN = ["train", "--method", "proposed", "--city", "erbil", "--profile", "smoke", "--episodes", "64",
         "--set", "ppo.learning_rate=1e-4"]


def test_parse_overrides_reads_json_values_else_strings():
    assert parse_overrides(["ppo.learning_rate=1e-4", "sampler.kind=uniform", "ppo.use_lstm=false",
                            "sampler.difficulty_weights=[1, 0, 0, 0]"]) == {
        "ppo.learning_rate": 1e-4, "sampler.kind": "uniform", "ppo.use_lstm": False,
        "sampler.difficulty_weights": [1, 0, 0, 0]}
    with pytest.raises(ValueError, match="section.field=value"):
        parse_overrides(["ppo.learning_rate"])


def test_default_train_spec_is_the_grids_run():
    spec = train_spec("proposed", "erbil", seed=0, profile="smoke", episodes=None, overrides={})
    assert spec in study_specs(get_study("smoke"), methods=("proposed",))
    profile_length = get_study("smoke").profile.train_episodes
    assert train_spec("proposed", "erbil", seed=0, profile="smoke", episodes=profile_length, overrides={}) == spec
    assert train_spec("no_curriculum", "erbil", seed=0, profile="smoke", episodes=None, overrides={}).method == \
        "no_curriculum"  # the as-written model without its curriculum is trained in its own right


def test_train_resumes_and_evaluate_prints_held_out_cis(capsys):
    assert main(TRAIN) == 0
    out = capsys.readouterr().out
    folder = re.search(r"run folder: (\S+)", out).group(1)
    spec = train_spec("proposed", "erbil", seed=0, profile="smoke", episodes=64,
                      overrides={"ppo.learning_rate": 1e-4})
    assert folder == str(train_dir(spec))
    assert json.loads((train_dir(spec) / SPEC_FILE).read_text())["overrides"] == {
        "ppo.learning_rate": 1e-4, "train.total_episodes": 64}
    checkpoint = train_dir(spec) / "checkpoint.pt"
    before = checkpoint.stat().st_mtime_ns
    assert main(TRAIN) == 0  # finished: loads, trains nothing more
    assert checkpoint.stat().st_mtime_ns == before
    assert re.search(r"run folder: (\S+)", capsys.readouterr().out).group(1) == folder

    assert main(["evaluate", folder, "--scenario", "road_closures", "--tasks", "6"]) == 0
    table = capsys.readouterr().out
    assert re.search(r"road_closures\s+\d+\.\d \[\d+\.\d, \d+\.\d\] \(n=6\)", table), table
    assert "collision %" in table and "path ratio" in table


def test_evaluate_reads_the_run_folder_it_is_given(tmp_path, capsys):
    # the grid's folder of a spec moves on when the library's code changes; a run keeps its own
    assert main(TRAIN) == 0
    moved = tmp_path / "run"
    shutil.copytree(re.search(r"run folder: (\S+)", capsys.readouterr().out).group(1), moved)
    before = (moved / "checkpoint.pt").stat().st_mtime_ns
    assert main(["evaluate", str(moved), "--scenario", "congestion", "--tasks", "3"]) == 0
    assert "(n=3)" in capsys.readouterr().out
    assert (moved / "checkpoint.pt").stat().st_mtime_ns == before


@pytest.mark.parametrize(("argv", "message"), [
    (["train", "--method", "nope", "--city", "erbil", "--profile", "smoke"], "unknown method 'nope'"),
    (["train", "--method", "astar", "--city", "erbil", "--profile", "smoke"], "planner: there is nothing to train"),
    (["train", "--method", "proposed", "--city", "atlantis", "--profile", "smoke"], "unknown city 'atlantis'"),
    (["train", "--method", "proposed", "--city", "erbil", "--profile", "smoke", "--set", "ppo.nope=1"],
     "PPOConfig has no field 'nope'"),
    (["train", "--method", "proposed", "--city", "erbil", "--profile", "smoke", "--episodes", "5",
      "--set", "train.total_episodes=5"], "give the number of episodes once"),
    (["evaluate", "/nonexistent/run"], "no run '/nonexistent/run'"),
])
def test_clear_errors(argv, message, capsys):
    assert main(argv) == 1
    assert message in capsys.readouterr().err


def test_evaluate_rejects_unknown_scenario(capsys):
    assert main(TRAIN) == 0
    folder = re.search(r"run folder: (\S+)", capsys.readouterr().out).group(1)
    assert main(["evaluate", folder, "--scenario", "moon_base"]) == 1
    assert "unknown scenario 'moon_base'" in capsys.readouterr().err
