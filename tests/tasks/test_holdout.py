"""Spatial hold-out on a real crop: disjoint areas, the right share of nodes, deterministic, non-empty."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from unav_core.tasks.holdout import spatial_split
from unav_core.tasks.scenarios import build_task_set


@pytest.fixture(scope="module")
def tasks(erbil_crop):
    return build_task_set(erbil_crop, n_tasks=1200, n_eval=40, horizon_s=600.0, seed=0)


def test_areas_are_disjoint_and_hold_the_asked_share(erbil_crop, tasks):
    s = spatial_split(erbil_crop, tasks, seed=0)
    held = s.held_out_nodes
    assert held.shape == (erbil_crop.n_nodes,) and held.dtype == bool
    assert abs(held.mean() - 0.25) <= 1.0 / erbil_crop.n_nodes
    # train and seen tasks lie wholly outside, test tasks wholly inside the held-out area
    for idx in (s.train, s.seen):
        assert not held[tasks.start[idx]].any() and not held[tasks.goal[idx]].any()
    assert held[tasks.start[s.test]].all() and held[tasks.goal[s.test]].all()
    assert not set(np.concatenate([tasks.start[s.train], tasks.goal[s.train]])) & set(np.flatnonzero(held))
    # splits: training tasks from the train split, test and seen from the eval split
    assert (tasks.split[s.train] == "train").all()
    assert (tasks.split[s.test] == "eval").all() and (tasks.split[s.seen] == "eval").all()
    assert not set(s.test) & set(s.seen)
    # exactly the tasks with one end on each side are dropped
    ends = held[tasks.start].astype(int) + held[tasks.goal]
    ev = tasks.split == "eval"
    assert len(s.test) + len(s.seen) == (ev & (ends != 1)).sum()
    assert len(s.train) == (~ev & (ends == 0)).sum()
    assert s.counts() == {"train_area_nodes": int((~held).sum()), "held_out_nodes": int(held.sum()),
                          "train_tasks": len(s.train), "test_tasks": len(s.test), "seen_tasks": len(s.seen),
                          "matched_pairs": len(s.test_matched)}
    assert min(len(s.train), len(s.test), len(s.seen)) > 0


def test_matched_pairs_share_scenario_and_level_and_have_close_routes(erbil_crop, tasks):
    s = spatial_split(erbil_crop, tasks, seed=0)
    t, m = s.test_matched, s.seen_matched
    assert len(t) == len(m) == len(s.test)  # every test task has a partner (the seen area has more tasks)
    assert set(t) <= set(s.test) and set(m) <= set(s.seen) and len(set(m)) == len(m)  # each seen task once
    np.testing.assert_array_equal(t, s.test)  # in the order of test
    assert (tasks.level[t] == tasks.level[m]).mean() > 0.9 and (tasks.scenario[t] == tasks.scenario[m]).mean() > 0.8
    length = tasks.shortest_m
    # like for like: the matched seen tasks have the test tasks' mean route length, all seen tasks do not
    assert abs(length[m].mean() - length[t].mean()) < 0.05 * length[t].mean()
    assert abs(length[s.seen].mean() - length[t].mean()) > abs(length[m].mean() - length[t].mean())


def test_matching_by_hand():
    from types import SimpleNamespace

    from unav_core.tasks.holdout import match_by_difficulty
    ts = SimpleNamespace(level=np.array([0, 0, 1, 0, 0, 1]), scenario=np.zeros(6, dtype=int),
                         shortest_m=np.array([100., 900., 500., 120., 880., 40.]))
    # test tasks 0 (level 0, 100 m), 1 (level 0, 900 m), 2 (level 1); pool 3 (0, 120 m), 4 (0, 880 m), 5 (1, 40 m)
    test, partner = match_by_difficulty(ts, np.array([0, 1, 2]), np.array([3, 4, 5]))
    assert test.tolist() == [0, 1, 2] and partner.tolist() == [3, 4, 5]
    test, partner = match_by_difficulty(ts, np.array([0, 2, 1]), np.array([4, 5]))  # the pool runs out
    assert test.tolist() == [0, 2] and partner.tolist() == [4, 5]
    ts.scenario[3] = 1  # task 3 is of another scenario: task 0 takes task 4 (same scenario and level)
    assert match_by_difficulty(ts, np.array([0]), np.array([3, 4]))[1].tolist() == [4]
    assert match_by_difficulty(ts, np.array([0]), np.array([3, 5]))[1].tolist() == [3]  # same level, other scenario
    assert match_by_difficulty(ts, np.array([2]), np.array([3, 4]))[1].tolist() == [3]  # no level 1: nearest route


def test_the_area_is_the_cap_beyond_a_line(erbil_crop, tasks):
    east = spatial_split(erbil_crop, tasks, direction_deg=0.0)
    assert east.direction_deg == 0.0
    held = east.held_out_nodes
    assert erbil_crop.x[held].min() >= erbil_crop.x[~held].max()  # the easternmost quarter
    north = spatial_split(erbil_crop, tasks, direction_deg=90.0, held_out_fraction=0.4)
    assert erbil_crop.y[north.held_out_nodes].min() >= erbil_crop.y[~north.held_out_nodes].max()
    assert abs(north.held_out_nodes.mean() - 0.4) <= 1.0 / erbil_crop.n_nodes


def test_deterministic_per_seed(erbil_crop, tasks):
    a, b = spatial_split(erbil_crop, tasks, seed=3), spatial_split(erbil_crop, tasks, seed=3)
    assert a.direction_deg == b.direction_deg and a.cut_m == b.cut_m
    for name in ("held_out_nodes", "train", "test", "seen"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    other = spatial_split(erbil_crop, tasks, seed=4)
    assert other.direction_deg != a.direction_deg
    assert not np.array_equal(other.held_out_nodes, a.held_out_nodes)


def test_bad_inputs_and_too_few_tasks(erbil_crop, tasks):
    for f in (0.0, 1.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="held_out_fraction"):
            spatial_split(erbil_crop, tasks, held_out_fraction=f)
    with pytest.raises(ValueError, match="tasks are of city 'mosul'"):
        spatial_split(erbil_crop, replace(tasks, city="mosul"))
    with pytest.raises(ValueError, match="direction_deg must be finite"):
        spatial_split(erbil_crop, tasks, direction_deg=float("inf"))
    n_test = len(spatial_split(erbil_crop, tasks, seed=0).test)
    with pytest.raises(ValueError, match=rf"leaves {n_test} test tasks .* fewer than min_tasks={n_test + 1}"):
        spatial_split(erbil_crop, tasks, seed=0, min_tasks=n_test + 1)


def test_training_graph_drops_the_held_out_roads_and_keeps_the_largest_connected_part():
    from hand_graphs import hand_graph

    from unav_core.tasks.holdout import training_graph
    # a row 0-1-2-3-4 and a spur 5-6 hanging off node 4; holding out node 4 leaves {0..3} and {5, 6}
    g = hand_graph({i: (100.0 * i, 0.0) for i in range(5)} | {5: (400.0, 100.0), 6: (400.0, 200.0)},
                   [(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6)])
    held = np.zeros(g.n_nodes, dtype=bool)
    held[4] = True
    sub, kept = training_graph(g, held)
    assert kept.tolist() == [0, 1, 2, 3]
    assert sub.n_nodes == 4 and sub.n_edges == 6  # three two-way roads
    assert sub.x.tolist() == [0.0, 100.0, 200.0, 300.0]
    assert sub.edge_length.sum() == pytest.approx(600.0)
    with pytest.raises(ValueError, match="bool array of shape"):
        training_graph(g, np.zeros(3, dtype=bool))


def test_the_outer_area_lies_outside_the_circle_where_the_roads_are():
    from unav_core.tasks.holdout import outer_area
    rng = np.random.default_rng(0)
    r, phi = 5000.0 * np.sqrt(rng.uniform(0, 1, 2000)), rng.uniform(0, 2 * np.pi, 2000)
    inside = np.c_[r * np.cos(phi), r * np.sin(phi)]  # the study circle's own roads do not count
    north = np.c_[rng.normal(0, 300, 300), rng.normal(6000, 300, 300)]  # a town just north of the circle
    east = np.c_[rng.normal(6000, 300, 100), rng.normal(0, 300, 100)]
    pts = np.vstack([inside, north, east])
    area = outer_area(pts[:, 0], pts[:, 1], centre=(0.0, 0.0), study_radius_m=5000.0)
    assert area.direction_deg == 90.0 and (area.x, area.y) == pytest.approx((0.0, 6000.0))
    assert not area.contains(inside[:, 0], inside[:, 1]).any()
    assert np.hypot(area.x, area.y) - area.radius_m >= 5000.0
    with pytest.raises(ValueError, match="does not reach beyond the study circle"):
        outer_area(inside[:, 0], inside[:, 1], centre=(0.0, 0.0), study_radius_m=5000.0)


def test_training_graph_on_a_real_crop_never_touches_the_held_out_area(erbil_crop, tasks):
    import networkx as nx

    from unav_core.tasks.holdout import training_graph
    s = spatial_split(erbil_crop, tasks, seed=0)
    sub, kept = training_graph(erbil_crop, s.held_out_nodes)
    assert not s.held_out_nodes[kept].any()
    assert sub.n_nodes == len(kept) and 0.5 * erbil_crop.n_nodes < sub.n_nodes < 0.76 * erbil_crop.n_nodes
    assert np.allclose(sub.x, erbil_crop.x[kept]) and np.allclose(sub.y, erbil_crop.y[kept])
    assert nx.is_strongly_connected(sub.to_networkx())
