"""Graph env against SUMO: a checkpointed PPO-LSTM policy drives in closed loop, the transfer-gap and
failure tables by hand, and the closed loop's scope."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sumo_helpers import (
    world_of,
)

from unav_core.env import EnvConfig
from unav_core.sumo_eval import evaluate_closed_loop

AS_WRITTEN_STATE = EnvConfig(local_map="ego_graph", observe_position=True)


@pytest.mark.parametrize(("env_cfg", "schedule"), [(EnvConfig(), "rollout"), (AS_WRITTEN_STATE, "episode")],
                         ids=["engineered", "as_written"])
def test_a_checkpointed_ppo_lstm_policy_drives_in_closed_loop(sumo_crop, tmp_path, env_cfg, schedule):
    """The learned-policy path: a train.py checkpoint (one short update) of a learner trained on 4
    envs (Algorithm 1's schedule: one), loaded into a learner of one env, copied per episode, its LSTM
    fed r_{t-1} by the closed loop; as written (local map, position, Algorithm 1's schedule) the ego
    builds the same observation from the live simulation."""
    from unav_core.agents.ppo import PPOConfig
    from unav_core.agents.train import TrainConfig, train
    from unav_core.env import NavVectorEnv
    from unav_core.sumo_eval.compare import CheckpointPolicy

    world = world_of(sumo_crop)
    cfg = PPOConfig(use_lstm=True, schedule=schedule, bptt_steps=0 if schedule == "episode" else 8)
    n_envs = 1 if schedule == "episode" else 4
    train(NavVectorEnv(n_envs, world=world, config=env_cfg), cfg, config=TrainConfig(total_episodes=4),
          out_dir=tmp_path)
    tasks = world.tasks.indices(split="eval")[:2]
    policy = CheckpointPolicy(tmp_path / "checkpoint.pt", cfg, env_config=env_cfg, seed=0)
    df = evaluate_closed_loop(world, policy, tasks, seed=0, env_config=env_cfg)
    assert len(df) == 2 and (df["steps"] > 0).all()
    assert not df["reason"].str.startswith("simulation crashed").any()
    # an untrained policy wanders: it ends by reaching the goal, the step limit or a SUMO outcome
    limit = EnvConfig().step_limit(world.tasks.hops[tasks])
    assert ((df["steps"] <= limit) | df["success"]).all()
    assert np.isfinite(df["return"]).all()


def test_transfer_gap_table_puts_both_backends_side_by_side():
    from unav_core.sumo_eval.compare import failure_reasons_table, transfer_gap_table

    base = {"city": "erbil", "method": "astar", "collision": False, "shortest_length_m": 100.0}
    graph = [dict(base, backend="graph", success=s, path_length_m=120.0, travel_time_s=60.0) for s in (1, 1, 1, 0)]
    sumo = [dict(base, backend="sumo", success=s, path_length_m=115.0, graph_path_m=130.0, travel_time_s=90.0,
                 failed=not s, reason="" if s else "teleport", background_collision_pct=2.0, ego_follow_s=f)
            for s, f in ((1, 0.0), (0, 4.0), (0, 0.0), (0, 0.0))]
    episodes = pd.DataFrame(graph + sumo)
    row = transfer_gap_table(episodes, {("erbil", "ppo"): "no checkpoint"}).set_index("method")
    assert row.loc["astar", "success_graph_pct"] == 75.0 and row.loc["astar", "success_sumo_pct"] == 25.0
    assert row.loc["astar", "success_gap_pp"] == -50.0
    assert row.loc["astar", "n_graph"] == 4 and row.loc["astar", "n_sumo"] == 4
    # Wilson 95 % intervals, by hand: 3/4 -> [30.06, 95.44] %, 1/4 -> [4.56, 69.94] %
    assert row.loc["astar", "success_graph_low_pct"] == pytest.approx(30.06, abs=0.01)
    assert row.loc["astar", "success_graph_high_pct"] == pytest.approx(95.44, abs=0.01)
    assert row.loc["astar", "success_sumo_low_pct"] == pytest.approx(4.56, abs=0.01)
    assert row.loc["astar", "success_sumo_high_pct"] == pytest.approx(69.94, abs=0.01)
    assert row.loc["astar", "ego_follow_pct"] == 25.0
    assert row.loc["astar", "path_ratio_graph"] == pytest.approx(1.2)
    assert row.loc["astar", "path_ratio_sumo"] == pytest.approx(1.3)  # graph lengths of the roads taken
    assert row.loc["astar", "sumo_odometer_m"] == 115.0 and row.loc["astar", "sumo_failed_pct"] == 75.0
    assert row.loc["ppo", "status"] == "not trained"
    out = failure_reasons_table(episodes).set_index("outcome")["episodes"]
    assert out.to_dict() == {"success": 1, "teleport": 3}


def test_closed_loop_scope_names_the_cities_and_what_drives_there():
    from unav_core.sumo_eval.compare import closed_loop_scope

    scope = closed_loop_scope("smoke", ["erbil", "atlantis"])
    assert scope.cities == ["erbil"] and scope.no_data == {}
    assert scope.summary == ("closed loop on ['erbil'] within the study area: 1 held-out task(s) per scenario "
                             "(6 per city and method) starting within the first 300 s of traffic; all methods "
                             "share each city's SUMO runs")
