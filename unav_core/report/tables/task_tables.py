"""Tables of a city's navigation-task dataset (notebook 03): terms, levels, correlations, counts.

Each builder reads a :class:`~unav_core.tasks.tasksets.TaskSet` (its raw Eq. 7 terms, D, levels
and splits) and returns a ``pandas.DataFrame`` ready for :func:`~unav_core.report.tables.save_table`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ...maps.city_rows import portable_text
from ...tasks.difficulty import TERM_UNITS, TERMS
from ...tasks.tasksets import TaskSet


def term_summary(tasks: TaskSet) -> pd.DataFrame:
    """Distribution of each raw Eq. 7 term and of D: mean, std and quantiles."""
    rows = []
    for name, x, unit in [*((t, getattr(tasks, f"raw_{t}"), TERM_UNITS[t]) for t in TERMS), ("D", tasks.D, "")]:
        q = np.quantile(x, [0.1, 0.5, 0.9])
        rows.append({"city": tasks.city, "term": name, "unit": unit, "mean": float(x.mean()), "std": float(x.std()),
                     "p10": q[0], "median": q[1], "p90": q[2]})
    return pd.DataFrame(rows)


def level_table(tasks: TaskSet) -> pd.DataFrame:
    """Per curriculum level: Eq. 9 bounds, task counts (train/eval) and mean D, route length, hops."""
    rows = []
    for k in range(tasks.n_levels):
        sel = tasks.level == k
        rows.append({"city": tasks.city, "level": k + 1, "T_low": tasks.thresholds[k],
                     "T_high": tasks.thresholds[k + 1],
                     "tasks": int(sel.sum()), "train": int((sel & (tasks.split == "train")).sum()),
                     "eval": int((sel & (tasks.split == "eval")).sum()),
                     "mean_D": float(tasks.D[sel].mean()) if sel.any() else np.nan,
                     "mean_route_m": float(tasks.shortest_m[sel].mean()) if sel.any() else np.nan,
                     "mean_hops": float(tasks.hops[sel].mean()) if sel.any() else np.nan})
    return pd.DataFrame(rows)


def term_correlations(tasks: TaskSet) -> pd.DataFrame:
    """Spearman rank correlations between the four terms and D (a square table)."""
    df = pd.DataFrame({t: getattr(tasks, f"raw_{t}") for t in TERMS} | {"D": tasks.D})
    corr = df.corr(method="spearman")
    corr.insert(0, "term", corr.index)
    corr.insert(0, "city", tasks.city)
    return corr.reset_index(drop=True)


def dataset_states(entries: list[tuple[str, TaskSet | None, str]]) -> pd.DataFrame:
    """The navigation-task dataset per city (``(city, tasks or None, reason)`` each) and in total.

    ``route_states`` counts the navigation states on the tasks' shortest routes (nodes
    visited, start and goal included); the paper reports "more than 60,000 navigation
    states" without defining them.
    """
    rows = []
    for city, tasks, reason in entries:
        if tasks is None:
            rows.append({"city": city, "status": "no data", "reason": portable_text(reason)})
            continue
        rows.append({"city": city, "status": "ok", "reason": "", "tasks": len(tasks),
                     "train_tasks": int((tasks.split == "train").sum()),
                     "eval_tasks": int((tasks.split == "eval").sum()),
                     "goal_pool": int(tasks.goal_pool.shape[0]), "start_nodes": int(np.unique(tasks.start).size),
                     "route_states": int((tasks.hops + 1).sum()), "mean_route_m": float(tasks.shortest_m.mean()),
                     "median_hops": float(np.median(tasks.hops)), "mean_D": float(tasks.D.mean())})
    df = pd.DataFrame(rows)
    ok = df[df["status"] == "ok"]
    if len(ok):
        total = {"city": "all", "status": "ok", "reason": ""}
        for col in ("tasks", "train_tasks", "eval_tasks", "goal_pool", "start_nodes", "route_states"):
            total[col] = int(ok[col].sum())
        df = pd.concat([df, pd.DataFrame([total])], ignore_index=True)
    for col in ("tasks", "train_tasks", "eval_tasks", "goal_pool", "start_nodes", "route_states"):
        if col in df:
            df[col] = df[col].astype("Int64")  # counts stay integers beside "no data" rows
    return df
