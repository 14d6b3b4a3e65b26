"""The incentive table against episodes computed by hand from Eq. 5–6, and on a real world's tasks."""

from __future__ import annotations

import numpy as np
import pytest

from tests.hand_graphs import hand_graph
from unav_core.env import NavWorld, RewardConfig, no_events
from unav_core.report.incentives import (
    TABLE_COLUMNS,
    collision_batches,
    incentive_figure,
    incentive_sentence,
    incentive_table,
    shaping_forms,
)
from unav_core.tasks.scenario_types import scenario_code
from unav_core.tasks.tasksets import GoalPool, assemble_tasks
from unav_core.traffic import TrafficSeries

ROAD_M = 1000.0
"""Length of each of the line's two roads: 0 -1 km- 1 -1 km- 2, start 0, goal 2."""


@pytest.fixture(scope="module")
def line_world() -> NavWorld:
    g = hand_graph({0: (0.0, 0.0), 1: (ROAD_M, 0.0), 2: (2 * ROAD_M, 0.0)}, [(0, 1), (1, 2)], city="line")
    pool = GoalPool.build(g, np.array([2]))
    tasks = assemble_tasks(g, pool, np.array([0]), np.array([0]),
                           scenario=np.array([scenario_code("dense_intersections")]), traffic_time_s=np.array([0.0]),
                           split=np.array(["train"]), occupancy=np.zeros(g.n_edges), bottleneck=np.zeros(g.n_edges))
    ts = TrafficSeries.free_flow(g, interval_s=60.0, n_intervals=10)
    return NavWorld(g, tasks, traffic=ts, events=no_events(ts))


def _hand_returns(r: RewardConfig, w: float) -> dict[str, dict[tuple[str, int | None], float]]:
    """Eq. 5–6 summed by hand over the line's episodes (straight roads: no turn, U-turn or stop-go term).

    d_geo: 2 km at the start, 1 km at node 1, 0 at the goal; step limit max(32, ceil(3 × 2 hops)) = 32 waits.
    """
    tau, g, step, wait = w * r.shaping_tau, r.gamma, r.step_cost, r.wait_cost
    d0, d1 = 2 * ROAD_M, ROAD_M
    paper = {("success", None): (-step - tau * d1) + (r.goal_bonus - step - tau * 0.0),
             ("collision", 1): -r.collision_penalty - step - tau * d0,  # the vehicle stays at the start
             ("collision", 2): (-step - tau * d1) + (-r.collision_penalty - step - tau * d1),
             ("timeout", None): 32 * (-step - wait - tau * d0)}
    potential = {("success", None): (-step + tau * (d0 - g * d1)) + (r.goal_bonus - step + tau * (d1 - g * 0.0)),
                 ("collision", 1): -r.collision_penalty - step + tau * d0,  # terminal: d(s') := 0
                 ("collision", 2): (-step + tau * (d0 - g * d1)) + (-r.collision_penalty - step + tau * d1),
                 ("timeout", None): 32 * (-step - wait)}  # a wait earns no shaping
    none = {("success", None): -step + r.goal_bonus - step, ("collision", 1): -r.collision_penalty - step,
            ("collision", 2): -step - r.collision_penalty - step, ("timeout", None): 32 * (-step - wait)}
    return {"paper": paper, "potential": potential, "none": none}


def test_table_matches_the_hand_computed_episodes(line_world):
    r = RewardConfig()  # schedule "progress" from w = 0, reaching w = 1 at 30 % of training
    table = incentive_table(line_world, shaping_forms(r), progress=(0.0, 1.0), collision_steps=(1, 2))
    assert tuple(table.columns) == TABLE_COLUMNS
    assert len(table) == 2 * 3 * 4 and (table["n_tasks"] == 1).all()
    assert (table["level"] == line_world.tasks.level[0]).all()  # the one task is the top level
    for p, w in ((0.0, 0.0), (1.0, 1.0)):
        for shaping, expected in _hand_returns(r, w).items():
            for (outcome, step), value in expected.items():
                row = table[(table["progress"] == p) & (table["shaping"] == shaping) & (table["outcome"] == outcome)
                            & (table["step"].isna() if step is None else table["step"] == step)]
                assert len(row) == 1
                assert row["mean_return"].iloc[0] == pytest.approx(value, abs=1e-9), (p, shaping, outcome, step)
    paper = table[(table["progress"] == 1.0) & (table["shaping"] == "paper")]
    assert paper["outcome"].tolist() == ["success", "collision", "collision", "timeout"]
    assert paper["mean_steps"].tolist() == [2, 1, 2, 32]


def test_literal_eq5_pays_a_first_step_collision_far_more_than_a_timeout(line_world):
    # Default numbers: tau = 1e-3 per m, step 0.05, wait 0.02, collision 10, step limit 32, d_geo 2 km at the
    # start. Timeout: 32 x (-0.05 - 0.02 - 2.0) = -66.24; collision at step 1: -10 - 0.05 - 2.0 = -12.05;
    # success: (-0.05 - 1.0) + (10 - 0.05) = 8.9. Potential-based: timeout -2.24, collision -8.05, success 11.91.
    table = incentive_table(line_world, shaping_forms(RewardConfig()), progress=(1.0,), collision_steps=(1,))
    ret = table.set_index(["shaping", "outcome"])["mean_return"]
    assert ret["paper", "timeout"] == pytest.approx(-66.24, abs=1e-9)
    assert ret["paper", "collision"] == pytest.approx(-12.05, abs=1e-9)
    assert ret["paper", "timeout"] < ret["paper", "collision"] - 50
    assert ret["potential", "timeout"] == pytest.approx(-2.24, abs=1e-9)
    assert ret["potential", "timeout"] > ret["potential", "collision"]
    sentence = incentive_sentence(table)
    assert sentence == ("Before any training, a return-maximising agent prefers, at training progress 1, success at "
                        "every level under paper, potential and none shaping.")
    assert incentive_figure(table).axes


def test_collision_batches_keep_an_obstacle_off_another_route_before_its_step():
    routes = np.array([[0, 1, 2], [1, 2, -1], [5, 6, -1], [7, -1, -1]])
    # k = 2: row 1's first road (1) is row 0's second; row 3 has no second road
    assert [b.tolist() for b in collision_batches(routes, 2)] == [[0, 2], [1]]
    assert [b.tolist() for b in collision_batches(routes, 1)] == [[0, 1, 2, 3]]
    assert collision_batches(routes, 4) == []


def test_every_outcome_is_realised_on_a_real_worlds_tasks(nav_world):
    table = incentive_table(nav_world, shaping_forms(RewardConfig()), levels=(0,), progress=(1.0,),
                            collision_steps=(1, 3))
    assert set(table["outcome"]) == {"success", "collision", "timeout"}
    assert (table["level"] == 0).all()
    n_level0 = int(np.sum(nav_world.tasks.level[nav_world.tasks.indices(split="train")] == 0))
    assert (table.loc[table["outcome"] != "collision", "n_tasks"] == n_level0).all()
