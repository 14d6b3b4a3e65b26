"""Notebook 14's ladder runs: train a mechanism ladder, save its table, figure and finding.

:class:`LadderRuns` holds one notebook's settings (profile, cities, overrides, where runs train,
where outputs go) and the findings collected so far; :meth:`LadderRuns.run` does one ladder. A
ladder the profile does not train (``Profile.ladders``) is not trained: its table, selection table
and figure say so, with its size (so no output of an earlier profile's run stays behind), and its
finding names the profile that trains it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import pandas as pd

from ..study.experiments import mechanisms
from ..study.runs.worlds import Study, get_study
from .figures import plot_no_data, save_figure
from .tables import ODBL_ATTRIBUTION, save_table
from .tables.mechanism_tables import (
    contrast_sentence,
    finding_sentence,
    mechanism_figure,
    mechanism_table,
    selection_sentence,
    selection_table,
)


@dataclass
class LadderRuns:
    """The ladders of one notebook run.

    Parameters
    ----------
    profile
        The study profile.
    out_dir
        Repository root of the outputs (``paper_tables/``, ``figures/``).
    cities, overrides
        As in :func:`~unav_core.study.experiments.mechanisms.mechanism_specs`.
    workers, executor, address
        Where missing runs train (:func:`~unav_core.study.grid.runner.run_grid`).
    """

    profile: str
    out_dir: str | Path = ".."
    cities: Sequence[str] | None = None
    overrides: Mapping[str, Any] = field(default_factory=dict)
    workers: int | None = None
    executor: str = "local"
    address: str | None = None
    findings: dict[str, str] = field(default_factory=dict)
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    untrained: list[str] = field(default_factory=list)

    @property
    def study(self) -> Study:
        """The profile's study."""
        return get_study(self.profile)

    def sizes(self) -> pd.DataFrame:
        """Runs and episodes per run of every ladder, and whether this profile trains it."""
        sizes = mechanisms.ladder_sizes(self.study)
        return sizes.assign(trained_here=[mechanisms.ladder_runs(self.study, k) for k in sizes["ladder"]])

    def run(self, key: str) -> pd.DataFrame:
        """Train ``key``'s missing runs, save its table and figure, print and keep its finding; a ladder
        the profile does not train gets a table and a finding saying where it runs."""
        ladder = mechanisms.get_ladder(key)
        if not mechanisms.ladder_runs(self.study, key):
            return self._not_trained(key)
        episodes = mechanisms.mechanism_study(self.profile, key, cities=self.cities, overrides=self.overrides,
                                              workers=self.workers, executor=self.executor, address=self.address)
        table = mechanism_table(episodes, ladder,
                                scale=mechanisms.scale_statement(self.study, ladder, cities=self.cities))
        self._save(table, f"mechanism_{key}")
        save_figure(mechanism_figure(table), Path(self.out_dir) / "figures" / f"fig_mechanism_{key}.png",
                    profile=self.profile)
        finding = finding_sentence(table)
        if ladder.contrast is not None:  # memory: LSTM vs memoryless; dynamics: proposed vs A*, per condition
            finding += " " + contrast_sentence(table)
        if ladder.select_on_validation:  # fair baselines: each method's configuration chosen on its validation split
            selected = selection_table(episodes, ladder)
            self._save(selected, f"mechanism_{key}_selected")
            finding += " " + selection_sentence(selected)
        self.findings[key] = finding
        self.tables[key] = table
        print(finding)
        return table

    def _not_trained(self, key: str) -> pd.DataFrame:
        size = mechanisms.ladder_sizes(self.study, (key,)).iloc[0]
        where = (f"{int(size['trained_runs'])} trained runs of {int(size['episodes_per_run']):,} episodes "
                 f"({int(size['conditions'])} conditions × {int(size['cities'])} city × {int(size['seeds'])} seeds)")
        self.untrained.append(key)
        self.findings[key] = (f"{key.replace('_', ' ').capitalize()} ladder: not trained in the {self.profile!r} "
                              f"profile ({where}; register entry `quick_breadth`); `make reproduce PROFILE=paper` "
                              "trains it.")
        table = pd.DataFrame(columns=["condition", "method", "success_rate_pct", "n_runs"])
        table.attrs["header"] = self.findings[key]
        self.tables[key] = table
        self._save(table, f"mechanism_{key}")
        if mechanisms.get_ladder(key).select_on_validation:  # the selection table too, so no older one stays
            self._save(table.rename(columns={"condition": "selected_condition"}), f"mechanism_{key}_selected")
        fig, ax = plt.subplots(figsize=(6.0, 2.4))
        plot_no_data(ax, f"{key.replace('_', ' ').capitalize()} ladder", self.findings[key], label="not trained")
        save_figure(fig, Path(self.out_dir) / "figures" / f"fig_mechanism_{key}.png", profile=self.profile)
        print(self.findings[key])
        return table

    def _save(self, table: pd.DataFrame, name: str) -> None:
        save_table(table, name, self.out_dir, footer=ODBL_ATTRIBUTION, profile=self.profile)
