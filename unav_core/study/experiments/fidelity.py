"""Checking the register against the configs, and what each deviation changes.

* :func:`artifact_value` / :func:`uncovered_paper_values`: the values the paper states
  (:data:`~unav_core.study.registry.deviations.PAPER_VALUES`) against the config defaults; every mismatch,
  and every value the paper names without giving one, must be explained by a register entry.
* :func:`deviation_specs`: the one-switch study — the engineered model, and the engineered model
  with each switch of the paper's explicit reading flipped alone, on one city × seeds.
* :func:`one_switch_study`: runs the missing runs of :func:`deviation_specs` and returns
  :func:`one_switch_table`.
* :func:`one_switch_table`: from those runs' evaluation episodes, per variant the held-out
  success and collision rate over runs (:func:`~unav_core.study.analysis.results.cell_interval`, the
  interval every table gives a cell) and the probability that a run of the variant beats a run of
  the engineered model with its two-sided permutation p, Holm-adjusted over the study's
  comparisons (:mod:`unav_core.study.analysis.stats`);
  :func:`measured_effects` turns it into the register's effect column.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np
import pandas as pd

from ...agents.optim import MemberAdam
from ...agents.train import make_learner
from ...config import get_profile
from ...env import EnvConfig, observation_space
from ...tasks.difficulty import DifficultyConfig
from ..analysis.results import cell_interval, own_city_runs, per_run
from ..analysis.stats import MIN_BOOTSTRAP_RUNS, format_interval, holm, improvement_p_value, probability_of_improvement
from ..grid.runner import grid_workers, load_results, run_grid
from ..registry.deviations import (
    DEVIATIONS,
    ENGINEERED,
    PAPER_VALUES,
    Deviation,
    PaperValue,
    get_deviation,
    one_switch_deviations,
)
from ..registry.methods import get_method
from ..registry.overrides import build_configs
from ..registry.spec import RunSpec
from ..runs.kinds import run_spec
from ..runs.worlds import Study, get_study

BASELINE = "engineered"
"""Variant name of the engineered model's own runs in the one-switch table."""

OPTIMIZER_NAMES = {MemberAdam: "Adam"}
"""The paper's name of each optimizer class (``MemberAdam`` is ``torch.optim.Adam``'s update, tested
against it in ``tests/agents/test_ppo.py``)."""


# ----------------------------------------------------------------- paper values vs config defaults
def artifact_value(value: PaperValue) -> Any:
    """The artifact's default for the paper value's ``key`` (see :class:`PaperValue`).

    Raises
    ------
    ValueError
        If the key names no section or field the artifact has.
    """
    method = get_method(value.method)
    section, _, path = value.key.partition(".")
    if value.key == "optimizer":
        spaces = SimpleNamespace(single_observation_space=observation_space(EnvConfig()), num_envs=1)
        optimizer = make_learner(build_configs(method, get_profile("quick")).learner, spaces, seed=0).optimizer
        return OPTIMIZER_NAMES.get(type(optimizer), type(optimizer).__name__)
    if section == "method":
        return _field(method, path.split("."), value.key)
    if section == "difficulty":
        return _field(DifficultyConfig(), path.split("."), value.key)
    if section == "profile":
        return _field(get_profile("quick"), path.split("."), value.key)
    configs = build_configs(method, get_profile("quick"))
    sections = {"reward": configs.reward, "env": configs.env, "curriculum": configs.curriculum,
                "sampler": configs.sampler, "train": configs.train, method.builder: configs.learner}
    if section not in sections or not path:
        raise ValueError(f"paper value {value.key!r}: unknown section {section!r} for method {value.method!r} "
                         f"(expected one of {', '.join(sorted(sections))}, difficulty, profile, method, optimizer)")
    return _field(sections[section], path.split("."), value.key)


def _field(obj: Any, path: list[str], key: str) -> Any:
    for name in path:
        if not hasattr(obj, name):
            raise ValueError(f"paper value {key!r}: {type(obj).__name__} has no field {name!r}")
        obj = getattr(obj, name)
    return obj


def _matches(paper: Any, artifact: Any) -> bool:
    if isinstance(paper, float) or isinstance(artifact, float):
        number = isinstance(artifact, (int, float)) and not isinstance(artifact, bool)
        return number and bool(np.isclose(paper, artifact))
    return type(paper) is type(artifact) and paper == artifact


def paper_value_rows(values: Sequence[PaperValue] = PAPER_VALUES) -> pd.DataFrame:
    """One row per paper value: ``key``, ``paper`` (None: named without a value), ``artifact``
    (the default), ``matches`` and ``where``."""
    rows = []
    for v in values:
        actual = artifact_value(v)
        rows.append({"key": v.key, "paper": v.value, "artifact": actual,
                     "matches": v.value is not None and _matches(v.value, actual), "where": v.where})
    return pd.DataFrame(rows)


def uncovered_paper_values(values: Sequence[PaperValue] = PAPER_VALUES,
                           register: Sequence[Deviation] = DEVIATIONS) -> list[str]:
    """Keys whose default differs from the paper's value (or that the paper leaves without one)
    and that no entry of ``register`` explains (:attr:`Deviation.config_keys`)."""
    covered = {k for d in register for k in d.config_keys}
    rows = paper_value_rows(values)
    return [r.key for r in rows.itertuples() if not r.matches and r.key not in covered]


# ------------------------------------------------------------------------------ one-switch study
MIN_SWITCH_SEEDS = 3
"""Seeds per condition of the one-switch study (issue: one city × at least 3 seeds)."""


def deviation_specs(study: Study, *, city: str | None = None, seeds: Sequence[int] | None = None) -> list[RunSpec]:
    """The one-switch study: the engineered model and, for each one-switch deviation, the
    engineered model with that deviation's restoring overrides alone, on ``city`` (default: the
    profile's budget city, or the first with data) × ``seeds`` (default: the profile's first
    :data:`MIN_SWITCH_SEEDS`, as notebook 7 runs it).

    Raises
    ------
    ValueError
        If the city has no data in the study or fewer than :data:`MIN_SWITCH_SEEDS` seeds are
        given (a profile with fewer seeds, the CI-sized smoke profile, runs with all of its own).
    """
    if not study.profile.one_switch:
        return []
    city = city or (study.profile.budget_city if study.profile.budget_city in study.cities else study.cities[0])
    if city not in study.cities:
        raise ValueError(f"deviation_specs: city {city!r} has no data in the {study.name!r} study "
                         f"(available: {', '.join(study.cities)})")
    seeds = tuple(int(s) for s in (study.profile.seeds[:MIN_SWITCH_SEEDS] if seeds is None else seeds))
    if len(seeds) < min(MIN_SWITCH_SEEDS, len(study.profile.seeds)):
        raise ValueError(f"deviation_specs: the one-switch study needs at least {MIN_SWITCH_SEEDS} seeds (or all "
                         f"of a profile with fewer, e.g. smoke's), got {list(seeds)}")
    variants = [{}] + [d.restore for d in one_switch_deviations()]
    return [RunSpec("train_eval", ENGINEERED, city, s, study.scenario_keys, study.name, dict(o))
            for o in variants for s in seeds]


def one_switch_study(profile: str, *, city: str | None = None, seeds: Sequence[int] | None = None,
                     workers: int | None = None, executor: str = "local", address: str | None = None,
                     progress: bool = True) -> pd.DataFrame:
    """Train and evaluate the missing runs of :func:`deviation_specs` for ``profile``'s study (the
    engineered model's own runs on that city are the main grid's, reused from the run store) and
    return :func:`one_switch_table`.

    Raises
    ------
    unav_core.study.grid.runner.GridError
        If a run failed (its error is recorded; the next call retries it).
    """
    study = get_study(profile)
    specs = deviation_specs(study, city=city, seeds=seeds)
    if not specs:
        table = pd.DataFrame(columns=["variant", "success_rate_pct", "collision_rate_pct", "n_runs"])
        table.attrs["header"] = (
            f"Not trained in the {study.name!r} profile (its `one_switch` is off; register entry `quick_breadth`): "
            f"the one-switch study trains the engineered model and each of its {len(one_switch_deviations())} "
            f"switches alone on one city x {MIN_SWITCH_SEEDS} seeds at {study.profile.train_episodes:,} episodes "
            "per run; `make reproduce PROFILE=paper` runs it.")
        return table
    study.prepare()
    run_grid(specs, run_spec, workers=grid_workers(study.profile, workers, executor), progress=progress,
             executor=executor, address=address).raise_on_failure()
    return one_switch_table(load_results(specs))


def _variant_of_overrides() -> dict[str, str]:
    """JSON of a spec's overrides (as :func:`~unav_core.study.grid.runner.load_results` tags them) → variant."""
    out = {json.dumps({}, sort_keys=True): BASELINE}
    out.update({json.dumps(d.restore, sort_keys=True): d.key for d in one_switch_deviations()})
    return out


def one_switch_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Per variant (the engineered model, then each one-switch deviation): held-out success and
    collision rate (%) over runs with the cell's 95 % interval (IQM from 4 runs, the mean below:
    ``estimator``), ``n_runs``, and ``p_better_success`` / ``p_fewer_collisions``: the probability
    that a run of the variant beats a run of the engineered model (strata: the training city), its
    bootstrap interval (only from :data:`~unav_core.study.analysis.stats.MIN_BOOTSTRAP_RUNS` runs per city
    and not of zero width), its two-sided permutation p (``_p``) and that p Holm-adjusted over all
    the table's comparisons (``_p_holm``: one family).

    Parameters
    ----------
    episodes
        Evaluation episodes of the :func:`deviation_specs` runs (``load_results(specs)``).

    Raises
    ------
    ValueError
        If the engineered model's runs are missing (nothing to compare with).
    """
    variant = episodes["overrides"].map(_variant_of_overrides())
    episodes = episodes[(episodes["method"] == ENGINEERED) & variant.notna()].assign(variant=variant)
    runs = {v: own_city_runs(per_run(g.drop(columns="variant")), [ENGINEERED])
            for v, g in episodes.groupby("variant", sort=False)}
    if BASELINE not in runs or runs[BASELINE].empty:
        raise ValueError("one_switch_table: no runs of the engineered model without overrides to compare with")

    def by_city(df: pd.DataFrame, metric: str, sign: float = 1.0) -> dict[str, np.ndarray]:
        return {c: sign * g[metric].to_numpy(dtype=float) for c, g in df.groupby("city")}

    base = runs[BASELINE]
    rows = []
    for key in [BASELINE] + [d.key for d in one_switch_deviations()]:
        if key not in runs or runs[key].empty:
            continue
        df = runs[key]
        row: dict[str, Any] = {"variant": key, "overrides": json.dumps(_restore(key), sort_keys=True),
                               "n_runs": len(df)}
        for metric in ("success_rate_pct", "collision_rate_pct"):
            ci = cell_interval(by_city(df, metric), tasks=int(df["episodes"].min()))
            row[metric], row[f"{metric}_lo"], row[f"{metric}_hi"] = ci.point, ci.low, ci.high
            row["estimator"] = ci.estimator
        for name, metric, sign in (("p_better_success", "success_rate_pct", 1.0),
                                   ("p_fewer_collisions", "collision_rate_pct", -1.0)):
            common = sorted(set(df["city"]) & set(base["city"]))
            if key == BASELINE or not common:
                row.update(dict.fromkeys((name, f"{name}_lo", f"{name}_hi", f"{name}_p"), float("nan")))
                continue
            x = {c: by_city(df, metric, sign)[c] for c in common}
            y = {c: by_city(base, metric, sign)[c] for c in common}
            ci = probability_of_improvement(x, y)
            shown = min(min(len(x[c]), len(y[c])) for c in common) >= MIN_BOOTSTRAP_RUNS and ci.high > ci.low
            row.update({name: ci.point, f"{name}_lo": ci.low if shown else float("nan"),
                        f"{name}_hi": ci.high if shown else float("nan"), f"{name}_p": improvement_p_value(x, y)})
        rows.append(row)
    table = pd.DataFrame(rows)
    names = ("p_better_success", "p_fewer_collisions")
    adjusted = np.split(holm(np.concatenate([table[f"{n}_p"].to_numpy(dtype=float) for n in names])), len(names))
    return table.assign(**{f"{n}_p_holm": a for n, a in zip(names, adjusted)})


def _restore(key: str) -> dict[str, Any]:
    return {} if key == BASELINE else dict(get_deviation(key).restore)


def measured_effects(table: pd.DataFrame) -> dict[str, str]:
    """Deviation key → its measured effect, one line, from :func:`one_switch_table`'s rows (none
    where the profile does not train the one-switch study)."""
    if table.empty:
        return {}
    base = table[table["variant"] == BASELINE].iloc[0]

    def interval(r: dict, name: str, *, digits: int = 1) -> str:
        return format_interval(r[name], r[f"{name}_lo"], r[f"{name}_hi"], int(r["n_runs"]), scale=1, digits=digits)

    def p_better(r: dict, name: str) -> str:
        shown = interval(r, name, digits=2) if np.isfinite(r[f"{name}_lo"]) else f"{r[name]:.2f} (n={int(r['n_runs'])})"
        return f"{shown}, p = {r[f'{name}_p']:.2g}, Holm {r[f'{name}_p_holm']:.2g}"

    return {r["variant"]: (f"success {interval(r, 'success_rate_pct')} vs engineered {base['success_rate_pct']:.1f}; "
                           f"P(better) {p_better(r, 'p_better_success')}; "
                           f"collisions {interval(r, 'collision_rate_pct')} vs {base['collision_rate_pct']:.1f}; "
                           f"P(fewer) {p_better(r, 'p_fewer_collisions')}")
            for r in table[table["variant"] != BASELINE].to_dict("records")}
