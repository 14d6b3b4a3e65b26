"""Figure 3 from the common evaluations: every method visible, bands from the runs; where evaluations come from."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from unav_core.report.run_figures import learning_curves_figure
from unav_core.study.analysis import results
from unav_core.study.registry.spec import RunSpec
from unav_core.study.runs.kinds import train_dir


def _evaluations(method, rates, cities=("baghdad", "mosul"), seeds=(0, 1)):
    rows = []
    for c in cities:
        for s in seeds:
            rows += [{"method": method, "city": c, "seed": s, "episodes": 100 * i, "env_steps": 2000 * i + 10 * s,
                      "updates": i, "success_rate": r + 0.05 * s, "collision_rate": 0.0, "n_tasks": 60}
                     for i, r in enumerate(rates)]
    return pd.DataFrame(rows)


def test_every_method_is_visible_and_an_alias_is_named_beside_its_source():
    ev = pd.concat([_evaluations("proposed", [0.1, 0.5, 0.8]), _evaluations("ppo_lstm", [0.1, 0.3, 0.4]),
                    _evaluations("no_curriculum", [0.1, 0.3, 0.4])], ignore_index=True)
    labels = {"proposed": "Proposed", "ppo_lstm": "PPO-LSTM", "no_curriculum": "Without curriculum"}
    fig = learning_curves_figure(ev, labels=labels, aliases={"no_curriculum": "ppo_lstm"})
    ax_ep, ax_st = fig.axes
    names = [line.get_label() for line in ax_ep.get_lines()]
    assert names == ["Proposed (n=4)", "PPO-LSTM = Without curriculum (n=4)"]
    assert len({line.get_linestyle() for line in ax_ep.get_lines()}) == 2  # distinguishable when they overlap
    proposed = ax_ep.get_lines()[0]
    assert proposed.get_xdata().tolist() == [0, 100, 200]
    assert proposed.get_ydata() == pytest.approx([12.5, 52.5, 82.5])  # IQM of 4 runs (two at r, two at r + 5 pp)
    assert ax_st.get_lines()[0].get_xdata().tolist() == [5.0, 2005.0, 4005.0]  # mean env steps per evaluation
    assert len(ax_ep.collections) == 2  # one CI band per method
    plt.close(fig)


def test_without_evaluations_the_figure_says_so():
    fig = learning_curves_figure(pd.DataFrame(columns=["method"]), labels={})
    assert "no common evaluation" in fig.axes[0].texts[0].get_text()
    plt.close(fig)


def test_evaluation_logs_reads_each_trained_runs_file(tmp_path, monkeypatch):
    monkeypatch.setenv("UNAV_CACHE_DIR", str(tmp_path))
    spec = RunSpec("train_eval", "proposed", "mosul", 0, profile="smoke")
    other = RunSpec("train_eval", "ppo", "mosul", 0, profile="smoke")  # not trained: left out
    _evaluations("proposed", [0.2, 0.6], cities=("mosul",), seeds=(0,)).drop(columns=["method", "city", "seed"]).to_csv(
        train_dir(spec) / results.EVALUATIONS_FILE, index=False)
    ev = results.evaluation_logs([spec, other])
    assert set(ev["method"]) == {"proposed"} and ev["episodes"].tolist() == [0, 100]
    assert np.allclose(ev["success_rate"], [0.2, 0.6])
    pd.DataFrame({"episodes": [0], "success_rate": [60.0]}).to_csv(train_dir(spec) / results.EVALUATIONS_FILE)
    with pytest.raises(ValueError, match="evaluations.csv: columns .* missing"):
        results.evaluation_logs([spec])
