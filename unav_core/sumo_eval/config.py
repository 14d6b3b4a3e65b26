"""Knobs of the closed-loop SUMO evaluation and the columns of its episode table."""

from __future__ import annotations

from dataclasses import dataclass

from ..traffic.events import OBSTACLE_TYPES
from ..validation import check_fields

EPISODE_COLUMNS = ("policy", "task_index", "scenario", "level", "realisation", "success", "collision", "truncated",
                   "failed", "reason", "travel_time_s", "path_length_m", "graph_path_m", "shortest_length_m",
                   "steps", "return", "waits", "turnbacks", "bridged_edges", "ego_follow_s", "start_s", "end_s")
"""Columns of :func:`~unav_core.sumo_eval.evaluate_closed_loop`'s frame (one row per policy and task).

``policy`` the name of the policy factory that drove (``""`` when one factory was passed);

``success``/``collision``/``truncated`` as in the graph env; ``failed``: SUMO ended the episode
(teleport, removal, insertion, simulation error), with ``reason`` saying how (``""`` on success).
``travel_time_s`` simulated seconds from the task's start time to the end; ``path_length_m`` the
distance the SUMO vehicle drove (odometer); ``graph_path_m`` the summed graph lengths of the roads
the policy chose and entered; ``steps`` decisions (moves, waits, turn-backs); ``return`` the
env's reward summed over the decisions; ``bridged_edges`` SUMO edges inserted between chosen
roads that SUMO does not connect directly; ``ego_follow_s`` simulated seconds in which another
ego vehicle was the ego's leader within :attr:`ClosedLoopConfig.ego_follow_m` (the egos sharing a
run interacting; 0 when the ego drove among background traffic only); ``start_s``/``end_s`` SUMO
clock times.
"""

REASONS = ("", "collision with", "step limit", "time limit", "teleport", "ego removed", "insertion failed",
           "route ended", "dead end in SUMO", "sumo error", "simulation crashed")
"""How ``reason`` values begin: ``""`` on success; ``"collision with <other vehicle type> (<SUMO
collision type>)"``; ``"sumo error: <TraCI message>"``; ``"simulation crashed: <message>"``."""


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Settings of the SUMO run that the ego vehicles drive in.

    Parameters
    ----------
    collision_action
        SUMO ``--collision.action``. ``"warn"``: SUMO records the collision and leaves both
        vehicles in place; the evaluator ends the ego's episode as a collision and removes the
        ego itself, so an obstacle or background vehicle it hit is not removed with it (SUMO's
        default ``"teleport"`` would move the crashed vehicle on and hide the crash).
    collision_check_junctions
        SUMO ``--collision.check-junctions`` (default false): also detect collisions between
        vehicles on junction-internal lanes; crashes inside intersections are the urban case.
    collision_mingap_factor
        SUMO ``--collision.mingap-factor`` (default 1, i.e. any gap below the vehicle's
        ``minGap`` of 2.5 m counts): 0 counts only physical overlap, not near misses.
    time_to_teleport_s
        SUMO ``--time-to-teleport``: the background run's value
        (:attr:`~unav_core.traffic.TrafficConfig.time_to_teleport_s`); an ego that SUMO
        teleports after being stuck this long fails with reason ``"teleport"``.
    step_length_s
        SUMO step; the background run's 1 s.
    decision_min_m, decision_time_s
        The ego commits to its next road when the route it still has to drive is shorter than
        ``decision_min_m + decision_time_s × speed`` metres: a driver picks the turn before the
        junction. The margin is larger than the braking distance ``v²/2b`` of SUMO's passenger
        car (b = 4.5 m/s²) up to 30 m/s, so a wait can always stop before the junction.
    min_stop_edge_m
        Shortest SUMO edge a hold (wait, turn-back) stands on: a passenger car (5 m) plus its
        minGap (2.5 m) and a margin. When the route ends in shorter pieces (inside junction
        clusters) the vehicle stands at the end of the last longer edge before them.
    hold_gap_m
        A hold stands this far before the end of its edge (behind the stop line), out of the way
        of vehicles turning on the junction's internal lanes, which on converted OSM junctions
        can sweep over the last metres of an approach lane.
    max_depart_delay_s
        An ego that SUMO cannot insert on its first road within this many seconds (the road's
        start is blocked) fails with ``"insertion failed"``.
    max_episode_s
        Safety cap on one episode's simulated seconds (truncated, ``"time limit"``); the env's
        step limit normally ends an episode first.
    obstacle_length_m, obstacle_width_m
        Size of the stopped SUMO vehicle realising each obstacle type of
        :data:`unav_core.traffic.events.OBSTACLE_TYPES` (index 0 unused): a parked car (SUMO's passenger
        length 5 m), a motorcycle 2.2 × 0.9 m, a pedestrian 0.5 × 0.5 m, a road-works site
        10 × 2.5 m.
    max_restarts
        Fresh SUMO processes started for the tasks left over when a batch's simulation crashes.
    ego_spacing_s
        Several policies share one SUMO run (same background demand and event realisation, the
        egos of every policy and task among the same traffic). The ``P`` copies of one task start
        ``0, s, ..., (P - 1) s`` seconds after the task's start time, so they do not queue behind each
        other at the start; which policy gets which slot rotates from task to task (policy ``p`` on
        the ``j``-th task: slot ``(p + j) mod P``), so no policy always drives in later traffic.
        30 s: a car at 10 m/s is 300 m down the road by then. The egos remain ordinary SUMO
        vehicles to each other (SUMO has no per-pair "ignore"; egos that drove through each other
        would register as collisions); ``ego_follow_s`` measures how long each one followed
        another. Measured (``benchmarks/bench_sumo_eval.py``: Erbil within 1.5 km, quick profile,
        30 tasks x 5 policies, three of them untrained learners that wander near their starts to
        the step limit, the worst case): the share of A* / replanning A* episodes with another ego
        as leader at some point was 0 % / 10 % when each policy had its own runs (egos of other
        tasks only) and 13 % / 20 % in the shared runs; their success 93 % / 97 % vs 90 % / 90 %
        (1 and 2 of 30 tasks, well inside the Wilson intervals; the time shift changes the traffic
        met as well).
    ego_follow_m
        Look-ahead of ``vehicle.getLeader`` for ``ego_follow_s``.
    """

    collision_action: str = "warn"
    collision_check_junctions: bool = True
    collision_mingap_factor: float = 0.0
    time_to_teleport_s: float = 300.0
    step_length_s: float = 1.0
    decision_min_m: float = 30.0
    decision_time_s: float = 4.0
    min_stop_edge_m: float = 10.0
    hold_gap_m: float = 3.0
    max_depart_delay_s: float = 120.0
    max_episode_s: float = 3600.0
    obstacle_length_m: tuple[float, ...] = (0.0, 5.0, 2.2, 0.5, 10.0)
    obstacle_width_m: tuple[float, ...] = (0.0, 1.8, 0.9, 0.5, 2.5)
    max_restarts: int = 2
    ego_spacing_s: float = 30.0
    ego_follow_m: float = 50.0

    def __post_init__(self) -> None:
        check_fields(self, positive=("step_length_s", "max_episode_s"),
                     non_negative=("time_to_teleport_s", "decision_min_m", "decision_time_s", "max_depart_delay_s",
                                   "collision_mingap_factor", "ego_spacing_s", "ego_follow_m", "max_restarts"),
                     choices={"collision_action": ("none", "warn", "teleport", "remove")})  # SUMO --collision.action
        n = len(OBSTACLE_TYPES)
        if len(self.obstacle_length_m) != n or len(self.obstacle_width_m) != n:
            raise ValueError(f"ClosedLoopConfig.obstacle_length_m/obstacle_width_m need one value per obstacle "
                             f"type {OBSTACLE_TYPES}, got {self.obstacle_length_m!r} / {self.obstacle_width_m!r}")

    def sumo_options(self) -> list[str]:
        """SUMO command-line options of the closed-loop run (beyond net, routes and times).

        ``--ignore-route-errors``: a background vehicle whose route a closure cut (and that SUMO
        cannot reroute) is dropped or waits instead of stopping the simulation with a fatal error.
        """
        return ["--step-length", f"{self.step_length_s:g}", "--time-to-teleport", f"{self.time_to_teleport_s:g}",
                "--collision.action", self.collision_action,
                "--collision.check-junctions", str(self.collision_check_junctions).lower(),
                "--collision.mingap-factor", f"{self.collision_mingap_factor:g}",
                "--ignore-route-errors", "true", "--no-step-log", "true", "--no-warnings", "true"]
