"""Knobs of the navigation MDP (:class:`EnvConfig`), its reward (:class:`RewardConfig`, Eq. 5–6)
and the names of the observation features."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..maps.sources import ROAD_CLASSES
from ..validation import check_fields

ROAD_FEATURES = ("rel_cos", "rel_sin", "length", *ROAD_CLASSES, "congestion",
                 "obstacle_seen", "closure_seen", "next_degree", "u_turn", "valid", "end_goal_dist")
EGO_FEATURES = ("speed", "heading_cos", "heading_sin", "time_frac", "last_wait")
POSITION_FEATURES = ("pos_x", "pos_y")
"""Eq. 2's X_t, Y_t, appended to the ego features with ``EnvConfig.observe_position``."""
LOCAL_MAP_FEATURES = ("rel_cos", "rel_sin", "length", "congestion", "obstacle_seen", "closure_seen", "dead_end",
                      "end_goal_dist", "depth", "valid")
"""Features of each road of the local map (``EnvConfig.local_map``), see :mod:`unav_core.env.local_map`."""
LOCAL_MAPS = ("none", "ego_graph")
VISITED_FEATURE = "visited"
"""One-hop column appended after :data:`ROAD_FEATURES` with ``EnvConfig.observe_visited``."""
SENSOR_MISS_REDRAWS = ("interval", "step")
GOAL_FEATURES = ("dx", "dy", "dist")
EPISODE_KEYS = ("done", "success", "collision", "truncated", "return", "steps", "waits", "path_length_m",
                "shortest_length_m", "travel_time_s", "task_index", "level", "scenario", "episode_id")


@dataclass(frozen=True)
class EnvConfig:
    """Knobs of the MDP (none are given in the paper; sources noted per field).

    Parameters
    ----------
    max_actions_roads
        ``K``: out-road slots, equal for all cities so policies transfer (max out-degree of
        the six city cores is 8).
    sensor_range_m
        Range within which the planner view senses obstacles/closures; the out-roads of the
        current node are always sensed. 150 m: typical automotive camera/LiDAR range.
    sensor_miss_rate
        Probability of missing an obstacle/closure on a sensed road (per road and interval).
    sensor_miss_redraw
        When a miss is drawn again: ``"interval"`` (default; a hash of episode, road and 60-s
        traffic interval, so looking again within the interval gives the same miss) or
        ``"step"`` (a hash of episode, road and step: independent at every step, so looking
        again can see what the last look missed). Mechanism issue 21, memory ladder.
    closure_turnback_s
        Seconds lost when the vehicle enters an unsensed closed road and must turn back.
    min_speed_mps
        Floor on recorded speeds for travel times (a stalled SUMO edge would be infinite).
    step_limit_factor, min_step_limit
        Step limit per episode: ``max(min_step_limit, ceil(step_limit_factor × hops))``.
    length_scale_m, dist_scale_m, speed_scale_mps
        Observation scales (typical road length, typical goal distance, 80 km/h).
    obs_clip
        Scaled features are clipped to ``[-obs_clip, obs_clip]``.
    route_closure_at, route_closure_ahead, route_closure_s
        ``road_closures`` scenario: when (fractions of the shortest-route hops), how far
        ahead on the current shortest route and for how long roads close.
    observe_position
        Eq. 2's ``X_t, Y_t``: append the current node's coordinates, normalised to ``[0, 1]``
        within the study area's bounding box, to the ego features (``V_t`` is the ``speed``
        feature). Off by default (engineered model; deviation ``state_position``).
    local_map
        Algorithm 1 step 5's local-map encoder input: ``"none"`` (one-hop view only) or
        ``"ego_graph"`` (each road slot's row also carries the roads 2..``local_map_hops`` hops
        beyond it, :mod:`unav_core.env.local_map`; deviation ``local_map``).
    local_map_hops
        Depth of the ego graph (>= 2): per slot ``K + K² + ... + K^(hops−1)`` roads.
    observe_visited
        Append a one-hop column ``visited`` (:data:`VISITED_FEATURE`): 1 where the slot road's end
        node was already visited in this episode (the start node counts). The memory ladder's
        upper bound for a memoryless policy (issue 21); not the paper's state, off by default.
    privileged_route_length
        Replace the value of the ``end_goal_dist`` column (straight-line distance from the slot
        road's end to the goal) by the graph shortest-path distance from that end to the goal,
        ignoring events (the precomputed d_geo). Privileged map knowledge: the information
        ladder's upper bound (issues 19, 21); must never become a default.
    start_time
        ``"task"``: an episode starts at its task's ``traffic_time_s`` (reproducible
        evaluation); ``"random"``: uniform over the recorded horizon, drawn per episode from
        the env's seeded generator (more traffic situations per task in training).
    """

    max_actions_roads: int = 8
    sensor_range_m: float = 150.0
    sensor_miss_rate: float = 0.05
    sensor_miss_redraw: str = "interval"
    closure_turnback_s: float = 30.0
    min_speed_mps: float = 1.0
    step_limit_factor: float = 3.0
    min_step_limit: int = 32
    length_scale_m: float = 200.0
    dist_scale_m: float = 2000.0
    speed_scale_mps: float = 80.0 / 3.6
    obs_clip: float = 10.0
    route_closure_at: tuple[float, ...] = (0.3, 0.6)
    route_closure_ahead: int = 2
    route_closure_s: float = 600.0
    observe_position: bool = False
    local_map: str = "none"
    local_map_hops: int = 2
    observe_visited: bool = False
    privileged_route_length: bool = False
    start_time: str = "task"

    def __post_init__(self) -> None:
        check_fields(self, positive=("min_speed_mps", "step_limit_factor", "length_scale_m", "dist_scale_m",
                                     "speed_scale_mps", "obs_clip", "route_closure_s"),
                     non_negative=("sensor_range_m", "closure_turnback_s"), unit=("sensor_miss_rate",),
                     at_least={"max_actions_roads": 1, "min_step_limit": 1, "local_map_hops": 2},
                     choices={"start_time": ("task", "random"), "local_map": LOCAL_MAPS,
                              "sensor_miss_redraw": SENSOR_MISS_REDRAWS})
        if any(not 0.0 <= f <= 1.0 for f in self.route_closure_at):
            raise ValueError(f"EnvConfig.route_closure_at must be fractions in [0, 1], got {self.route_closure_at!r}")

    @property
    def local_map_roads(self) -> int:
        """Roads of the local map per road slot: ``K + K² + ... + K^(hops−1)`` (0 without a local map)."""
        K = int(self.max_actions_roads)
        return 0 if self.local_map == "none" else sum(K ** h for h in range(1, int(self.local_map_hops)))

    @property
    def road_columns(self) -> int:
        """Columns of the ``roads`` observation: the one-hop features (and ``visited``), then the slot's local map."""
        return self.one_hop_columns + self.local_map_roads * len(LOCAL_MAP_FEATURES)

    @property
    def one_hop_columns(self) -> int:
        """Columns of a slot's row before its local map: :data:`ROAD_FEATURES`, then ``visited`` if observed."""
        return len(ROAD_FEATURES) + int(self.observe_visited)

    @property
    def ego_features(self) -> tuple[str, ...]:
        """Names of the ``ego`` observation's columns."""
        return EGO_FEATURES + (POSITION_FEATURES if self.observe_position else ())

    def step_limit(self, hops):
        """Step limit of tasks whose shortest route has ``hops`` roads: ``max(min_step_limit,
        ceil(step_limit_factor × hops))`` (int64 array, or int for a scalar)."""
        limit = np.maximum(self.min_step_limit, np.ceil(self.step_limit_factor * np.asarray(hops))).astype(np.int64)
        return int(limit) if limit.ndim == 0 else limit


@dataclass(frozen=True)
class RewardConfig:
    """Named terms of Eq. 5–6 and the sparse-to-dense schedule.

    Parameters
    ----------
    goal_bonus
        ``R_goal`` on reaching the goal.
    step_cost
        ``r_step`` charged every step (moves and waits).
    wait_cost
        Extra cost of a wait, on top of ``step_cost``: a wait must cost at least as much as the
        cheapest move, or waiting out the clock is the safest thing a policy that does not yet
        know the way can do (measured: PPO-family runs collapsed into parking). The default
        equals ``turn_weight``, the largest smoothness cost of a move that is not a U-turn
        (``(1 − cos Δheading)/2 ≤ 1``). The paper has no such term; the wait action exists to
        let a closure or a jam clear, not to park.
    collision_penalty
        ``r_collision`` on a collision.
    shaping_tau
        ``τ`` of Eq. 5 per metre of shortest-path distance (1/km: crossing a typical 2 km
        task is worth about ``2`` against ``goal_bonus`` 10).
    shaping_mode
        ``"potential"`` (default, policy-invariant) or ``"paper"`` (literal Eq. 5); see the
        module docstring.
    gamma
        Discount used by the potential (set it to the learner's γ; paper: 0.99). A wait earns
        no shaping: it leaves d_geo unchanged, while the potential's ``d − γ·d`` would pay
        ``(1 − γ)·τ·d`` per wait, more the farther the vehicle stands from its goal (a bonus
        for parking; 0.025 per step at 2.5 km with the defaults).
    turn_weight, uturn_weight, stop_go_weight
        ``R_smooth``: times ``(1 − cos Δheading)/2`` between consecutive roads (0 straight,
        1/2 at a right angle), per U-turn, per switch between waiting and moving.
    schedule
        Shaping weight ``w``: ``"constant"`` (w = 1), ``"progress"`` (ramps from
        ``schedule_start`` to 1 as training progress goes 0 → ``schedule_ramp``, driven by
        :meth:`NavVectorEnv.set_progress`; the paper's sparse-to-dense transition) or
        ``"level"`` (w = (level+1)/K of the task's curriculum level).
    schedule_start, schedule_ramp
        Start weight and the progress fraction at which the ramp reaches 1.
    time_cost_per_s
        Cost per simulated second of the step (travel, turn-back or wait), so congestion enters
        the return (issue 21, dynamics ladder; the paper's reward has no time term). 0 by default.
    """

    goal_bonus: float = 10.0
    step_cost: float = 0.05
    wait_cost: float = 0.02
    collision_penalty: float = 10.0
    shaping_tau: float = 1e-3
    shaping_mode: str = "potential"
    gamma: float = 0.99
    turn_weight: float = 0.02
    uturn_weight: float = 0.1
    stop_go_weight: float = 0.02
    schedule: str = "progress"
    schedule_start: float = 0.0
    schedule_ramp: float = 0.3
    time_cost_per_s: float = 0.0

    def __post_init__(self) -> None:
        check_fields(self, non_negative=("goal_bonus", "step_cost", "wait_cost", "collision_penalty", "shaping_tau",
                                         "turn_weight", "uturn_weight", "stop_go_weight", "schedule_start",
                                         "time_cost_per_s"),
                     choices={"shaping_mode": ("potential", "paper"), "schedule": ("constant", "progress", "level")})
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"RewardConfig.gamma must be in (0, 1], got {self.gamma!r}")
        if not 0.0 < self.schedule_ramp <= 1.0:
            raise ValueError(f"RewardConfig.schedule_ramp must be in (0, 1], got {self.schedule_ramp!r}")

    def reward(self, *, success, collision, d_old, d_new, terminated, weight, cos_turn, uturn, stop_go, wait,
               dt_s=0.0):
        """Eq. 5–6 reward of a step from its terms (numpy arrays or scalars, broadcast together).

        ``d_old``/``d_new``: d_geo before/after the step (m); ``weight``: the schedule's ``w``;
        ``wait``: 0/1, the step was the wait action;
        ``dt_s``: seconds the step took (charged ``time_cost_per_s`` each; callers that leave it 0
        charge no time cost);
        ``cos_turn``: cos of the heading change between the previous and the new road (1 where
        no turn counts: no move, first road, U-turn); ``uturn``/``stop_go``: 0/1 flags.
        Shared by the graph env and the closed-loop SUMO evaluation.
        """
        w = weight * self.shaping_tau
        if self.shaping_mode == "potential":  # a wait leaves d_geo unchanged and earns no shaping
            shaping = np.where(wait, 0.0, w * (d_old - self.gamma * np.where(terminated, 0.0, d_new)))
        else:
            shaping = -w * d_new
        turn = 0.5 - 0.5 * cos_turn
        # Eq. 6: R_total = R (goal, step, collision) + R_shaping + R_smooth.
        total = (self.goal_bonus * success - self.collision_penalty * collision - self.step_cost
                 - self.wait_cost * wait + shaping
                 - self.turn_weight * turn - self.uturn_weight * uturn - self.stop_go_weight * stop_go)
        if self.time_cost_per_s:  # beyond the paper: the step's seconds (issue 21)
            total = total - self.time_cost_per_s * dt_s
        return total

    def shaping_weight(self, progress: float, level: np.ndarray, n_levels: int) -> np.ndarray | float:
        """The schedule's weight ``w`` for training ``progress`` and per-env task ``level``."""
        if self.schedule == "constant":
            return 1.0
        if self.schedule == "progress":
            return self.schedule_start + (1.0 - self.schedule_start) * min(progress / self.schedule_ramp, 1.0)
        return (level + 1.0) / n_levels
