"""The goal-conditioned navigation MDP (paper Eq. 2–6) on a real road graph, single and batched.

One step drives one road from the current node to its end node (or waits one traffic
interval at the node). The batched :class:`NavVectorEnv` advances all ``N`` vehicles with
numpy array operations (no Python loop over envs); :class:`NavEnv` is the single-env
gymnasium view of the same core.

Observation (``gymnasium.spaces.Dict`` of float32 boxes; ``K = EnvConfig.max_actions_roads``)
------------------------------------------------------------------------------------------
``"roads"`` ``(K, F_road)``: one row per slot of the current node's out-roads, sorted by
heading (slot ``j`` = ``graph.out_edges[node, j]``); rows past the node's out-degree are 0.
Columns (:data:`ROAD_FEATURES`):

 0 ``rel_cos``, 1 ``rel_sin``  cos/sin of (road heading − bearing from node to goal)
 2 ``length``        road length / ``length_scale_m`` (clipped at ``obs_clip``)
 3 ``highway``, 4 ``major``, 5 ``minor``   road-class one-hot
 6 ``congestion``    recorded SUMO speed / free-flow speed now, in [0, 1] (1 = free)
 7 ``obstacle_seen`` an obstacle on the road is sensed now (sensor may miss it)
 8 ``closure_seen``  the road is sensed closed now (or the vehicle was turned back from it)
 9 ``next_degree``   street count of the road's end node / K
10 ``u_turn``        the road leads back to the node the vehicle just came from
11 ``valid``         1 for a real road in this slot
12 ``end_goal_dist`` straight-line distance from the road's end node to the goal / ``dist_scale_m``

``"ego"`` ``(F_ego,)`` (:data:`EGO_FEATURES`): 0 ``speed`` (mean speed on the last road /
``speed_scale_mps``; 0 after a wait, a turn-back or at the start), 1 ``heading_cos``,
2 ``heading_sin`` (heading of the last road; 0, 0 at the start), 3 ``time_frac`` (steps /
step limit), 4 ``last_wait`` (the last action was wait).

``"goal"`` ``(F_goal,)`` (:data:`GOAL_FEATURES`): 0 ``dx``, 1 ``dy`` (goal − vehicle in
metres / ``dist_scale_m``, east/north), 2 ``dist`` (straight-line distance / ``dist_scale_m``).

The paper's state as switches (``EnvConfig``; off in the engineered defaults, on in the
as-written Proposed Method, :mod:`unav_core.study.deviations`):

* ``observe_position``: Eq. 2's ``X_t, Y_t`` — ``"ego"`` gains ``pos_x``, ``pos_y``, the current
  node's coordinates normalised to ``[0, 1]`` within the study area's bounding box.
* ``local_map="ego_graph"`` (``local_map_hops`` ≥ 2): Algorithm 1 step 5's local map — each
  ``"roads"`` row gains the :data:`~unav_core.env.config.LOCAL_MAP_FEATURES` of the roads 2..hops hops beyond that
  slot's road (:mod:`unav_core.env.local_map`), flattened after the one-hop columns.

``"action_mask"`` ``(K+1,)``: 1 where the action is allowed (same as ``info["action_mask"]`` and
``env.action_masks()``, the sb3-contrib convention, so ``MaskablePPO`` trains on
``gymnasium.make("IraqiUNav-v0", ...)`` without a wrapper (the id is registered by
:mod:`unav_core.world_building`, which builds a city's world for it); :mod:`unav_core.env.sb3` puts the
batched env behind SB3's ``VecEnv``).

There is no visited-node map and no remaining-shortest-path feature: memory is the
policy's job (paper: LSTM).

Actions and dynamics
--------------------
``Discrete(K+1)``: ``a < K`` drives the out-road in slot ``a``; ``a = K`` waits
``interval_s`` at the node. Masked out: empty slots and roads *sensed* closed. A masked
action raises ``ValueError``. Travel time of road ``e`` entered at simulated time ``t`` is
``edge_length[e] / max(speed[bin(t), e], min_speed_mps)`` from the recorded SUMO series
(after the recorded horizon the last interval holds). Each episode starts at its task's
``traffic_time_s`` (or at a seeded random time, ``EnvConfig.start_time="random"``) and draws
one realisation of the events model (seeded).

* Sensor: the vehicle senses obstacles and closures on its current node's out-roads (and,
  for :meth:`NavVectorEnv.sensed_edge_cost`, on every road whose start lies within
  ``sensor_range_m``); each (road, interval) is missed with probability
  ``sensor_miss_rate`` (a deterministic hash of episode, road and interval, so the same
  miss persists through the interval and the observation and planner view agree).
* Closed road not sensed (a miss): entering it turns the vehicle back — it stays at the node,
  loses ``closure_turnback_s`` seconds, and the road is then shown closed (and masked) until
  the vehicle leaves the node.
* Collision: entering a road that holds an obstacle of type ``k`` (sensed or not; avoiding
  means not entering it) ends the episode with probability ``events.collision_prob[k]``.
* Goal (``ε = 0`` at node level): the episode terminates with success on arriving at the
  goal node. Step limit ``max(min_step_limit, ceil(step_limit_factor × hops))`` with
  ``hops`` the roads on the shortest route → truncated (never terminated).
* Scenario ``road_closures``: at the steps ``ceil(f × hops)`` for ``f`` in
  ``route_closure_at``, the road that starts ``route_closure_ahead`` roads ahead on the
  vehicle's current shortest route (by length, from where it is then) closes for
  ``route_closure_s`` seconds (it is seen, like any closure, once within sensor range).

Planners (:meth:`NavVectorEnv.planner_state`, ``sensed_edge_cost``, ``true_edge_cost``,
``free_flow_cost``) act through the same slots: the action for edge ``e`` leaving node ``u``
is ``e - graph.indptr[u]``.

Reward (Eq. 5–6, :class:`RewardConfig`)
-------------------------------------
``R = goal_bonus·[goal] − collision_penalty·[collision] − step_cost + R_shaping + R_smooth``.
``R_shaping`` with ``d = d_geo(s, g)`` (graph shortest-path metres, precomputed per goal)
and weight ``w`` from the sparse-to-dense schedule:

* ``"potential"`` (default): ``w·τ·(d(s) − γ·d(s'))`` with ``d(s') := 0`` at terminal
  states, i.e. ``F = γΦ(s') − Φ(s)`` for ``Φ = −w·τ·d`` (Ng, Harada & Russell 1999). It is
  the default because it provably leaves the optimal policy unchanged, while the paper's
  literal per-step term rewards ending episodes early (a collision far from the goal stops
  a stream of negative rewards).
* ``"paper"``: the literal Eq. 5, ``−w·τ·d(s')`` every step.

The env starts at training progress 1 (``w`` = 1, dense); trainers call
:meth:`NavVectorEnv.set_progress` for the ``"progress"`` schedule.

``R_smooth = −turn_weight·(1 − cos Δheading)/2 − uturn_weight·[U-turn] − stop_go_weight·[wait ↔ move]``
(the turn term is 0 going straight, 1/2 at a right angle; a U-turn is charged only its own
weight).
"""

from __future__ import annotations

from .config import EGO_FEATURES, EPISODE_KEYS, GOAL_FEATURES, ROAD_FEATURES, EnvConfig, RewardConfig
from .gym_api import MaskedDiscrete, NavEnv, NavVectorEnv, observation_space
from .world import NavWorld, no_events

__all__ = ["EGO_FEATURES", "EPISODE_KEYS", "GOAL_FEATURES", "ROAD_FEATURES", "EnvConfig", "MaskedDiscrete",
           "NavEnv", "NavVectorEnv", "NavWorld", "RewardConfig", "no_events",
           "observation_space"]

