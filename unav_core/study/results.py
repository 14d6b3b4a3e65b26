"""From the study's run results to the paper's tables (5, 6, 7, 8, Figure 2, generalization).

:func:`load_study` runs whatever is missing of the grid (:func:`unav_core.study.runs.study_specs`)
and returns one row per evaluation episode. The table builders reduce those episodes to
metrics per seed (:func:`unav_core.study.evaluate.episode_metrics`), then to the mean and a
bootstrap 95 % CI over seeds (:func:`unav_core.study.evaluate.summarize`). Every per-city table
lists all six cities; those without data are "no data" rows with the reason. The column
names follow :mod:`unav_core.report.check`'s schema.
"""

from __future__ import annotations

from collections.abc import Sequence

import pandas as pd

from ..config import get_profile
from ..maps.dataset import load_study_graphs
from ..report.tables import complete_cities
from ..tasks.scenarios import SCENARIOS
from .evaluate import episode_metrics, generalization_score, summarize
from .grid import ABLATIONS, BASELINES, METHODS, load_results, method_label, run_grid
from .runs import estimate_seconds, prepare_worlds, run_spec, study_specs, with_aliases

METRICS = ("success_rate_pct", "collision_rate_pct", "path_length_m", "path_ratio", "convergence_episodes")
TABLE7_METHODS = ("astar", "ppo", "ppo_lstm", "sac", "proposed", "astar_replan", "oracle")


def load_study(profile: str, *, workers: int | None = None, progress: bool = True) -> pd.DataFrame:
    """Run the missing runs of ``profile``'s study and return every evaluation episode.

    Raises
    ------
    unav_core.study.grid.GridError
        If a run failed (its error is recorded and printed; the next call retries it).
    """
    prepare_worlds(profile)
    specs = study_specs(profile)
    workers = get_profile(profile).workers if workers is None else workers
    if profile == "paper":
        print(f"measured estimate for the paper profile's training: {estimate_seconds(profile) / 3600:.1f} h "
              f"on {workers} worker(s) (finished runs are skipped)")
    run_grid(specs, run_spec, workers=workers, progress=progress)
    return with_aliases(load_results(specs))


def no_data_reasons(profile: str) -> dict[str, str]:
    """City key → why it has no data, for the profile's cities without road data."""
    prof = get_profile(profile)
    return {c.city.key: c.reason for c in load_study_graphs(prof.cities, radius_m=prof.radius_m) if not c.available}


def per_seed(episodes: pd.DataFrame, by: Sequence[str]) -> pd.DataFrame:
    """Metrics per group ``by`` and seed (convergence episodes carried from the training run)."""
    rows = []
    for key, grp in episodes.groupby([*by, "seed"], sort=False):
        row = dict(zip([*by, "seed"], key))
        row.update(episode_metrics(grp))
        conv = grp["convergence_episodes"] if "convergence_episodes" in grp else pd.Series(dtype=float)
        row["convergence_episodes"] = float(conv.iloc[0]) if len(conv) and conv.notna().any() else float("nan")
        rows.append(row)
    return pd.DataFrame(rows)


def _own_city(episodes: pd.DataFrame) -> pd.DataFrame:
    return episodes[episodes["eval_city"] == episodes["city"]]


def _labels(df: pd.DataFrame, table: str) -> pd.DataFrame:
    df.insert(df.columns.get_loc("method") + 1, "label", [method_label(m, table=table) for m in df["method"]])
    return df


def table5(episodes: pd.DataFrame, reasons: dict[str, str]) -> pd.DataFrame:
    """Table 5: the proposed method per city (SR, CR, path length, convergence episodes)."""
    own = _own_city(episodes[episodes["method"] == "proposed"])
    df = summarize(per_seed(own, ["city"]), ["city"], METRICS)
    return complete_cities(df, reasons)


def table6(episodes: pd.DataFrame) -> pd.DataFrame:
    """Table 6: every method pooled over the available cities (mean over seeds of the pooled rates)."""
    own = _own_city(episodes[episodes["method"].isin(BASELINES)])
    df = summarize(per_seed(own, ["method"]), ["method"], METRICS)
    df = df.set_index("method").reindex([m for m in BASELINES if m in set(df["method"])]).reset_index()
    df.loc[~df["method"].map(lambda m: METHODS[m].learned), "convergence_episodes"] = float("nan")
    return _labels(df, "table6")


def table7(episodes: pd.DataFrame, reasons: dict[str, str]) -> pd.DataFrame:
    """Table 7: per city and method, SR (and CR, path length)."""
    own = _own_city(episodes[episodes["method"].isin(TABLE7_METHODS)])
    df = summarize(per_seed(own, ["city", "method"]), ["city", "method"], METRICS[:4])
    order = {m: i for i, m in enumerate(TABLE7_METHODS)}
    df = df.sort_values("method", key=lambda s: s.map(order), kind="stable")
    df = complete_cities(df, reasons, per={"method": list(TABLE7_METHODS)})
    return _labels(df, "table7")


def table8(episodes: pd.DataFrame) -> pd.DataFrame:
    """Table 8: the full model and its ablations, pooled over the available cities."""
    own = _own_city(episodes[episodes["method"].isin(ABLATIONS)])
    df = summarize(per_seed(own, ["method"]), ["method"], METRICS)
    df = df.set_index("method").reindex([m for m in ABLATIONS if m in set(df["method"])]).reset_index()
    return _labels(df, "table8")


def scenario_table(episodes: pd.DataFrame) -> pd.DataFrame:
    """Figure 2's data: success rate per scenario type and method, pooled over cities."""
    own = _own_city(episodes[episodes["method"].isin(BASELINES)])
    df = summarize(per_seed(own, ["scenario_key", "method"]), ["scenario_key", "method"],
                   ("success_rate_pct", "collision_rate_pct"))
    names = {s.key: s.name for s in SCENARIOS}
    df.insert(1, "scenario", df["scenario_key"].map(names))
    return _labels(df, "table6")


def generalization_table(episodes: pd.DataFrame, reasons: dict[str, str]) -> pd.DataFrame:
    """Cross-city generalization of the proposed method, per held-out city.

    ``seen_success_rate_pct``: the model trained on the city; ``success_rate_pct``: models
    trained on each other available city, evaluated on this one (mean over those models
    and seeds); ``generalization_score`` = unseen ÷ seen.
    """
    prop = episodes[episodes["method"] == "proposed"]
    cols = ("success_rate_pct", "collision_rate_pct")
    seen = summarize(per_seed(_own_city(prop), ["eval_city"]), ["eval_city"], cols)
    other = prop[prop["eval_city"] != prop["city"]]
    rows = []
    for city in seen["eval_city"]:
        s = seen.loc[seen["eval_city"] == city].iloc[0]
        row = {"city": city, "seen_success_rate_pct": s["success_rate_pct"],
               "seen_collision_rate_pct": s["collision_rate_pct"]}
        mine = other[other["eval_city"] == city]
        if len(mine):
            u = summarize(per_seed(mine, ["eval_city"]), ["eval_city"], cols).iloc[0]
            row.update(trained_on=",".join(sorted(set(mine["city"]))), success_rate_pct=u["success_rate_pct"],
                       success_rate_pct_lo=u["success_rate_pct_lo"], success_rate_pct_hi=u["success_rate_pct_hi"],
                       collision_rate_pct=u["collision_rate_pct"],
                       generalization_score=generalization_score(u["success_rate_pct"], s["success_rate_pct"]))
        rows.append(row)
    return complete_cities(pd.DataFrame(rows), reasons)


def transfer_matrix(episodes: pd.DataFrame) -> pd.DataFrame:
    """Success rate (%) of the proposed method: rows = training city, columns = evaluation city."""
    prop = episodes[episodes["method"] == "proposed"]
    m = per_seed(prop, ["city", "eval_city"]).groupby(["city", "eval_city"])["success_rate_pct"].mean()
    return m.unstack("eval_city")


def headline(table6_df: pd.DataFrame) -> str:
    """One line per method: success and collision rate with their CIs."""
    lines = []
    for _, r in table6_df.iterrows():
        lines.append(f"{r['label']:32s} success {r['success_rate_pct']:5.1f}% "
                     f"[{r['success_rate_pct_lo']:.1f}, {r['success_rate_pct_hi']:.1f}]  "
                     f"collision {r['collision_rate_pct']:5.1f}%")
    return "\n".join(lines)

