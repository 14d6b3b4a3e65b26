"""Task sets on a real crop: terms in range, distances, splits, selection, save/load, reweighting."""

from __future__ import annotations

import numpy as np
import pytest
from hand_graphs import hand_graph
from scipy.sparse.csgraph import dijkstra

from unav_core.tasks.difficulty import DISTANCE_ONLY, DifficultyConfig, assign_levels
from unav_core.tasks.scenario_types import SCENARIO_KEYS, scenario_code
from unav_core.tasks.scenarios import build_task_set
from unav_core.tasks.tasksets import GoalPool, TaskSet, assemble_tasks


@pytest.fixture(scope="module")
def crop_tasks(erbil_crop):
    return build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=0)


def test_task_set_on_a_real_crop(erbil_crop, crop_tasks):
    t = crop_tasks
    assert len(t) == 1200
    assert (t.shortest_m >= DifficultyConfig().min_distance_m).all() and (t.hops >= 3).all()
    np.testing.assert_allclose(t.shortest_m, t.raw_d, rtol=1e-5)
    for name in ("d", "c", "o", "m", "D"):
        x = getattr(t, name)
        assert np.isfinite(x).all() and x.min() >= 0 and x.max() <= 1 + 1e-9
    assert t.d.max() == pytest.approx(1.0) and t.c.max() == pytest.approx(1.0)
    np.testing.assert_array_equal(assign_levels(t.D, t.thresholds), t.level)
    # distances: the precomputed d_geo equals Dijkstra from the start on the forward graph
    d = dijkstra(erbil_crop.csr(), indices=t.start[:20])
    np.testing.assert_allclose(d[np.arange(20), t.goal[:20]], t.shortest_m[:20], rtol=1e-5)
    np.testing.assert_array_equal(t.pool.nodes[t.goal_index], t.goal)
    # train and eval disjoint, no (start, goal) pair twice
    pairs = set(zip(t.start.tolist(), t.goal.tolist()))
    assert len(pairs) == len(t)
    assert (t.split == "eval").sum() == 6 * 40


def test_indices_select_by_split_and_scenario(crop_tasks):
    t = crop_tasks
    train, ev = t.indices(split="train"), t.indices(split="eval")
    assert len(train) + len(ev) == len(t) and not set(train) & set(ev)
    assert (t.split[ev] == "eval").all()
    for key in SCENARIO_KEYS:
        idx = t.indices(split="eval", scenario=key)
        assert len(idx) == 40 and (t.scenario[idx] == scenario_code(key)).all()
    np.testing.assert_array_equal(t.indices(), np.arange(len(t)))
    with pytest.raises(ValueError, match="unknown split 'test'"):
        t.indices(split="test")
    with pytest.raises(ValueError, match="unknown scenario"):
        t.indices(scenario="rush_hour")


def test_save_and_load_round_trip(crop_tasks, tmp_path):
    t = crop_tasks
    t.save(tmp_path / "tasks.parquet")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tasks.npz", "tasks.parquet"]  # no temp files
    back = TaskSet.load(tmp_path / "tasks.parquet")
    for name, col in t.task_columns().items():
        np.testing.assert_array_equal(getattr(back, name), col)
    np.testing.assert_array_equal(back.dist_to_goal, t.dist_to_goal)
    np.testing.assert_array_equal(back.next_edge, t.next_edge)
    assert back.city == t.city and back.weights == t.weights and back.n_levels == t.n_levels


def test_reweighted_keeps_tasks_and_orders_by_distance(crop_tasks):
    dist_only = crop_tasks.reweighted(DISTANCE_ONLY)
    np.testing.assert_array_equal(dist_only.start, crop_tasks.start)
    np.testing.assert_allclose(dist_only.D, crop_tasks.d)
    # distance-only levels are ordered by route length: every level-1 task is shorter than every level-5 task
    assert crop_tasks.shortest_m[dist_only.level == 0].max() <= crop_tasks.shortest_m[dist_only.level == 4].min()
    assert not np.array_equal(dist_only.level, crop_tasks.level)
    assert dist_only.weights == DISTANCE_ONLY and crop_tasks.reweighted(DISTANCE_ONLY, n_levels=3).n_levels == 3


def test_bad_inputs(erbil_crop):
    with pytest.raises(ValueError, match="goal node .* is not in the graph"):
        GoalPool.build(erbil_crop, np.array([erbil_crop.n_nodes]))
    g = hand_graph({0: (0.0, 0.0), 1: (100.0, 0.0)}, [(0, 1)])
    pool = GoalPool.build(g, np.array([1]))
    kw = dict(scenario=np.zeros(1), traffic_time_s=np.zeros(1), split=np.array(["train"]),
              occupancy=np.zeros(g.n_edges), bottleneck=np.zeros(g.n_edges))
    with pytest.raises(ValueError, match="unreachable or equal"):
        assemble_tasks(g, pool, np.array([1]), np.array([0]), **kw)
    with pytest.raises(ValueError, match="start node 5 is not in the graph"):
        assemble_tasks(g, pool, np.array([5]), np.array([0]), **kw)
