"""Figures over runs: learning curves on the common yardstick (Figure 3), performance profiles
(Agarwal et al. 2021), the training-budget curve and the curriculum level of each training episode."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..study.analysis.results import cell_interval  # noqa: E402

LINE_STYLES = ("-", "--", "-.", ":")
"""Cycled per method, so that curves lying on one another stay distinguishable."""


def learning_curves_figure(evaluations: pd.DataFrame, *, labels: dict[str, str],
                           aliases: dict[str, str] | None = None) -> plt.Figure:
    """Figure 3: held-out success of the periodic greedy evaluations on the common task set, per method.

    Left against training episodes, right against environment steps (mean over the runs at each
    evaluation). Lines: IQM over runs (the mean below 4 runs); bands: the 95 % interval every table
    gives a cell (:func:`~unav_core.study.analysis.results.cell_interval`, widened to the Wilson interval over
    the yardstick's tasks). A method
    that is an alias of another (its runs are the other's, e.g. "without curriculum" = PPO-LSTM)
    is drawn once, labelled with both names, so that neither hides under the other.

    Parameters
    ----------
    evaluations
        :func:`unav_core.study.analysis.results.evaluation_logs`'s frame (``method``, ``city``, ``seed``,
        ``episodes``, ``env_steps``, ``success_rate`` in [0, 1], ...).
    labels
        Method key -> legend label.
    aliases
        Alias key -> the method whose runs it reuses (:func:`unav_core.study.registry.methods.aliases`).
    """
    fig, (ax_ep, ax_st) = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    if evaluations.empty:
        for ax in (ax_ep, ax_st):
            ax.text(0.5, 0.5, "no common evaluation\n(no run has evaluations.csv)", ha="center", va="center",
                    transform=ax.transAxes)
        return fig
    names = dict(labels)
    present = set(evaluations["method"])
    for alias, source in (aliases or {}).items():
        if alias in present and source in present:
            names[source] = f"{labels.get(source, source)} = {labels.get(alias, alias)}"
            present.discard(alias)
    for i, (method, grp) in enumerate((m, g) for m, g in evaluations.groupby("method", sort=False) if m in present):
        rows = []
        for episodes, point in grp.groupby("episodes"):
            tasks = int(point["n_tasks"].min()) if "n_tasks" in point else None
            ci = cell_interval({c: 100 * g["success_rate"].to_numpy(dtype=float) for c, g in point.groupby("city")},
                               tasks=tasks)
            rows.append((episodes, float(point["env_steps"].mean()), ci.point, ci.low, ci.high))
        ep, steps, mid, low, high = np.array(rows).T
        n_runs = grp.groupby(["city", "seed"]).ngroups
        style = LINE_STYLES[i % len(LINE_STYLES)]
        for ax, x in ((ax_ep, ep), (ax_st, steps)):
            (line,) = ax.plot(x, mid, lw=1.4, linestyle=style, marker="o", markersize=2.5,
                              label=f"{names.get(method, method)} (n={n_runs})", color=f"C{i % 10}")
            ax.fill_between(x, low, high, color=line.get_color(), alpha=0.12, linewidth=0)
    ax_ep.set_xlabel("training episodes")
    ax_st.set_xlabel("environment steps (mean over runs at each evaluation)")
    ax_ep.set_ylabel("held-out success, common task set (%)")
    ax_ep.set_ylim(0, 100)
    for ax in (ax_ep, ax_st):
        ax.grid(alpha=0.3)
    ax_ep.set_title("Greedy evaluations: IQM over runs (mean below 4), band 95 % interval")
    ax_st.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    fig.tight_layout()
    return fig


def performance_profile_figure(profiles: pd.DataFrame, *, title: str = "Performance profiles") -> plt.Figure:
    """Fraction of runs whose held-out success exceeds each threshold, per method, with the
    stratified-bootstrap 95 % band (:func:`unav_core.report.tables.study_tables.performance_profiles`)."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for label, g in profiles.groupby("label", sort=False):
        line, = ax.plot(g["threshold_pct"], g["fraction"], label=f"{label} (n={int(g['n_runs'].iloc[0])})")
        ax.fill_between(g["threshold_pct"], g["lo"], g["hi"], color=line.get_color(), alpha=0.15, linewidth=0)
    ax.set_xlabel("held-out success rate τ (%)")
    ax.set_ylabel("fraction of runs with success > τ")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    return fig


def budget_figure(budget: pd.DataFrame, *, city: str) -> plt.Figure:
    """Held-out success (IQM over seeds, 95 % CI) against training episodes, log scale, per method
    (:func:`unav_core.report.tables.study_tables.budget_table`)."""
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    for label, g in budget.groupby("label", sort=False):
        line, = ax.plot(g["budget_episodes"], g["success_rate_pct"], marker="o",
                        label=f"{label} (n={int(g['n_runs'].max())} seeds)")
        ax.fill_between(g["budget_episodes"], g["success_rate_pct_lo"], g["success_rate_pct_hi"],
                        color=line.get_color(), alpha=0.15, linewidth=0)
    ax.axvline(10_000, color="#888888", linestyle="--", linewidth=1)
    ax.text(10_000, 2, " paper: 10,000", color="#555555", fontsize=8)
    ax.set_xscale("log")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("held-out success rate (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3, which="both")
    ax.set_title(f"Training budget — {city.title()}")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, frameon=False)
    return fig


def curriculum_progress_figure(logs: pd.DataFrame, *, labels: dict[str, str], n_levels: int) -> plt.Figure:
    """The curriculum's level after each training episode (the sampler's frontier), per curriculum run
    (one panel per method, one line per city and seed), so a reader sees where runs stall.

    Parameters
    ----------
    logs
        Training logs (:func:`unav_core.study.runs.kinds.training_logs`: ``method``, ``city``, ``seed``,
        ``episode``, ``curriculum_level``); runs without a curriculum (level −1) are left out.
    labels
        Method key -> panel title.
    n_levels
        The curriculum's number of levels (the y axis runs over all of them).
    """
    logs = logs[logs["curriculum_level"] >= 0]
    methods = list(dict.fromkeys(logs["method"]))
    fig, axes = plt.subplots(1, max(len(methods), 1), figsize=(5.5 * max(len(methods), 1), 3.6), sharey=True,
                             squeeze=False)
    if not methods:
        axes[0, 0].text(0.5, 0.5, "no curriculum run", ha="center", va="center", transform=axes[0, 0].transAxes)
        return fig
    for ax, method in zip(axes[0], methods):
        runs = logs[logs["method"] == method].groupby(["city", "seed"], sort=True)
        for i, ((city, seed), run) in enumerate(runs):
            run = run.sort_values("episode")
            jitter = 0.06 * (i - (runs.ngroups - 1) / 2)  # runs at one level stay distinguishable
            ax.step(run["episode"], run["curriculum_level"] + jitter, where="post", lw=1.0,
                    color=f"C{i % 10}", label=f"{city} seed {seed}")
        ax.set_title(f"{labels.get(method, method)} (n={runs.ngroups} runs)")
        ax.set_xlabel("training episode")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("curriculum level (0-based)")
    axes[0, 0].set_yticks(range(n_levels))
    axes[0, 0].set_ylim(-0.5, n_levels - 0.5)
    axes[0, -1].legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=7, frameon=False)
    fig.tight_layout()
    return fig
