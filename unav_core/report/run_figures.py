"""Figures over runs: performance profiles (Agarwal et al. 2021) and the training-budget curve."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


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
