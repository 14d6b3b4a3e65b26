"""Curriculum progress per run from training logs, by hand: levels, first episodes, counts, success."""

from __future__ import annotations

import pandas as pd
import pytest

from unav_core.report.run_figures import curriculum_progress_figure
from unav_core.report.tables import curriculum_tables
from unav_core.report.tables.curriculum_tables import curriculum_progress, stall_sentence


def _log(method: str, seed: int, levels: list[int], success: list[int]) -> pd.DataFrame:
    return pd.DataFrame({"method": method, "city": "baghdad", "seed": seed, "episode": range(len(levels)),
                         "curriculum_level": levels, "success": success})


LOGS = pd.concat([
    _log("proposed", 0, [0, 0, 0, 1, 1, 1, 1], [1, 1, 1, 0, 1, 0, 0]),  # stalls at level 1 from episode 3
    _log("proposed", 1, [0, 0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 1, 0, 0]),  # never leaves level 0
    _log("ppo", 0, [-1] * 7, [1] * 7),                                    # no curriculum: left out
    _log("no_curriculum", 0, [0] * 7, [1] * 7),                           # as an alias's rows: left out
], ignore_index=True)


def test_progress_lists_each_level_a_run_played_from_its_first_episode(monkeypatch):
    monkeypatch.setattr(curriculum_tables, "aliases", lambda: {"no_curriculum": "ppo_lstm"})
    progress = curriculum_progress(LOGS)
    assert set(progress["method"]) == {"proposed"}
    run0 = progress[progress["seed"] == 0].set_index("level")
    assert list(run0.index) == [0, 1]
    assert run0.loc[0, ["first_episode", "episodes"]].tolist() == [0, 3]
    assert run0.loc[1, ["first_episode", "episodes"]].tolist() == [3, 4]
    assert run0.loc[1, "train_success"] == pytest.approx(1 / 4) and run0.loc[0, "train_success"] == pytest.approx(1.0)
    assert run0["last_level"].tolist() == [False, True]
    run1 = progress[progress["seed"] == 1]
    assert run1[["level", "episodes", "last_level"]].values.tolist() == [[0, 7, True]]
    assert run1["train_success"].iloc[0] == pytest.approx(1 / 7)


def test_the_sentence_says_where_runs_end_and_the_figure_draws_every_run():
    sentence = stall_sentence(curriculum_progress(LOGS[LOGS["method"] != "no_curriculum"]), n_levels=5)
    assert "1 of 2 runs end at level 0 (0-based, of 5); 1 of 2 runs end at level 1" in sentence
    assert "the highest reached at episode 3 (median), 4 episodes there at training success 0.25" in sentence
    assert stall_sentence(curriculum_progress(LOGS[LOGS["method"] == "ppo"]), n_levels=5) == \
        "No curriculum run in these logs."
    fig = curriculum_progress_figure(LOGS[LOGS["method"] != "no_curriculum"], labels={"proposed": "P"}, n_levels=5)
    assert [ax.get_title() for ax in fig.axes] == ["P (n=2 runs)"] and len(fig.axes[0].lines) == 2


def test_a_log_without_levels_is_refused_with_the_column_named():
    with pytest.raises(ValueError, match="curriculum_level"):
        curriculum_progress(LOGS.drop(columns="curriculum_level"))
